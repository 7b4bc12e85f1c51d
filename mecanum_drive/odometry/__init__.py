"""The feedback path's estimator: encoder unwrapping, the EKF maths, the odometry filter and
the feed that hands it the control loop's samples."""
