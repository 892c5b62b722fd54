"""Motion: kinematics and IK (Pinocchio), jerk-limited trajectories (Ruckig), and the
executor that streams one joint setpoint per tick."""
