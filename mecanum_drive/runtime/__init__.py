"""The thin shell that runs the drive: its wiring (:mod:`~mecanum_drive.runtime.drive`), the
fixed-rate loop, its health, real-time settings, the same drive run over a recording
(:mod:`~mecanum_drive.runtime.replay`), signals as a request to stop
(:mod:`~mecanum_drive.runtime.signals`) and the one log format of every command
(:mod:`~mecanum_drive.runtime.log_format`)."""
