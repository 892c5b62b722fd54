version: 1
root:
  retry:
    attempts: 0
    child: {succeed: {}}
