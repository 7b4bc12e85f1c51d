"""``mecanum-drive ros2``: the drive as a ROS 2 node (docs/ros2.md), a client of the daemon.

The node is one more client of the daemon's socket API (docs/api.md), in a process of its own:
the daemon keeps sole ownership of the bus, the control loop and every safety rule.  A crash
of the ROS side closes the node's connection, and the daemon zeroes the twist it left at once
(or, whatever happens to the connection, the command timeout ramps the wheels to zero).

* :mod:`~mecanum_drive.ros2.gate`: what happens to a ``cmd_vel`` message before it becomes a
  ``set_twist`` (pure);
* :mod:`~mecanum_drive.ros2.wheels`: the wheels' joint states from the health payload (pure);
* :mod:`~mecanum_drive.ros2.convert`: plain data to rclpy messages;
* :mod:`~mecanum_drive.ros2.node`: the node and its lifecycle (rclpy, the ``ros2`` extra).

The messages are :mod:`mecanum_drive.telemetry.messages`' mapping, the same as the daemon's
MCAP recording and Foxglove live view.
"""
