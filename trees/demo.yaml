# A tree of utility leaves that exercises the engine without a robot:
#   wiring-bt run trees/demo.yaml --backend none
# Each "connection" is rehearsed: the first attempt of every check fails on purpose, the
# retry recovers; a parallel waits while it logs; a timeout guards each wait.
version: 1
name: demo
description: Rehearse a netlist on the clock alone (retry, timeout, parallel, for_each, subtree).
backend: {kind: none, seed: 0}
blackboard:
  netlist:
    - {wire: W1, terminal: X1.1}
    - {wire: W2, terminal: X1.2}
    - {wire: W3, terminal: X1.3}
root:
  sequence:
    name: rehearse netlist
    children:
      - for_each:
          name: each connection
          items: "{netlist}"
          as: connection
          report: connections
          child: {subtree: rehearse_connection}
      - parallel:
          name: settle
          policy: all
          children:
            - wait: {seconds: 0.2}
            - log: {message: "every connection rehearsed; the last was {last_wire}"}
      - check: {key: last_wire, equals: W3}
subtrees:
  rehearse_connection:
    sequence:
      children:
        - log: {message: "connection {connection.wire} -> {connection.terminal}"}
        - retry:
            name: try until it holds
            attempts: 3
            as: attempt
            child:
              sequence:
                children:
                  - timeout:
                      seconds: 1.0
                      child: {wait: {seconds: 0.25}}
                  # Fails on the first attempt, as a bad grasp would; the retry recovers.
                  - check: {key: attempt, equals: 2}
        - set: {key: last_wire, value: "{connection.wire}"}
