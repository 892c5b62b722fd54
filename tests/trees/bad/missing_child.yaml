version: 1
root:
  sequence:
    children:
      - retry: {attempts: 2}
