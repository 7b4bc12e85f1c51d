"""Structured log lines for the daemon's stderr: logfmt (default) or JSON lines.

logfmt (``key=value``, values quoted when needed) reads well in a terminal and in
``journalctl``, and tools (``lnav``, Loki, ``hl``) parse it.  Every line carries its UTC wall
time (``ts``, millisecond resolution), so a log copied off the robot keeps its times.
"""

from __future__ import annotations

import json
import logging
import time
from typing import Any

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


def install(style: str) -> None:
    """Give every handler of the root logger the formatter of ``style`` (logfmt, json, text)."""
    if style == "text":
        return
    formatter: logging.Formatter = JsonFormatter() if style == "json" else LogfmtFormatter()
    root = logging.getLogger()
    if not root.handlers:
        logging.basicConfig()
    for handler in root.handlers:
        handler.setFormatter(formatter)
