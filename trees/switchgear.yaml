# Wire every connection of the netlist, one wire at a time (DESIGN §3):
#   wiring-bt run trees/switchgear.yaml
# For each wire: detect its terminal from several hand-camera views, grasp it and verify the
# grasp by touch, inside a retry (a bad grasp is undone and the terminal detected again,
# with more views); then measure it in the gripper with the side camera (correct_pose).
# Insertion comes with its own issue; until then each connection ends by putting the wire
# back on the rack where it was grasped.
version: 1
name: switchgear
description: Wire every connection of the netlist, one wire at a time.
backend: {kind: pybullet, scene: switchgear, seed: 0}
blackboard:
  netlist:
    - {wire: W1, terminal: X1.1}
    - {wire: W2, terminal: X1.2}
    - {wire: W3, terminal: X1.3}
root:
  sequence:
    name: wire all
    children:
      - for_each:
          name: each connection
          items: "{netlist}"
          as: connection
          report: connections
          child: {subtree: connect_wire}
      - move_home: {}
subtrees:
  connect_wire:
    sequence:
      children:
        - retry:
            name: grasp until good
            attempts: 3
            as: attempt
            child:
              sequence:
                children:
                  - detect_terminal: {wire: "{connection.wire}", views: 12, attempt: "{attempt}", out: terminal_pose}
                  - grasp_wire: {pose: "{terminal_pose}", out: grasp_pose}
                  - verify_grasp: {}
        - correct_pose: {}
        - subtree: put_back
  put_back:
    # Down where it was grasped, 3 mm above, and let go: place_wire checks by its own
    # sensing that the arm got there and that the wire left the fingers.
    place_wire: {pose: "{grasp_pose}", offset_m: [0, 0, 0.003]}
