version: 1
name: several
bakend: {kind: none}
root:
  sequence:
    children:
      - wait: {seconds: -1}
      - selector:
          memory: maybe
          children:
            - fail: {}
            - sucseed: {}
      - for_each: {items: "{netlist}", child: {succeed: {}}}
