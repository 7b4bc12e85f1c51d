"""``mecanum-drive run``: the daemon (bus, control loop, odometry, local socket API).

Runs until SIGTERM, SIGINT or SIGHUP, then shuts down safely (zero commands, DISARM, bus closed,
socket removed) and exits 0.  Exit status 78: configuration error at start (a message naming the
key, no traceback; systemd's ``RestartPreventExitStatus=78`` keeps it from restarting in a loop);
1: runtime fault (bus, a dead thread, a stalled loop), after the same safe shutdown; 2: a bad
argument (an ``--record FILE.mcap`` or ``--foxglove`` whose extra is not installed, too).  Logs
at info by default: the startup line says what runs where.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from mecanum_drive.cli.common import (
    LONG_RUNNING_LOG_LEVEL,
    add_bus_options,
    add_config_option,
    load_with_overrides,
    refuse_unconfigurable_bus_options,
)
from mecanum_drive.cli.shell import EXIT_OK


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "run",
        help="run the daemon: CAN bus, control loop, odometry and the local socket API",
        description="Run the bridge as one long-lived process: it owns the CAN bus, runs the "
        "control loop and the odometry, and serves the local socket API (docs/api.md).  "
        "SIGTERM/SIGINT/SIGHUP: zero commands, DISARM, exit 0.  Exit 78 on a configuration "
        "error, 1 on a runtime fault, 2 on a bad argument.",
    )
    add_config_option(parser)
    add_bus_options(parser, unconfigurable=False)
    parser.add_argument(
        "--simulate",
        action="store_true",
        help="run the simulated wheel firmware in this process, on python-can's virtual bus "
        "(a channel unique to the process) unless --interface/--channel name another bus",
    )
    parser.add_argument(
        "--record",
        type=Path,
        metavar="FILE",
        help="write every CAN frame (received and sent) to FILE: candump .log, .asc or .blf; "
        "or to FILE.mcap the frames and the drive's odometry, joint states, diagnostics, "
        "commanded twist (and with --simulate the ground truth) as ROS 2 messages "
        "(needs the mcap extra; docs/ros2.md)",
    )
    parser.add_argument(
        "--foxglove",
        type=_listen_address,
        metavar="[HOST:]PORT",
        help="serve the Foxglove live view (the channels of an .mcap recording) on a websocket "
        "at PORT, on loopback unless HOST is given (needs the foxglove extra; docs/ros2.md)",
    )
    parser.add_argument(
        "--sim-control",
        metavar="SOCKET",
        help="with --simulate: serve the simulator's control socket at SOCKET, for "
        "'mecanum-drive sim-inject --control SOCKET'",
    )
    parser.add_argument(
        "--socket",
        metavar="PATH",
        help="the API socket's path (overrides daemon.socket_path)",
    )
    parser.set_defaults(handler=_run, default_log_level=LONG_RUNNING_LOG_LEVEL)


def _listen_address(text: str) -> Any:
    from mecanum_drive.telemetry.foxglove_sink import parse_listen_address

    try:
        return parse_listen_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def _run(args: argparse.Namespace) -> int:
    from mecanum_drive.bus.recording import MCAP_SUFFIX, check_recording_path
    from mecanum_drive.daemon.app import Daemon, DaemonSettings
    from mecanum_drive.errors import UsageError

    refuse_unconfigurable_bus_options(args, "run")
    if args.sim_control is not None and not args.simulate:
        raise UsageError("--sim-control: only with --simulate (the simulator runs in the daemon)")
    cfg = load_with_overrides(args)
    if args.record is not None:
        check_recording_path(args.record, "--record", for_writing=True)
        if args.record.suffix.lower() == MCAP_SUFFIX:
            from mecanum_drive.telemetry.mcap_sink import check_available

            check_available()
    if args.foxglove is not None:
        from mecanum_drive.telemetry.foxglove_sink import check_available as foxglove_available

        foxglove_available()
    socket_path = os.path.abspath(args.socket) if args.socket else None
    daemon = Daemon(
        DaemonSettings(
            cfg=cfg,
            simulate=bool(args.simulate),
            record=args.record,
            socket_path=socket_path,
            simulate_on_configured_bus=getattr(args, "interface", None) is not None
            or getattr(args, "channel", None) is not None,
            foxglove=args.foxglove,
            sim_control=os.path.abspath(args.sim_control) if args.sim_control else None,
        )
    )
    daemon.run()
    return EXIT_OK
