# Pick W1 at its nominal pose, lift it 10 cm and hold it for 2 s:
#   wiring-bt run trees/pick_wire_demo.yaml
# A tutorial of the motion skills, blind: so it asks for the nominal cell (randomize: false),
# where W1 lies exactly where the tree believes. In a drawn cell (the default) a blind grasp
# misses; trees/switchgear.yaml detects each wire first.
version: 1
name: pick_wire_demo
description: Move over W1's nominal ferrule pose, descend, close, lift 10 cm, hold 2 s.
backend: {kind: pybullet, scene: switchgear, seed: 0, randomize: false}
root:
  sequence:
    name: pick W1
    children:
      - open_gripper: {width_m: 0.02}
      - move_to: {name: above W1, pose: W1, offset_m: [0, 0, 0.08]}
      - move_linear: {name: descend, offset_m: [0, 0, -0.08]}
      - close_gripper: {force_n: 3.0}
      - move_linear: {name: lift, offset_m: [0, 0, 0.10]}
      - wait: {name: hold, seconds: 2.0}
