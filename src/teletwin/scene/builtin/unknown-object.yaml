# Issue 14: the space setting of space-ball (its table and its Kinect-like RGB-D sensor), with
# no ball. The design data knows the table and one box; the site also holds an object the
# design data does not have (see worlds/unknown-object.yaml), which the twin must reconstruct
# from depth frames before the arm can grasp it. World frame: z up, robot base at the origin
# facing +x, the table in front of it (top at z = 0.40).
name: unknown-object
description: A table and a blue box seen by an RGB-D sensor; the object to grasp is not in the design data.
robot:
  base_position: [0.0, 0.0, 0.0]
  base_yaw: 0.0
cameras:
  rgbd:                                 # Kinect v1-like: 640x480, f = 525 px, registered RGB
    intrinsics: {fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: 640, height: 480}
    position: [0.30, -0.62, 0.90]       # 0.85 m from the middle of the object's place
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
  blue_box:                             # the known object the site moves during a run
    kind: box
    position: [0.62, -0.16, 0.45]
    rpy_deg: [0, 0, 25]
    size: [0.08, 0.08, 0.10]
    color: [0.15, 0.25, 0.80]
    mass_kg: 0.3
