# Wire every connection of the netlist, one wire at a time (DESIGN §3):
#   wiring-bt run trees/switchgear.yaml
# For each wire: detect its terminal from several hand-camera views, grasp it and verify the
# grasp by touch, inside a retry (a bad grasp is undone and the terminal detected again,
# with more views). Then measure the wire in the gripper with the side camera (correct_pose)
# and, inside a second retry, insert it under tactile closed-loop control (insert_wire) and
# pull-test it (verify_connection), which lets go only of a wire its clamp holds.
# A failed insertion backs out by itself; the retry measures the wire again and inserts
# again, keeping the grasp: whatever stopped the push (a jam, a ferrule short of the clamp,
# a wire that slid in the fingers) leaves the wire in the fingers, and a new measurement is
# what a changed grasp needs (a new grasp would need the wire put down and found again).
# A collision on the way to the side camera (an obstacle the cell model does not know)
# stops the arm and backs it off; the transport is planned again after a pause.
# When the wire is outside the admissible region, or every try failed, it goes back on the
# rack where it was grasped and the connection fails with the reason.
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
        - subtree: grasp_until_good
        - subtree: wire_it_or_put_it_back
  grasp_until_good:
    retry:
      name: grasp until good
      attempts: 3
      as: attempt
      child:
        sequence:
          children:
            - detect_terminal: {wire: "{connection.wire}", views: 12, attempt: "{attempt}", out: terminal_pose}
            # A later try grasps 15 mm further back: fingers closed on a bend of the free
            # end (thesis Fig. 4.1, `wire_bent`) hold it inclined, and touch calls that bad.
            - grasp_wire: {pose: "{terminal_pose}", out: grasp_pose, attempt: "{attempt}", retry_back_m: 0.015}
            - verify_grasp: {}
  wire_it_or_put_it_back:
    selector:
      name: wire it or put it back
      children:
        - sequence:
            children:
              - subtree: to_the_side_camera
              - retry:
                  name: insert until held
                  attempts: 3
                  as: insert_attempt
                  child:
                    sequence:
                      children:
                        # A later try measures the wire again: the failed push may have
                        # moved it in the fingers. It admits what the transport's admits.
                        - selector:
                            children:
                              - check: {key: insert_attempt, equals: 1}
                              - correct_pose: &closed_loop_region {max_angle_deg: 45.0, max_distance_m: 0.065}
                        # k_lat: a lateral compliance the thesis' controller lacks (it knows the
                        # hole's pose): here the blocks lie within 1 mm of nominal, twice the
                        # clearance of W2's 4 mm ferrule in its 5 mm hole (README, Insertion).
                        # search_radius_m: a push stalled at the mouth sweeps a spiral that far
                        # about the axis for the hole, still pressing (not in the thesis either).
                        - insert_wire:
                            {terminal: "{connection.terminal}", mode: closed_loop, k_lat: 0.0001, search_radius_m: 0.0015}
                        - verify_connection: {}
        - force_failure: {child: {subtree: put_back}}
  to_the_side_camera:
    # The transport. A collision stops the arm and backs it off along its path (the motion
    # layer); after a pause the move is planned again from where the arm stopped (a hand
    # that reached into the cell has withdrawn by then). A second collision fails the
    # connection, and the wire goes back on the rack. Other failures fail at once.
    retry:
      name: transport until clear
      attempts: 2
      as: transport_attempt
      if_reason: collision
      child:
        sequence:
          children:
            - selector:
                children:
                  - check: {key: transport_attempt, equals: 1}
                  - wait: {seconds: 2.0}
            # Closed loop admits more than the thesis' open-loop region (§2.6: ±20°, d ≤ 50 mm):
            # a bent free end tilts the terminal (C1 35° inserted, seed 2000 W3), and a grasp
            # further back (the grasp retry's) leaves up to 60 mm out.
            - correct_pose: *closed_loop_region
  put_back:
    # Down where it was grasped, 3 mm above, and let go: place_wire checks by its own
    # sensing that the arm got there and that the wire left the fingers.
    place_wire: {pose: "{grasp_pose}", offset_m: [0, 0, 0.003]}
