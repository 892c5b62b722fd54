version: 1
root:
  wait: {seconds: soon}
