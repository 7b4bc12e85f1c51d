"""The command path, pure: setpoint checks, limiter, drive state machine, one control cycle, and
what feeds the state machine's FAULT decision: the windowed supervision of the boards' frames,
the host's own checks, and the one format of a fault's reason."""
