"""``mecanum-drive run``: the daemon (bus, control loop, odometry, local socket API).

Runs until SIGTERM, SIGINT or SIGHUP, then shuts down safely (zero commands, DISARM, bus closed,
socket removed) and exits 0.  Exit status 78: configuration error at start (a message naming the
key, no traceback; systemd's ``RestartPreventExitStatus=78`` keeps it from restarting in a loop);
1: runtime fault (bus, a dead thread, a stalled loop), after the same safe shutdown; 2: a bad
argument.  Logs at info by default: the startup line says what runs where.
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
        help="write every CAN frame (received and sent) to FILE: candump .log, .asc or .blf",
    )
    parser.add_argument(
        "--socket",
        metavar="PATH",
        help="the API socket's path (overrides daemon.socket_path)",
    )
    parser.set_defaults(handler=_run, default_log_level=LONG_RUNNING_LOG_LEVEL)


def _run(args: argparse.Namespace) -> int:
    from mecanum_drive.bus.recording import check_recording_path
    from mecanum_drive.daemon.app import Daemon, DaemonSettings

    refuse_unconfigurable_bus_options(args, "run")
    cfg = load_with_overrides(args)
    if args.record is not None:
        check_recording_path(args.record, "--record", for_writing=True)
    socket_path = os.path.abspath(args.socket) if args.socket else None
    daemon = Daemon(
        DaemonSettings(
            cfg=cfg,
            simulate=bool(args.simulate),
            record=args.record,
            socket_path=socket_path,
            simulate_on_configured_bus=getattr(args, "interface", None) is not None
            or getattr(args, "channel", None) is not None,
        )
    )
    daemon.run()
    return EXIT_OK
