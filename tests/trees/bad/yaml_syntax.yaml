version: 1
root:
  sequence:
    children:
      - wait: {seconds: 1.0
      - succeed: {}
