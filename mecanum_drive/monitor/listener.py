"""The bus monitor's shell: frames from a python-can bus into a :class:`BusTable`, and the screen.

The monitor only listens (it never sends), so it can run next to the daemon on SocketCAN.
python-can stamps frames in epoch seconds (the kernel's receive time on SocketCAN); they are
moved onto the monotonic clock once, at start, so that rates come from the frames' own stamps
(a burst read late still has the right spacing) and ages from the monotonic clock.
"""

from __future__ import annotations

import shutil
import threading
import time
from collections.abc import Callable
from typing import Protocol, TextIO

import can

from mecanum_drive.monitor.render import render_ansi, render_plain, summary
from mecanum_drive.monitor.table import BusTable, Row

#: A frame stamp older than this (a backlog) or newer than ``_MAX_STAMP_AHEAD_S`` than the
#: monotonic clock is not trusted (the wall clock was stepped): the receive time is used.
_MAX_STAMP_AGE_S = 30.0
_MAX_STAMP_AHEAD_S = 0.05
#: Longest single wait in ``recv``, s: bounds how late the screen and the stop flag are seen.
_RECV_SLICE_S = 0.05


class StopFlag(Protocol):
    """What the listener polls to stop: a :class:`threading.Event`, or the signal helper's
    :class:`~mecanum_drive.runtime.signals.ExitRequest`."""

    def is_set(self) -> bool: ...


class Listener:
    """Reads frames from ``bus`` into ``table``.

    :param clock: monotonic seconds; :param wall: epoch seconds (python-can's time base).
    :param stop: polled at least every 50 ms; the listener stops once it is set (default: a
        new :class:`threading.Event`).
    """

    def __init__(
        self,
        bus: can.BusABC,
        table: BusTable,
        *,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
        stop: StopFlag | None = None,
    ) -> None:
        self._bus = bus
        self._table = table
        self._clock = clock
        self._offset_s = clock() - wall()
        self.start_s = clock()
        self.stop: StopFlag = stop if stop is not None else threading.Event()

    def now(self) -> float:
        """The listener's monotonic time, s."""
        return self._clock()

    @property
    def table(self) -> BusTable:
        """The table being filled."""
        return self._table

    def _stamp(self, msg: can.Message, now_s: float) -> float:
        stamp = float(msg.timestamp or 0.0) + self._offset_s
        trusted = msg.timestamp and -_MAX_STAMP_AGE_S <= stamp - now_s <= _MAX_STAMP_AHEAD_S
        return stamp if trusted else now_s

    def receive_until(self, until_s: float) -> None:
        """Receive until the monotonic time ``until_s`` (or :attr:`stop` is set)."""
        while not self.stop.is_set():
            remaining = until_s - self._clock()
            if remaining <= 0.0:
                return
            msg = self._bus.recv(timeout=min(remaining, _RECV_SLICE_S))
            if msg is None:
                continue
            self._table.add(
                self._stamp(msg, self._clock()),
                msg.arbitration_id,
                bytes(msg.data),
                is_error_frame=msg.is_error_frame,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
            )

    def rows(self) -> list[Row]:
        """The table now."""
        return self._table.rows(self._clock())

    def head(self, source: str) -> str:
        """The summary line now."""
        t = self._table
        return summary(source, self._clock() - self.start_s, t.frames, t.bad_frames, t.error_frames)


def snapshot(listener: Listener, duration_s: float) -> list[Row]:
    """Listen for ``duration_s`` and return the table (``--once``)."""
    listener.receive_until(listener.now() + duration_s)
    return listener.rows()


def run_live(
    listener: Listener,
    source: str,
    out: TextIO,
    *,
    refresh_hz: float,
    duration_s: float | None = None,
    ansi: bool = True,
) -> None:
    """Redraw the table ``refresh_hz`` times a second until :attr:`Listener.stop` (or
    ``duration_s``).  Without ``ansi`` (a pipe) a plain table is printed each time."""
    period = 1.0 / refresh_hz
    end_s = None if duration_s is None else listener.start_s + duration_s
    next_s = listener.start_s
    if ansi:
        out.write("\x1b[?25l\x1b[2J")  # hide the cursor, clear once
    try:
        while not listener.stop.is_set():
            next_s += period
            listener.receive_until(next_s if end_s is None else min(next_s, end_s))
            rows = listener.rows()
            if ansi:
                width = shutil.get_terminal_size((120, 40)).columns
                lines = render_ansi(listener.head(source), rows, width)
                out.write("\x1b[H" + "".join(f"{line}\x1b[K\n" for line in lines) + "\x1b[J")
            else:
                out.write("\n".join(render_plain(listener.head(source), rows)) + "\n\n")
            out.flush()
            if end_s is not None and listener.now() >= end_s:
                return
    finally:
        if ansi:
            out.write("\x1b[?25h")
            out.flush()
