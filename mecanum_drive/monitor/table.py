"""The bus monitor's table: received frames in, one row per message and node out (pure).

:meth:`BusTable.add` takes one frame and its time (explicit, any monotonic time base); it
decodes it with the codec, counts what is wrong with it and keeps per row: frames, the rate
over a sliding window, the newest decoded signals, CRC / length / range errors, and the alive
counter's repeats and skips.  :meth:`BusTable.rows` returns immutable :class:`Row` snapshots
for the renderer.  Frames the protocol does not define get a row per id; error frames one row.
"""

from __future__ import annotations

import enum
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from firmware_proto.codec import Codec
from firmware_proto.counter import AliveCounterChecker, CounterStatus
from firmware_proto.errors import (
    CrcError,
    FrameLengthError,
    ProtocolError,
    UnknownFrameError,
    ValueRangeError,
)
from firmware_proto.messages import (
    BoardState,
    EStop,
    FeedbackFlags,
    ImuYawRate,
    Message,
    WheelFeedback,
    WheelStatus,
    message_to_dict,
)

#: Rate window of the live view, s.
DEFAULT_WINDOW_S = 2.0
#: A cyclic message's row is stale when its newest frame is older than this many DBC cycle
#: times, and at least ``STALE_MIN_S`` (a live view refreshing at a few Hz must not flicker).
STALE_CYCLES = 3.0
STALE_MIN_S = 0.2

#: SocketCAN error classes in an error frame's id (linux/can/error.h).
ERROR_CLASSES: tuple[tuple[int, str], ...] = (
    (0x001, "tx-timeout"),
    (0x002, "lost-arbitration"),
    (0x004, "controller"),
    (0x008, "protocol"),
    (0x010, "transceiver"),
    (0x020, "no-ack"),
    (0x040, "bus-off"),
    (0x080, "bus-error"),
    (0x100, "restarted"),
)

ERROR_ROW = "(error frames)"
UNKNOWN_ROW = "(unknown id)"
OTHER_ROW = "(extended/remote)"


class Severity(enum.IntEnum):
    """How a row is highlighted (ordered: the worst wins)."""

    OK = 0
    WARN = 1
    FAULT = 2


@dataclass(frozen=True, slots=True)
class Row:
    """One row of the table, at one instant.

    :param name: the DBC message name, or one of ``ERROR_ROW``, ``UNKNOWN_ROW``, ``OTHER_ROW``.
    :param node_id: the board's node id (None for fixed-id messages and special rows).
    :param frame_id: the arbitration id (None for the error-frame row).
    :param frames: frames counted in this row, good and bad.
    :param rate_hz: frames per second over the window (0 with fewer than two).
    :param age_s: seconds since the newest frame.
    :param expected_hz: the DBC cycle rate (None where the DBC sets none).
    :param signals: the newest decoded fields (enums by name, flags as lists).
    :param crc_errors: frames whose CRC byte was wrong.
    :param length_errors: frames of the wrong length.
    :param range_errors: frames with an undefined or out-of-range value.
    :param counter_repeats: frames repeating the previous alive counter (stuck sender).
    :param counter_skips: frames missing in the alive-counter sequence.
    :param severity: the highlight; :param notes: why (``["FAULT state", "stale"]``).
    """

    name: str
    node_id: int | None
    frame_id: int | None
    frames: int
    rate_hz: float
    age_s: float
    expected_hz: float | None
    signals: Mapping[str, Any]
    crc_errors: int
    length_errors: int
    range_errors: int
    counter_repeats: int
    counter_skips: int
    severity: Severity
    notes: tuple[str, ...]

    @property
    def bad_frames(self) -> int:
        """Frames the codec refused."""
        return self.crc_errors + self.length_errors + self.range_errors

    def checks(self) -> str:
        """The frame checks in words: ``ok``, or ``crc 3, skip 1``."""
        parts = [
            f"{label} {n}"
            for label, n in (
                ("crc", self.crc_errors),
                ("len", self.length_errors),
                ("range", self.range_errors),
                ("repeat", self.counter_repeats),
                ("skip", self.counter_skips),
            )
            if n
        ]
        return ", ".join(parts) if parts else "ok"

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {
            "name": self.name,
            "node_id": self.node_id,
            "frame_id": self.frame_id,
            "frames": self.frames,
            "rate_hz": self.rate_hz,
            "age_s": self.age_s,
            "expected_hz": self.expected_hz,
            "signals": dict(self.signals),
            "crc_errors": self.crc_errors,
            "length_errors": self.length_errors,
            "range_errors": self.range_errors,
            "counter_repeats": self.counter_repeats,
            "counter_skips": self.counter_skips,
            "severity": self.severity.name,
            "notes": list(self.notes),
        }


