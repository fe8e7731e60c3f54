"""The real-time controller: trajectories, pre-flight, the cycle, EKF, control law, safety, sessions."""
