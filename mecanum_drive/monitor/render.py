"""The bus monitor's text: rows of :class:`~mecanum_drive.monitor.table.BusTable` as a table.

Pure.  The plain form (``--once``, pipes) marks a faulted row with ``!!`` and a warning with
``!`` in the first column and names the reason at the end; the live form colours the same rows
with ANSI escapes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from mecanum_drive.monitor.table import Row, Severity

HEADER = (
    f"   {'message':<17} {'node':>4} {'id':>6} {'rate Hz':>8} {'dbc Hz':>7} {'age s':>7} "
    f"{'frames':>7}  {'checks':<18} signals"
)

_MARK = {Severity.OK: "  ", Severity.WARN: "! ", Severity.FAULT: "!!"}
_ANSI = {Severity.OK: "", Severity.WARN: "\x1b[33;1m", Severity.FAULT: "\x1b[41;97;1m"}
_RESET = "\x1b[0m"


def format_value(value: Any) -> str:
    """One signal value: floats to 3 decimals, flag lists joined with ``|`` (``-`` if empty)."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3f}"
    if isinstance(value, list | tuple):
        return "|".join(str(v) for v in value) if value else "-"
    return str(value)


def format_signals(signals: Mapping[str, Any]) -> str:
    """``name=value`` pairs separated by two spaces."""
    return "  ".join(f"{k}={format_value(v)}" for k, v in signals.items())


def format_row(row: Row) -> str:
    """One row as a line of text (no colour)."""
    node = "-" if row.node_id is None else str(row.node_id)
    frame_id = "-" if row.frame_id is None else f"0x{row.frame_id:03X}"
    expected = "-" if row.expected_hz is None else f"{row.expected_hz:.1f}"
    line = (
        f"{_MARK[row.severity]} {row.name:<17} {node:>4} {frame_id:>6} {row.rate_hz:8.1f} "
        f"{expected:>7} {row.age_s:7.3f} {row.frames:7d}  {row.checks():<18} "
        f"{format_signals(row.signals)}"
    )
    if row.notes:
        line += "  << " + "; ".join(row.notes)
    return line


def summary(source: str, elapsed_s: float, frames: int, bad_frames: int, error_frames: int) -> str:
    """The line above the table."""
    return (
        f"bus {source}: {elapsed_s:.2f} s, {frames} frames, {bad_frames} refused by the codec, "
        f"{error_frames} error frames"
    )


def render_plain(head: str, rows: Sequence[Row]) -> list[str]:
    """The snapshot table as plain lines (``--once``)."""
    if not rows:
        return [head, "(no frames received)"]
    return [head, HEADER, *(format_row(r) for r in rows)]


def render_ansi(head: str, rows: Sequence[Row], width: int) -> list[str]:
    """The live table, cropped to ``width`` columns, faults and warnings coloured."""
    lines = [head[:width], HEADER[:width]]
    for row in rows:
        text = format_row(row)[:width]
        colour = _ANSI[row.severity]
        lines.append(f"{colour}{text}{_RESET}" if colour else text)
    if not rows:
        lines.append("(no frames yet)")
    return lines
