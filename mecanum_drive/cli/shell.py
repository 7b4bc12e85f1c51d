"""The ``mecanum-drive`` command line: subcommand registry and the one place where exceptions
become exit codes.

Each subcommand lives in ``mecanum_drive/cli/<name>.py`` and exposes
``register(subparsers)``, which adds its parser and sets ``handler`` (``args -> int``) as a
default.  Heavy imports (numpy, filterpy, python-can) happen inside handlers, so ``--help`` and
light commands stay fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from typing import NoReturn

from mecanum_drive import __version__
from mecanum_drive.errors import ConfigError, MecanumDriveError, UsageError

#: Exit statuses (sysexits' EX_CONFIG for configuration errors, as systemd units expect).
EXIT_OK = 0
EXIT_RUNTIME_FAULT = 1
EXIT_USAGE = 2
EXIT_CONFIG = 78
EXIT_INTERRUPTED = 130

#: Subcommand modules, in the order ``--help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "mecanum_drive.cli.config_cmd",
    "mecanum_drive.cli.kinematics_cmd",
    "mecanum_drive.cli.run_cmd",
    "mecanum_drive.cli.replay_cmd",
    "mecanum_drive.cli.monitor_cmd",
    "mecanum_drive.cli.jog_cmd",
    "mecanum_drive.cli.sim_cmd",
    "mecanum_drive.cli.sim_inject_cmd",
)

log = logging.getLogger("mecanum_drive")


class OneLineErrorParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are a single line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every registered subcommand."""
    parser = OneLineErrorParser(
        prog="mecanum-drive",
        description="Bridge between a robot computer and the four CAN wheel boards of a "
        "mecanum robot.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument(
        "--log-level",
        default="warning",
        choices=["debug", "info", "warning", "error"],
        help="log level on stderr (default: warning)",
    )
    subparsers = parser.add_subparsers(
        dest="command", metavar="COMMAND", parser_class=OneLineErrorParser
    )
    subparsers.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=getattr(logging, args.log_level.upper()),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        status: int = args.handler(args)
    except UsageError as exc:
        print(f"mecanum-drive: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ConfigError as exc:
        print(f"mecanum-drive: configuration error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except MecanumDriveError as exc:
        print(f"mecanum-drive: error: {exc}", file=sys.stderr)
        return EXIT_RUNTIME_FAULT
    return status
