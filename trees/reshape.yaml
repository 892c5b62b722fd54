# Rope reshaping by pick-and-drop (thesis ch. 5): the top camera's frame through the rope
# segmenter, the 16x10 grid and the DQN's choice of grasp, the release by path projection.
#   wiring-bt run trees/reshape.yaml --seed 3
#   wiring-bt run trees/reshape.yaml --inject rope_tangle
version: 1
name: reshape
backend: {kind: pybullet, scene: reshape}
root:
  reshape_rope:
    target: arc120        # or u, s, l, hook, wave, ... (NAME@HEADING), a key-points file, an image
    policy: dqn           # or expert, random
    goal_overlap: 0.9
    max_steps: 18