@dataclass(slots=True)
class _RowState:
    name: str
    node_id: int | None
    frame_id: int | None
    cycle_time_s: float | None
    order: tuple[int, int]
    stamps: deque[float] = field(default_factory=deque)
    frames: int = 0
    last_s: float = 0.0
    signals: dict[str, Any] = field(default_factory=dict)
    message: Message | None = None
    crc_errors: int = 0
    length_errors: int = 0
    range_errors: int = 0
    counter_repeats: int = 0
    counter_skips: int = 0
    checker: AliveCounterChecker = field(default_factory=AliveCounterChecker)


def _message_notes(message: Message | None) -> tuple[Severity, list[str]]:
    """What a decoded message says about faults."""
    if isinstance(message, WheelStatus):
        notes = []
        if message.state == BoardState.FAULT:
            notes.append("FAULT state")
        if message.faults:
            notes.append(
                "faults "
                + ",".join(f.name or "?" for f in type(message.faults) if f in message.faults)
            )
        return (Severity.FAULT if notes else Severity.OK), notes
    if isinstance(message, WheelFeedback) and FeedbackFlags.FAULT in message.flags:
        return Severity.FAULT, ["fault flag"]
    if isinstance(message, EStop):
        return Severity.FAULT, ["E-STOP on the bus"]
    if isinstance(message, ImuYawRate) and not message.valid:
        return Severity.WARN, ["IMU not valid"]
    return Severity.OK, []


def describe_error_frame(arbitration_id: int) -> str:
    """The error classes set in an error frame's id, e.g. ``bus-off,restarted``."""
    names = [name for bit, name in ERROR_CLASSES if arbitration_id & bit]
    return ",".join(names) if names else f"0x{arbitration_id:X}"


