version: 1
root:
  sequence:
    children:
      - wiat: {seconds: 1.0}
