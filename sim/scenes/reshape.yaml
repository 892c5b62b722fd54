# The rope-reshaping table (thesis ch. 5). Lengths in metres.
name: reshape
description: Panda over a table with a ~0.5 m rope lying flat; a top camera looks down.
robot:
  home_rad: [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785398]
table: {size: [1.2, 1.2, 0.05]}
rope:
  start: [0.30, -0.25, 0.0]
  direction_deg: 90.0
  diameter: 0.005
  segments: 20
  segment_length: 0.025
  colour: [0.90, 0.45, 0.10]
  # Where the seed may lay the rope (x0, x1, y0, y1): the arm reaches all of it straight
  # down (nearer its base, x < 0.25, a vertical descent runs into joint 3's speed limit).
  workspace: [0.30, 0.62, -0.30, 0.30]
cameras:
  top:
    # 1.6 mm per pixel on the table (the 5 mm rope ~3 px wide: at 320x240 from 0.8 m it
    # was 1-2 px, shared/notes/rope-measurements.md); the view is 0.76 x 0.57 m.
    width: 480
    height: 360
    fov_y: 55.0
    eye: [0.45, 0.0, 0.55]
    target: [0.45, 0.0, 0.0]
    up: [1.0, 0.0, 0.0]   # looking straight down: the image's up is away from the robot
physics:
  time_step: 0.0033333333  # 3 sub-steps per 10 ms tick
  solver_iterations: 50   # with the wire's kp, sets its bending stiffness (sim/wire.py)
  # While the fingers close (from the command until they are still): a finer step, so
  # that closing on the rope's end link holds it (at 1/300 s it was wedged under a finger,
  # 7.4 mm into the table, and flung as the fingers opened; sim/backend.py).
  contact_time_step: 0.001
