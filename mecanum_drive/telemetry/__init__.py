"""The drive's data as ROS 2 messages, for every sink that speaks them.

Pure mapping first (:mod:`~mecanum_drive.telemetry.messages`: the drive's plain data, as the
socket API and the daemon hold it, to ROS-shaped plain data; :mod:`~mecanum_drive.telemetry.
schemas`: the ``ros2msg`` definitions; :mod:`~mecanum_drive.telemetry.stamps`: the drive's
monotonic stamps on a ROS clock), then the sinks that run in the daemon
(:mod:`~mecanum_drive.telemetry.recorder` feeding :mod:`~mecanum_drive.telemetry.mcap_sink` for
``run --record FILE.mcap`` and :mod:`~mecanum_drive.telemetry.foxglove_sink` for ``run
--foxglove``, through one CDR encoder, :mod:`~mecanum_drive.telemetry.cdr`).  The ROS 2 node
(:mod:`mecanum_drive.ros2`) builds its rclpy messages from the same mapping.

The sinks' libraries are optional extras (``mcap``, ``foxglove``); only the modules that need
them import them.
"""
