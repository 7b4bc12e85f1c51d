"""``mecanum-drive monitor``: the CAN bus decoded live with the DBC, one row per message and node.

Columns: rate (over a sliding window) against the DBC's cycle rate, age of the newest frame,
frames counted, frame checks (CRC, length, range, alive-counter repeats and skips) and the
newest decoded signals.  Faults (a board in FAULT or with fault bits, bad frames, counter
repeats, error frames, an e-stop on the bus) are marked ``!!`` (red when live); warnings (stale,
counter skips, ids outside the DBC) ``!``.  The monitor only listens, so it can run next to the
daemon on SocketCAN.

``--once`` listens for ``--duration`` seconds (default 1), prints the table (or ``--json``) and
exits: status 0 when at least one frame decoded cleanly, 1 when none did (a silent bus or
nothing but garbage), also 1 with ``--strict`` when any row is marked as a fault.  The live
view runs until Ctrl-C (status 0) or ``--duration``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
from collections.abc import Iterator
from types import FrameType
from typing import Any

from mecanum_drive.cli.common import (
    add_bus_options,
    add_config_option,
    load_with_overrides,
    positive_float,
)
from mecanum_drive.cli.shell import EXIT_OK, EXIT_RUNTIME_FAULT

#: ``--once`` listening window when ``--duration`` is not given, s.
DEFAULT_ONCE_DURATION_S = 1.0


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "monitor",
        help="decode the CAN bus live: one row per message and node, faults highlighted",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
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
    parser.set_defaults(handler=_run)


@contextlib.contextmanager
def _stop_on_signals(stop: Any) -> Iterator[None]:
    """SIGINT and SIGTERM end the monitor cleanly; the previous handlers come back after."""

    def handler(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _run(args: argparse.Namespace) -> int:
    if (args.json or args.strict) and not args.once:
        print("mecanum-drive monitor: error: --json and --strict need --once", file=sys.stderr)
        return 2
    from firmware_proto.codec import default_codec
    from mecanum_drive.bus.can_port import open_bus
    from mecanum_drive.monitor.listener import Listener, run_live, snapshot
    from mecanum_drive.monitor.render import render_plain
    from mecanum_drive.monitor.table import DEFAULT_WINDOW_S, BusTable, Severity

    cfg = load_with_overrides(args)
    source = f"{cfg.can.interface}:{cfg.can.channel}"
    duration = args.duration
    if args.once and duration is None:
        duration = DEFAULT_ONCE_DURATION_S
    window = args.window or (duration if args.once else DEFAULT_WINDOW_S)
    table = BusTable(default_codec(), window_s=window)
    bus = open_bus(cfg.can)
    try:
        listener = Listener(bus, table)
        with _stop_on_signals(listener.stop):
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
        print(
            f"mecanum-drive monitor: no frame decoded on {source} in {duration:g} s",
            file=sys.stderr,
        )
        return EXIT_RUNTIME_FAULT
    if args.strict and any(r.severity is Severity.FAULT for r in rows):
        return EXIT_RUNTIME_FAULT
    return EXIT_OK