class BusTable:
    """Per-message statistics of the frames seen on a bus.

    :param codec: the protocol codec.
    :param window_s: the sliding window of the rate, s.
    """

    def __init__(self, codec: Codec, *, window_s: float = DEFAULT_WINDOW_S) -> None:
        if not window_s > 0.0:
            raise ValueError(f"window_s must be > 0, got {window_s!r}")
        self._codec = codec
        self._window_s = window_s
        self._rows: dict[tuple[str, int | None, int | None], _RowState] = {}
        self.frames = 0
        #: Frames of the protocol that decoded cleanly.
        self.decoded_frames = 0
        self.bad_frames = 0
        self.error_frames = 0
        self.first_s: float | None = None

    def _row(self, arbitration_id: int | None, *, special: str | None = None) -> _RowState:
        if special is not None:
            key: tuple[str, int | None, int | None] = (special, None, arbitration_id)
            order = (1 << 16, arbitration_id if arbitration_id is not None else -1)
            if key not in self._rows:
                self._rows[key] = _RowState(special, None, arbitration_id, None, order)
            return self._rows[key]
        assert arbitration_id is not None
        info, node_id = self._codec.identify(arbitration_id)
        key = (info.name, node_id, arbitration_id)
        if key not in self._rows:
            self._rows[key] = _RowState(
                info.name, node_id, arbitration_id, info.cycle_time_s, (arbitration_id, 0)
            )
        return self._rows[key]

    def add(
        self,
        stamp_s: float,
        arbitration_id: int,
        data: bytes,
        *,
        is_error_frame: bool = False,
        is_extended_id: bool = False,
        is_remote_frame: bool = False,
    ) -> None:
        """Count and decode one frame received at ``stamp_s``."""
        self.frames += 1
        if self.first_s is None:
            self.first_s = stamp_s
        if is_error_frame:
            self.error_frames += 1
            row = self._row(None, special=ERROR_ROW)
            row.signals = {"classes": describe_error_frame(arbitration_id)}
        elif is_extended_id or is_remote_frame:
            row = self._row(arbitration_id, special=OTHER_ROW)
        else:
            try:
                row = self._row(arbitration_id)
            except UnknownFrameError:
                row = self._row(arbitration_id, special=UNKNOWN_ROW)
                row.signals = {"data": bytes(data).hex(" ")}
            else:
                self._decode(row, arbitration_id, data)
        row.frames += 1
        row.last_s = stamp_s
        row.stamps.append(stamp_s)
        self._prune(row, stamp_s)

    def _decode(self, row: _RowState, arbitration_id: int, data: bytes) -> None:
        try:
            message = self._codec.decode(arbitration_id, bytes(data))
        except CrcError:
            row.crc_errors += 1
            self.bad_frames += 1
            return
        except FrameLengthError:
            row.length_errors += 1
            self.bad_frames += 1
            return
        except (ValueRangeError, ProtocolError):
            row.range_errors += 1
            self.bad_frames += 1
            return
        self.decoded_frames += 1
        check = row.checker.check(message.counter)
        if check.status is CounterStatus.REPEATED:
            row.counter_repeats += 1
        elif check.status is CounterStatus.SKIPPED:
            row.counter_skips += check.skipped
        row.message = message
        row.signals = {
            k: v for k, v in message_to_dict(message).items() if k not in ("node_id", "counter")
        }

    def _prune(self, row: _RowState, now_s: float) -> None:
        horizon = now_s - self._window_s
        while row.stamps and row.stamps[0] < horizon:
            row.stamps.popleft()

    def rows(self, now_s: float) -> list[Row]:
        """Every row at ``now_s``, ordered by frame id, then node; special rows last."""
        out = []
        for state in sorted(self._rows.values(), key=lambda r: r.order):
            self._prune(state, now_s)
            stamps = state.stamps
            span = stamps[-1] - stamps[0] if len(stamps) >= 2 else 0.0
            rate = (len(stamps) - 1) / span if span > 0.0 else 0.0
            age = now_s - state.last_s
            severity, notes = _message_notes(state.message)
            notes = list(notes)
            if state.name == ERROR_ROW:
                severity = Severity.FAULT
                notes.append("error frames")
            elif state.name in (UNKNOWN_ROW, OTHER_ROW):
                severity = max(severity, Severity.WARN)
                notes.append("not in the DBC")
            bad = state.crc_errors + state.length_errors + state.range_errors
            if bad or state.counter_repeats:
                severity = Severity.FAULT
                notes.append("bad frames" if bad else "counter repeats")
            elif state.counter_skips:
                severity = max(severity, Severity.WARN)
                notes.append("counter skips")
            cycle = state.cycle_time_s
            if cycle and age > max(STALE_CYCLES * cycle, STALE_MIN_S):
                severity = max(severity, Severity.WARN)
                notes.append("stale")
            out.append(
                Row(
                    name=state.name,
                    node_id=state.node_id,
                    frame_id=state.frame_id,
                    frames=state.frames,
                    rate_hz=rate,
                    age_s=age,
                    expected_hz=1.0 / cycle if cycle else None,
                    signals=dict(state.signals),
                    crc_errors=state.crc_errors,
                    length_errors=state.length_errors,
                    range_errors=state.range_errors,
                    counter_repeats=state.counter_repeats,
                    counter_skips=state.counter_skips,
                    severity=severity,
                    notes=tuple(notes),
                )
            )
        return out
