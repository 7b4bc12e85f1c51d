"""The one log format of every command's stderr: logfmt (default), JSON lines or plain text.

logfmt (``key=value``, values quoted when needed) reads well in a terminal and in
``journalctl``, and tools (``lnav``, Loki, ``hl``) parse it.  Every line carries its UTC wall
time (``ts``, millisecond resolution), so a log copied off the robot keeps its times.  The CLI
shell installs it (:func:`install`) before any command runs; :func:`startup_message` is the
first line of every long-running command (run, sim, monitor, jog): what runs, and where.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Sequence
from typing import Any, TextIO

from mecanum_drive import __version__

#: The styles :func:`install` knows (``--log-format``).
STYLES: tuple[str, ...] = ("logfmt", "json", "text")
#: The ``text`` style: what ``logging.basicConfig`` would print, with the time.
TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"

#: LogRecord attributes that are not ``extra=`` fields.
_STANDARD = frozenset(logging.makeLogRecord({}).__dict__) | {"message", "asctime", "taskName"}


def _logfmt_value(value: object) -> str:
    text = str(value)
    if text and not any(c in text for c in ' ="\\\n\t'):
        return text
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def _fields(record: logging.LogRecord) -> dict[str, Any]:
    fields: dict[str, Any] = {
        "ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
        + f".{int(record.msecs):03d}Z",
        "level": record.levelname.lower(),
        "logger": record.name,
        "thread": record.threadName,
        "msg": record.getMessage(),
    }
    for key, value in record.__dict__.items():
        if key not in _STANDARD and not key.startswith("_"):
            fields[key] = value
    return fields


class LogfmtFormatter(logging.Formatter):
    """``ts=... level=info logger=... thread=... msg="..." [extra=...] [exc="..."]``."""

    def format(self, record: logging.LogRecord) -> str:
        fields = _fields(record)
        if record.exc_info:
            fields["exc"] = self.formatException(record.exc_info)
        return " ".join(f"{k}={_logfmt_value(v)}" for k, v in fields.items())


class JsonFormatter(logging.Formatter):
    """One JSON object per line, the same keys as :class:`LogfmtFormatter`."""

    def format(self, record: logging.LogRecord) -> str:
        fields = _fields(record)
        if record.exc_info:
            fields["exc"] = self.formatException(record.exc_info)
        return json.dumps(fields, default=str)


class _ShellHandler(logging.StreamHandler[TextIO]):
    """The handler :func:`install` adds; a second :func:`install` replaces it (and only it)."""


def formatter(style: str) -> logging.Formatter:
    """The formatter of ``style`` (one of :data:`STYLES`).

    :raises ValueError: an unknown style.
    """
    if style == "logfmt":
        return LogfmtFormatter()
    if style == "json":
        return JsonFormatter()
    if style == "text":
        return logging.Formatter(TEXT_FORMAT)
    raise ValueError(f"unknown log format {style!r}, expected one of {', '.join(STYLES)}")


def install(style: str, level: int, stream: TextIO) -> logging.Handler:
    """Log records of ``level`` and above to ``stream`` in ``style``, for the whole process.

    Adds one handler to the root logger and sets the root level; handlers others installed
    (pytest's capture, an embedding application's) are left alone.  Calling it again replaces
    the handler of the previous call.
    """
    root = logging.getLogger()
    for old in [h for h in root.handlers if isinstance(h, _ShellHandler)]:
        root.removeHandler(old)
    handler = _ShellHandler(stream)
    handler.setFormatter(formatter(style))
    root.addHandler(handler)
    root.setLevel(level)
    return handler


def startup_message(command: str, robot_name: str, parts: Sequence[str]) -> str:
    """The startup line of a long-running command.

    ``mecanum-drive 0.3.0 run: robot 'base', bus socketcan:can0, socket /run/x.sock, hardware``

    :param command: the subcommand (``run``, ``sim``, ``monitor``, ``jog``).
    :param robot_name: the configuration's ``robot_name``.
    :param parts: what else says where it runs (bus, socket, simulated or not), in order.
    """
    return ", ".join([f"mecanum-drive {__version__} {command}: robot {robot_name!r}", *parts])
