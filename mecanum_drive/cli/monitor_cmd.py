"""``mecanum-drive monitor``: the CAN bus decoded live with the DBC, one row per message and node.

Columns, marks and exit statuses are its ``--help`` text, ``_DESCRIPTION`` (plain text:
argparse prints it as written); docs/jog.md has the same with a table.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import Any

from mecanum_drive.cli.common import (
    LONG_RUNNING_LOG_LEVEL,
    add_bus_options,
    add_config_option,
    load_with_overrides,
    open_bus,
    positive_float,
)
from mecanum_drive.cli.shell import EXIT_OK, EXIT_RUNTIME_FAULT
from mecanum_drive.errors import DriveError, UsageError

log = logging.getLogger("mecanum_drive.monitor")

#: ``--once`` listening window when ``--duration`` is not given, s.
DEFAULT_ONCE_DURATION_S = 1.0

_DESCRIPTION = f"""\
The CAN bus decoded live with the DBC, one row per message and node.

Columns: rate (over a sliding window) against the DBC's cycle rate, age of the newest frame,
frames counted, frame checks (CRC, length, range, alive-counter repeats and skips) and the
newest decoded signals.  Faults (a board in FAULT or with fault bits, bad frames, counter
repeats, error frames, an e-stop on the bus) are marked !! (red when live); warnings (stale,
counter skips, ids outside the DBC) !.  The monitor only listens, so it can run next to the
daemon on SocketCAN.

--once listens for --duration seconds (default {DEFAULT_ONCE_DURATION_S:g}), prints the
table (or --json) and exits: status 0 when at least one frame decoded cleanly, 1 when none did
(a silent bus or nothing but garbage), also 1 with --strict when any row is marked as a fault.
The live view runs until Ctrl-C, SIGTERM or SIGHUP (status 0) or --duration."""


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "monitor",
        help="decode the CAN bus live: one row per message and node, faults highlighted",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_option(parser)
    add_bus_options(parser)
    parser.add_argument(
        "--once",
        action="store_true",
        help="listen for --duration seconds, print a snapshot table and exit",
    )
    parser.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help=f"listening time (default with --once: {DEFAULT_ONCE_DURATION_S:g} s; live: "
        "until Ctrl-C)",
    )
    parser.add_argument(
        "--window",
        type=positive_float,
        metavar="S",
        help="rate window, s (default 2; with --once the whole --duration)",
    )
    parser.add_argument(
        "--refresh", type=positive_float, default=4.0, metavar="HZ", help="live redraws per second"
    )
    parser.add_argument("--json", action="store_true", help="with --once: print JSON rows")
    parser.add_argument(
        "--strict", action="store_true", help="with --once: exit 1 when any row shows a fault"
    )
    parser.set_defaults(handler=_run, default_log_level=LONG_RUNNING_LOG_LEVEL)


def _run(args: argparse.Namespace) -> int:
    if (args.json or args.strict) and not args.once:
        raise UsageError("--json and --strict need --once")
    from firmware_proto.codec import default_codec
    from mecanum_drive.monitor.listener import Listener, run_live, snapshot
    from mecanum_drive.monitor.render import render_plain
    from mecanum_drive.monitor.table import DEFAULT_WINDOW_S, BusTable, Severity
    from mecanum_drive.runtime.log_format import startup_message
    from mecanum_drive.runtime.signals import ExitRequest

    cfg = load_with_overrides(args)
    source = f"{cfg.can.interface}:{cfg.can.channel}"
    duration = args.duration
    if args.once and duration is None:
        duration = DEFAULT_ONCE_DURATION_S
    window = args.window or (duration if args.once else DEFAULT_WINDOW_S)
    table = BusTable(default_codec(), window_s=window)
    bus = open_bus(cfg, args)
    log.info(
        startup_message(
            "monitor",
            cfg.robot_name,
            [
                f"bus {source}",
                "listening only",
                f"once for {duration:g} s" if args.once else "live",
            ],
        )
    )
    try:
        with ExitRequest().capture() as stop:
            listener = Listener(bus, table, stop=stop)
            if not args.once:
                run_live(
                    listener,
                    source,
                    sys.stdout,
                    refresh_hz=args.refresh,
                    duration_s=duration,
                    ansi=sys.stdout.isatty(),
                )
                return EXIT_OK
            rows = snapshot(listener, duration)
            head = listener.head(source)
    finally:
        bus.shutdown()
    if args.json:
        print(json.dumps({"summary": head, "rows": [r.to_dict() for r in rows]}, indent=2))
    else:
        print("\n".join(render_plain(head, rows)))
    if table.decoded_frames == 0:
        raise DriveError(f"no frame decoded on {source} in {duration:g} s")
    if args.strict and any(r.severity is Severity.FAULT for r in rows):
        return EXIT_RUNTIME_FAULT
    return EXIT_OK
