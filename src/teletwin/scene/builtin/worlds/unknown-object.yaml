# The site holds a mug the design data does not have, on the table within the arm's reach
# and 0.85 m from the RGB-D sensor; the design data is otherwise right. Seeded variants
# (mug, bottle, bracket; pose and colour) come from teletwin.scene.unknown_object_world.
scene: unknown-object
unmodelled:
  mug:
    kind: mesh
    shape: mug
    dimensions: {radius: 0.034, height: 0.095, wall: 0.005, bottom: 0.008, handle_low: 0.025,
                 handle_high: 0.072}
    position: [0.55, 0.05, 0.40]        # standing on the table top
    rpy_deg: [0, 0, 40]
    color: [0.90, 0.85, 0.20]
    mass_kg: 0.25
    friction: 0.8
    stiffness_n_per_m: 3000.0           # as the space-ball's ball: K of F = K dl (Zhu eq. 8)
    fixed: false
