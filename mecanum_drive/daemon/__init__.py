"""The daemon, ``mecanum-drive run``: the long-lived process that owns the CAN bus.

* :mod:`~mecanum_drive.api.protocol`: the socket API's message schema and its validation.
* :mod:`~mecanum_drive.daemon.server`: the Unix domain socket server (its own thread).
* :mod:`~mecanum_drive.odometry.feed`: the odometry, fed from the control loop's cycles.
* :mod:`~mecanum_drive.daemon.notify`: systemd ``sd_notify`` without libsystemd.
* :mod:`~mecanum_drive.daemon.app`: the lifecycle (config -> bus -> hardware -> loop ->
  odometry -> server; signals), uvicorn-style ``startup`` / ``main_loop`` / ``shutdown``.

Nothing in the package imports the daemon; the daemon imports the package.
"""
