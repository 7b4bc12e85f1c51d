"""The ``mecanum-drive`` command line: subcommand registry, global options, the log format, and
the one place where exceptions become exit statuses.

Each subcommand lives in ``mecanum_drive/cli/<name>_cmd.py`` and exposes
``register(subparsers)``, which adds its parser and sets ``handler`` (``args -> int``) as a
default.  Heavy imports (numpy, filterpy) happen inside handlers, so ``--help`` and light
commands stay fast.  Handlers return a status or raise; they print no error themselves:

=====  ==========================================================================================
0      success
1      runtime fault (:class:`~mecanum_drive.errors.MecanumDriveError`: the bus, a dead thread, a
       daemon that does not answer), or an unexpected exception (a bug: one line naming it, the
       traceback with ``--debug``)
2      usage error: a bad argument (argparse, at parse time) or one that parsed but cannot be
       used (:class:`~mecanum_drive.errors.UsageError`)
78     configuration error (sysexits' ``EX_CONFIG``; systemd's ``RestartPreventExitStatus=78``)
130    interrupted (SIGINT reached the command as ``KeyboardInterrupt``)
141    stdout closed by its reader (``replay x.log | head``): what a shell reports for a tool
       killed by SIGPIPE (128 + 13), without a traceback
=====  ==========================================================================================

The long-running commands (run, sim, monitor, jog) handle SIGINT/SIGTERM/SIGHUP themselves
(:mod:`mecanum_drive.runtime.signals`) and document their own statuses.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import sys
import traceback
from collections.abc import Sequence
from typing import Any, NoReturn

from mecanum_drive import __version__
from mecanum_drive.errors import ConfigError, MecanumDriveError, UsageError

#: Exit statuses (see the module docstring).
EXIT_OK = 0
EXIT_RUNTIME_FAULT = 1
EXIT_USAGE = 2
EXIT_CONFIG = 78
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141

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
    "mecanum_drive.cli.calibrate_cmd",
    "mecanum_drive.cli.ros2_cmd",
)

LOG_LEVELS: tuple[str, ...] = ("debug", "info", "warning", "error")
#: The log level of commands that do not set ``default_log_level`` (one-shot commands: their
#: result is their output, and info lines would only be noise around it).
DEFAULT_LOG_LEVEL = "warning"
DEFAULT_LOG_FORMAT = "logfmt"

_PROG = "mecanum-drive"

log = logging.getLogger("mecanum_drive")


class CommandParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr with exit status 2, and which
    accepts the global options (``--log-level``, ``--log-format``, ``--debug``).

    Every parser of the command line is one (subcommand parsers inherit the class), so the
    global options work before and after the subcommand.  Their default is
    ``argparse.SUPPRESS``: a subcommand's parser that did not see one leaves the value the top
    parser found; :func:`global_options` supplies the defaults.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        group = self.add_argument_group("global options (before or after the command)")
        group.add_argument(
            "--log-level",
            choices=LOG_LEVELS,
            default=argparse.SUPPRESS,
            help="log level on stderr (default: info for run, sim, monitor and jog, warning for "
            "the others)",
        )
        group.add_argument(
            "--log-format",
            choices=("logfmt", "json", "text"),
            default=argparse.SUPPRESS,
            help=f"format of the log lines on stderr (default: {DEFAULT_LOG_FORMAT})",
        )
        group.add_argument(
            "--debug",
            action="store_true",
            default=argparse.SUPPRESS,
            help="on an error, print the traceback too",
        )

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every registered subcommand."""
    parser = CommandParser(
        prog=_PROG,
        description="Bridge between a robot computer and the four CAN wheel boards of a "
        "mecanum robot.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(
        dest="command", metavar="COMMAND", parser_class=CommandParser
    )
    subparsers.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def global_options(args: argparse.Namespace) -> tuple[str, str, bool]:
    """(log level, log format, debug) of parsed ``args``, defaults filled in."""
    level = str(
        getattr(args, "log_level", None) or getattr(args, "default_log_level", DEFAULT_LOG_LEVEL)
    )
    style = str(getattr(args, "log_format", DEFAULT_LOG_FORMAT))
    return level, style, bool(getattr(args, "debug", False))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status (argparse exits 2 on a bad argument)."""
    from mecanum_drive.runtime import log_format

    args = build_parser().parse_args(argv)
    level, style, debug = global_options(args)
    log_format.install(style, getattr(logging, level.upper()), sys.stderr)
    try:
        status: int = args.handler(args)
        # Inside the try: a reader that went away shows here, not at interpreter exit.
        sys.stdout.flush()
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except UsageError as exc:
        return _fail(EXIT_USAGE, f"error: {exc}", debug)
    except ConfigError as exc:
        return _fail(EXIT_CONFIG, f"configuration error: {_config_text(exc)}", debug)
    except KeyboardInterrupt:
        return _fail(EXIT_INTERRUPTED, "interrupted", debug)
    except MecanumDriveError as exc:
        return _fail(EXIT_RUNTIME_FAULT, f"error: {exc}", debug)
    except Exception as exc:
        hint = "" if debug else " (a bug; rerun with --debug for the traceback)"
        message = f"error: unexpected {type(exc).__name__}: {exc}{hint}"
        return _fail(EXIT_RUNTIME_FAULT, message, debug)
    return status


def _fail(status: int, message: str, debug: bool) -> int:
    """Print the traceback (with ``--debug``) and the one line; return ``status``."""
    with contextlib.suppress(BrokenPipeError):  # stdout may be the pipe that broke
        sys.stdout.flush()
    if debug:
        traceback.print_exc(file=sys.stderr)
    print(f"{_PROG}: {message}", file=sys.stderr)
    return status


def _config_text(exc: ConfigError) -> str:
    """One problem on the line itself; several as a list under it."""
    if len(exc.issues) == 1:
        return f"{exc.source}: {exc.issues[0]}"
    return str(exc)


def _silence_stdout() -> None:
    """Point stdout's descriptor at /dev/null: the interpreter's last flush of what is still
    buffered would raise again ("Exception ignored ... BrokenPipeError")."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # replaced (pytest's capture): nothing to do
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
    finally:
        os.close(devnull)
