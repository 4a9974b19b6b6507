# Zhu et al.: a red ball (35 mm radius) among clutter on a table, seen by a Kinect-like
# RGB-D sensor about 0.8 m away; the 4-DOF arm grasps and lifts it under a 3 s one-way delay.
# World frame: z up, robot base at the origin facing +x, table in front of it.
name: space-ball
description: A red ball among a blue box and a green cylinder on a table, an RGB-D sensor.
robot:
  base_position: [0.0, 0.0, 0.0]
  base_yaw: 0.0
cameras:
  rgbd:                                 # Kinect v1-like: 640x480, f = 525 px, registered RGB
    intrinsics: {fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: 640, height: 480}
    position: [0.30, -0.62, 0.90]       # 0.80 m from the ball
    look_at: [0.55, 0.05, 0.435]
  left:
    intrinsics: {fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: 640, height: 480}
    position: [-0.30, 0.06, 0.95]
    look_at: [0.55, 0.06, 0.40]
  right:
    intrinsics: {fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: 640, height: 480}
    position: [-0.30, -0.06, 0.95]
    look_at: [0.55, -0.06, 0.40]
objects:
  table:
    kind: box
    position: [0.60, 0.0, 0.20]
    size: [0.50, 0.70, 0.40]            # top at z = 0.40
    color: [0.62, 0.55, 0.45]
    mass_kg: 20.0
    stiffness_n_per_m: 5.0e4
  ball:
    kind: sphere
    position: [0.55, 0.05, 0.435]       # resting on the table
    radius: 0.035
    color: [0.85, 0.10, 0.10]
    mass_kg: 0.1
    friction: 0.8
    stiffness_n_per_m: 3000.0           # K of F = K dl (Zhu eq. 8)
    fixed: false
    sigma: {position.x: 0.03, position.y: 0.03, position.z: 0.01, radius: 0.005}
  blue_box:
    kind: box
    position: [0.62, -0.12, 0.45]
    rpy_deg: [0, 0, 25]
    size: [0.08, 0.08, 0.10]
    color: [0.15, 0.25, 0.80]
    mass_kg: 0.3
  green_cylinder:
    kind: cylinder
    position: [0.68, 0.18, 0.46]
    radius: 0.03
    length: 0.12
    color: [0.20, 0.70, 0.25]
    mass_kg: 0.2
