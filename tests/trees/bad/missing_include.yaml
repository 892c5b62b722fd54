version: 1
include: common/grasping.yaml
root:
  subtree: grasp
