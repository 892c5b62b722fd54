# The switchgear wiring cell (DESIGN §7). Lengths in metres, angles in degrees.
# World: origin at the robot base, z up, the table top at z = 0.
name: switchgear
description: Panda with a tactile fingertip; wires on a docking rack; a DIN rail of terminal blocks.
robot:
  home_rad: [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785398]
table: {size: [1.2, 1.2, 0.05]}
rack:
  # The docking rack: a ledge the wires lie on, their ferrule ends over its front edge.
  center: [0.60, 0.0, 0.04]
  size: [0.20, 0.34, 0.08]
  # Free length past the front edge, ferrule included: room for the fingers (±10.5 mm
  # along the wire) anywhere up to ~60 mm from the tip at the shortest drawn placement.
  overhang: 0.085
  pitch: 0.05             # between wires (fingers open to ~2 cm, so neighbours stay clear)
  grasp_back: 0.025       # nominal grasp point behind the ferrule's root end
wires:
  - {name: W1, diameter: 0.002, colour: [0.80, 0.10, 0.10]}
  - {name: W2, diameter: 0.0035, colour: [0.10, 0.25, 0.80]}
  - {name: W3, diameter: 0.002, colour: [0.95, 0.75, 0.10]}
  - {name: W4, diameter: 0.0035, colour: [0.10, 0.60, 0.20]}
  # A reject: its ferrule is bad-crimped; the detector must not take it for a terminal.
  - {name: D1, diameter: 0.002, colour: [0.85, 0.85, 0.85], ferrule: bad}
din_rail:
  name: X1
  # Terminal blocks in a row along +y (row_deg 90), their 5 mm square holes facing +x:
  # the wire goes in moving -x (axis_deg 180), the way its tip already points on the rack,
  # so the wrist keeps its grasp turn. (Holes facing the rack, -y, needed a 90° turn of the
  # hand and left joint 7 or 6 within 0.01 rad of a limit; here every joint keeps >= 0.36
  # rad of margin at every approach, rolled ±30° about the hole axis, offset up to 3 mm.)
  first_hole: [0.36, 0.20, 0.10]
  pitch: 0.03
  axis_deg: 180.0
  row_deg: 90.0
  blocks: 4
  hole_size: 0.005
  hole_depth: 0.012
  # The mouth's edges cut at 45° by this much: a funnel, as a push-in terminal's conductor
  # entry has, that guides a ferrule arriving up to this far off-centre into the hole.
  chamfer: 0.0015
  uncertainty: {mm: 1.0, deg: 1.0}   # true poses lie within this of the nominal ones
  # Push-in spring clamps (sim/terminal.py): a ferrule whose tip is past depth_m, inside the
  # hole, is held up to hold_n (real push-in terminals hold tens of newtons); a push deeper
  # passes the closed clamp against push_n of spring friction.
  clamp: {depth_m: 0.009, hold_n: 30.0, push_n: 0.5}
cameras:
  hand: {width: 320, height: 240, fov_y: 58.0}
  side:
    # Frames the fingers from the side at the inspection pose (thesis §2.5.4: ~0.15 m away).
    width: 320
    height: 240
    fov_y: 40.0
    eye: [0.45, -0.15, 0.30]
    target: [0.45, 0.0, 0.30]
inspection:
  # Where the TCP presents a grasped wire to the side camera (TCP z down, x towards +x).
  tcp: [0.45, 0.0, 0.30]
physics:
  time_step: 0.0033333333  # 3 sub-steps per 10 ms tick; the wire's stiffness is tuned for it
  solver_iterations: 50   # with the wire's kp, sets its bending stiffness (sim/wire.py)
  # While a held ferrule is within contact_zone of a terminal mouth: a finer step, so that
  # the cavity's walls stop it (at 1/300 s it sank 3 mm into the back wall; sim/backend.py).
  contact_time_step: 0.001
  contact_zone: 0.015
