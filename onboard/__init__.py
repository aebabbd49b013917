"""The robot: a pure core (odometry, perception, tracking, policy, safety), its drivers, and the process."""
