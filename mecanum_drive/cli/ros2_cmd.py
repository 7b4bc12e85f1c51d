"""``mecanum-drive ros2``: the drive as a ROS 2 node, a client of the running daemon.

Needs the ``ros2`` extra (``pip install 'mecanum-drive[ros2]'``: rclpy, Fast DDS and the message
packages as wheels, no ROS install).  ROS arguments go after ``--ros-args``, as for any ROS 2
node.  Runs until SIGTERM, SIGINT or SIGHUP (zero twist, then disarm with ``disarm_on_exit``;
exit 0).  Exit status 1: no daemon answers on the socket, or it went away; 2: the extra is not
installed, or a bad argument; 78: a bad configuration or ROS parameter.  docs/ros2.md.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

from mecanum_drive.cli.common import LONG_RUNNING_LOG_LEVEL, add_config_option, load_with_overrides
from mecanum_drive.cli.shell import EXIT_OK
from mecanum_drive.errors import UsageError

_DESCRIPTION = """\
Run the ROS 2 node of the drive: cmd_vel in (TwistStamped, or Twist with use_stamped_vel:=false),
odom, /tf, joint_states and /diagnostics out, and the services ~/arm, ~/disarm, ~/estop,
~/clear_faults and ~/reset_odometry (std_srvs/Trigger).  The node is a client of the daemon's
socket API: the daemon (mecanum-drive run) keeps the bus and every safety rule, and a node that
dies leaves the wheels stopping.  Parameters, topics and QoS: docs/ros2.md.

    mecanum-drive run --simulate --socket /tmp/drive.sock &
    mecanum-drive ros2 --socket /tmp/drive.sock --ros-args -p publish_rate:=50.0

Exit status: 0 after SIGTERM, SIGINT or SIGHUP; 1 when no daemon answers or it goes away; 2 when
the ros2 extra is missing (pip install 'mecanum-drive[ros2]'); 78 for a bad configuration or
ROS parameter."""


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "ros2",
        help="run the ROS 2 node (cmd_vel, odom, joint_states, diagnostics, services)",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_option(parser)
    parser.add_argument(
        "--socket",
        metavar="PATH",
        help="the daemon's socket (default: daemon.socket_path of the configuration)",
    )
    parser.add_argument(
        "--ros-args",
        dest="ros_args",
        nargs=argparse.REMAINDER,
        default=[],
        metavar="ARG",
        help="everything after it goes to rclpy (-p NAME:=VALUE, -r FROM:=TO, --params-file F)",
    )
    parser.set_defaults(handler=_run, default_log_level=LONG_RUNNING_LOG_LEVEL)


def _run(args: argparse.Namespace) -> int:
    try:
        from mecanum_drive.ros2.node import BridgeSettings, Ros2Bridge
    except ImportError as exc:
        raise UsageError(
            f"ros2: rclpy and the ROS 2 message packages are not installed ({exc}); "
            "pip install 'mecanum-drive[ros2]'"
        ) from exc
    cfg = load_with_overrides(args)
    socket_path = os.path.abspath(args.socket) if args.socket else cfg.daemon.socket_path
    Ros2Bridge(
        BridgeSettings(cfg=cfg, socket_path=socket_path, ros_args=tuple(args.ros_args))
    ).run()
    return EXIT_OK
