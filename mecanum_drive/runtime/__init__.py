"""The thin shell that runs the drive: the fixed-rate loop, its health, real-time settings,
signals as a request to stop (:mod:`~mecanum_drive.runtime.signals`) and the one log format of
every command (:mod:`~mecanum_drive.runtime.log_format`)."""
