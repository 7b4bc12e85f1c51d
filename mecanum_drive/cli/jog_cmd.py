"""``mecanum-drive jog`` (also ``mecanum-jog``): drive the robot from the keyboard (docs/jog.md).

By default the jog talks to the daemon (``mecanum-drive run``) over its socket.  ``--direct``
runs the jog's own control loop on the bus instead, for bring-up without a daemon; only one
program may own the bus, so ``--direct`` is refused while a daemon answers on the socket.
``--direct --simulate`` runs it against the simulated firmware, in this process.

Exit status: 0 after quitting (or SIGTERM/SIGHUP), 130 after SIGINT, 2 on a usage error (no
terminal, bad option), 1 when the drive cannot be reached, 78 on a configuration error (the
shell maps the errors: :mod:`mecanum_drive.cli.shell`).
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mecanum_drive.cli.common import (
    LONG_RUNNING_LOG_LEVEL,
    add_bus_options,
    add_config_option,
    given_bus_options,
    load_with_overrides,
    positive_float,
    refuse_unconfigurable_bus_options,
)
from mecanum_drive.config import RobotConfig
from mecanum_drive.errors import UsageError

log = logging.getLogger("mecanum_drive.jog")

_DESCRIPTION = """\
Drive the robot from the keyboard, in a plain terminal (SSH works).  Keys as in ROS
teleop_twist_keyboard: u i o / j k l / m , . drive and turn, Shift (U I O J L M < >) strafes,
q/z w/x e/c scale the speeds, space or k stops, ! or E is the latched e-stop, r clears faults
and arms, Esc quits (Ctrl-C at once).  The robot moves only while keys keep arriving: hold a
key and it moves, release it and it stops.

By default the jog talks to the running daemon (mecanum-drive run) over its socket.  With
--direct it runs its own control loop on the CAN bus instead.  Only one program may own the
bus: --direct is refused while a daemon answers on the socket."""


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "jog",
        help="drive the robot from the keyboard (full-screen; daemon socket or --direct)",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(parser)
    parser.set_defaults(handler=_run, default_log_level=LONG_RUNNING_LOG_LEVEL)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The jog's options (shared by ``mecanum-drive jog`` and ``mecanum-jog``)."""
    add_config_option(parser)
    parser.add_argument(
        "--socket",
        type=Path,
        metavar="PATH",
        help="the daemon's socket (default: from the configuration)",
    )
    parser.add_argument(
        "--direct",
        action="store_true",
        help="run our own control loop on the bus instead of using the daemon "
        "(refused while a daemon answers: only one program may own the bus)",
    )
    parser.add_argument(
        "--simulate",
        action="store_true",
        help="with --direct: drive the simulated firmware in this process (no hardware)",
    )
    add_bus_options(parser, unconfigurable=False)
    parser.add_argument(
        "--deadman-timeout",
        type=positive_float,
        metavar="S",
        help="stop this long after a new key (default jog.deadman_timeout_s; must exceed "
        "your terminal's key-repeat delay)",
    )
    parser.add_argument(
        "--repeat-timeout",
        type=positive_float,
        metavar="S",
        help="stop this long after the last repeat of a held key (default jog.repeat_timeout_s)",
    )
    parser.add_argument(
        "--keep-armed",
        action="store_true",
        help="do not disarm on exit (zero is always sent)",
    )


def _jog_config(cfg: RobotConfig, args: argparse.Namespace) -> RobotConfig:
    """Apply the command-line overrides to the ``jog`` section, validated as the file is."""
    from mecanum_drive.config import parse_config

    overrides: dict[str, Any] = {}
    if args.deadman_timeout is not None:
        overrides["deadman_timeout_s"] = args.deadman_timeout
    if args.repeat_timeout is not None:
        overrides["repeat_timeout_s"] = args.repeat_timeout
    if args.keep_armed:
        overrides["disarm_on_exit"] = False
    if not overrides:
        return cfg
    data = cfg.to_dict()
    data["jog"].update(overrides)
    return parse_config(data, "command line")


def socket_path(cfg: RobotConfig, args: argparse.Namespace) -> Path:
    """``--socket``, or the daemon's socket from the configuration."""
    if args.socket is not None:
        return Path(args.socket)
    from mecanum_drive.jog.session import default_socket_path

    return default_socket_path(cfg)


def _run(args: argparse.Namespace) -> int:
    needs_direct = given_bus_options(args) + (["--simulate"] if args.simulate else [])
    if not args.direct and needs_direct:
        raise UsageError(
            f"{'/'.join(needs_direct)}: bus options and --simulate need --direct (otherwise "
            "the daemon owns the bus)"
        )
    refuse_unconfigurable_bus_options(args, "jog --direct")
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise UsageError("the jog is a full-screen program: run it in a terminal")
    cfg = _jog_config(load_with_overrides(args), args)
    path = socket_path(cfg, args)
    from mecanum_drive.jog.app import JogApp
    from mecanum_drive.jog.session import DriveSession
    from mecanum_drive.runtime.log_format import startup_message

    session: DriveSession
    if args.direct:
        from mecanum_drive.jog.session import DirectSession, daemon_answers

        if daemon_answers(path):
            raise UsageError(
                f"a daemon answers on {path}: it owns the bus; run the jog without --direct, "
                "or stop the daemon first"
            )
        session = DirectSession(cfg, simulate=args.simulate)
    else:
        from mecanum_drive.jog.session import DaemonSession

        session = DaemonSession(path, cfg)
    # Before the full screen takes the terminal: the line is there again after the jog exits.
    log.info(startup_message("jog", cfg.robot_name, [session.description]))
    return JogApp(session, cfg).run()


def main(argv: Sequence[str] | None = None) -> int:
    """The ``mecanum-jog`` console script: ``mecanum-drive jog`` with the same options."""
    from mecanum_drive.cli.shell import main as cli_main

    return cli_main(["jog", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
