# smoke-lever with fiducial markers (issue 13, Oyama §5: "the use of markers for automatic
# matching is under consideration"): the same site, with an ArUco marker on the lever base's
# face below the hinge and two AprilTags on the fan box's front, so that calibration needs no
# clicks. Everything else is smoke-lever's design data, unchanged.
#
# Oyama et al.: a small part of a factory room — pipes, a lever that shuts off the smoke,
# a box whose button switches the ventilating fan on, and the fan. Design data: the real
# site differs from it (see worlds/smoke-lever.yaml). World frame: z up, robot base at the
# origin facing +x; the stereo pair sits above the robot base looking at the lever.
name: smoke-lever-markers
description: smoke-lever with fiducial markers on the lever base and the fan box.
robot:
  base_position: [0.0, 0.0, 0.0]
  base_yaw: 0.0
cameras:
  left:
    intrinsics: {fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: 640, height: 480}
    position: [-0.30, 0.06, 0.95]
    look_at: [0.66, 0.06, 0.60]
  right:
    intrinsics: {fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: 640, height: 480}
    position: [-0.30, -0.06, 0.95]
    look_at: [0.66, -0.06, 0.60]
objects:
  lever:
    kind: lever
    position: [0.66, 0.12, 0.55]     # centre of the base
    rpy_deg: [0, 0, 180]             # hinge face (+x local) towards the robot
    size: [0.08, 0.12, 0.16]
    length: 0.25                     # handle, hinge to tip
    radius: 0.012
    color: [0.85, 0.15, 0.10]
    mass_kg: 0.4
    friction: 0.8
    stiffness_n_per_m: 2.0e4
    joint_range: [0.0, 1.2217]       # 0–70 degrees; "shut" at >= 45
    sigma: {position.x: 0.05, position.y: 0.05, position.z: 0.05, yaw: 0.1}
    markers:                         # on the face towards the cameras, below the hinge
      - {id: 0, family: DICT_4X4_50, size_m: 0.05, face: "+x", offset: [0.0, -0.042]}
  box:
    kind: box
    position: [0.72, -0.22, 0.25]
    size: [0.24, 0.24, 0.50]
    color: [0.55, 0.58, 0.62]
    mass_kg: 8.0
    stiffness_n_per_m: 5.0e4
    markers:                         # the front (-x) face, below the button
      - {id: 1, family: apriltag_36h11, size_m: 0.08, face: "-x", offset: [-0.06, -0.03]}
      - {id: 2, family: apriltag_36h11, size_m: 0.08, face: "-x", offset: [0.06, -0.03]}
  fan_button:
    kind: button
    parent: box
    face: "-x"
    position: [-0.12, 0.0, 0.15]     # in the box frame: on its -x face, 15 cm above centre
    radius: 0.02
    length: 0.012                    # protrusion
    color: [0.15, 0.75, 0.20]
    joint_range: [0.0, 0.006]        # spring travel; the fan switches on past 3 mm
    stiffness_n_per_m: 1.0e4
  fan:
    kind: fan
    position: [1.02, -0.25, 0.84]
    size: [0.06, 0.32, 0.32]
    radius: 0.13
    color: [0.70, 0.70, 0.45]
  pipe_a:
    kind: cylinder
    position: [0.98, 0.10, 1.00]
    rpy_deg: [90, 0, 0]              # horizontal, along world y
    radius: 0.04
    length: 1.20
    color: [0.45, 0.50, 0.70]
  pipe_b:
    kind: cylinder
    position: [0.95, 0.42, 0.60]     # vertical
    radius: 0.035
    length: 1.20
    color: [0.60, 0.45, 0.30]
