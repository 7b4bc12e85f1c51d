"""The command path, pure: setpoint checks, limiter, drive state machine, one control cycle."""
