version: 1
root:
  sequence:
    children:
      - log: {message: "grasping at {terminal_pose.position}"}
