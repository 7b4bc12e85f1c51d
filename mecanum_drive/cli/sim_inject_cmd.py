"""``mecanum-drive sim-inject``: send a fault to a running simulator's control socket.

What it does, its examples and its exit statuses are its ``--help`` text, ``_DESCRIPTION``
(plain text: argparse prints it as written).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import yaml

from mecanum_drive.cli.shell import EXIT_OK
from mecanum_drive.errors import DriveError, UsageError

#: Seconds to wait for the simulator's reply.
REPLY_TIMEOUT_S = 5.0

_DESCRIPTION = """\
Send a fault to a running simulator's control socket.  The simulator must run with
--control SOCKET.  EVENT is one scenario event as YAML (a flow mapping on the command line),
with after_s (seconds from now, default 0) instead of at_s:

    mecanum-drive sim-inject --control /tmp/sim.sock '{fault: silence, wheel: rear_right}'
    mecanum-drive sim-inject --control /tmp/sim.sock --truth
    mecanum-drive sim-inject --control /tmp/sim.sock --faults

The reply is printed as JSON on stdout.  Exit status: 0 when the simulator accepted the
request, 2 when it refused it (every bad key is named on stderr) or EVENT is not YAML, 1 when
nobody answers at SOCKET."""


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "sim-inject",
        help="inject a fault into a running 'mecanum-drive sim --control SOCKET'",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--control", required=True, metavar="SOCKET", help="the simulator's control socket"
    )
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("event", nargs="?", metavar="EVENT", help="the fault, as YAML")
    what.add_argument("--truth", action="store_true", help="print the ground truth now")
    what.add_argument("--faults", action="store_true", help="print the fault log")
    parser.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from mecanum_drive.sim.control import sim_request

    request: dict[str, Any]
    if args.truth:
        request = {"op": "truth"}
    elif args.faults:
        request = {"op": "faults"}
    else:
        try:
            event = yaml.safe_load(args.event)
        except yaml.YAMLError as exc:
            # PyYAML's message spans lines (the mark and a caret): one line here.
            raise UsageError(f"EVENT is not YAML: {' '.join(str(exc).split())}") from exc
        if not isinstance(event, dict):
            raise UsageError(
                "EVENT must be a mapping, e.g. '{fault: silence, wheel: rear_right, duration_s: 3}'"
            )
        if "op" in event:
            raise UsageError("EVENT must not have an 'op' key")
        request = {"op": "inject", **event}
    try:
        reply = sim_request(args.control, request, timeout_s=REPLY_TIMEOUT_S)
    except OSError as exc:
        raise DriveError(
            f"no simulator answers at {args.control!r}: {exc.strerror or exc}"
        ) from exc
    print(json.dumps(reply, indent=2))
    if not reply.get("ok"):
        error = reply.get("error", {})
        issues = error.get("issues", []) or [{"key": "", "message": error.get("message")}]
        raise UsageError("; ".join(f"refused: {i['key']}: {i['message']}" for i in issues))
    return EXIT_OK
