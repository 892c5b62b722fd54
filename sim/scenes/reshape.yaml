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
cameras:
  top:
    width: 320
    height: 240
    fov_y: 60.0
    eye: [0.45, 0.0, 0.80]
    target: [0.45, 0.0, 0.0]
    up: [1.0, 0.0, 0.0]   # looking straight down: the image's up is away from the robot
physics:
  time_step: 0.0033333333  # 3 sub-steps per 10 ms tick
  solver_iterations: 50   # with the wire's kp, sets its bending stiffness (sim/wire.py)
