version: 1
root:
  subtree: conect_wire
subtrees:
  connect_wire:
    succeed: {}
