version: 1
root:
  sequence:
    children:
      - !!python/object/apply:os.system ["echo owned"]
