version: 1
root:
  subtree: grasp
subtrees:
  grasp:
    sequence:
      children:
        - subtree: regrasp
  regrasp:
    retry:
      attempts: 2
      child: {subtree: grasp}
