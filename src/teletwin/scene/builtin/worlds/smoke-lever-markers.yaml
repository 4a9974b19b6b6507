# smoke-lever's errors on the scene with markers (see smoke-lever-markers.yaml).
# The paper's calibration error (Oyama §4.2): the real lever sits 1.0 cm across and 4.5 cm
# along the stereo cameras' line of sight from its design position, turned by 3 degrees.
# Line of sight: camera midpoint (-0.30, 0, 0.95) → lever (0.66, 0.12, 0.55), unit
# (0.917, 0.115, -0.382); across, horizontal: (-0.124, 0.992, 0).
# errors = 0.045 * along + 0.010 * across.
scene: smoke-lever-markers
errors:
  lever.position.x: 0.04003
  lever.position.y: 0.01510
  lever.position.z: -0.01719
  lever.yaw: 0.05236
