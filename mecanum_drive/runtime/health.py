"""The drive's health as one immutable snapshot, and the loop-timing statistics behind it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_proto.messages import FaultFlags
from mecanum_drive.bus.port import LinkStats
from mecanum_drive.command.drive_state import BoardView, DriveState
from mecanum_drive.command.reasons import Reason
from mecanum_drive.command.supervision import StreamRule, StreamVerdict
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WheelSpeeds
from mecanum_drive.plain_data import to_plain


class TimingWindow:
    """The last ``size`` samples of a quantity (seconds), for percentiles without allocation.

    :meth:`percentiles_s` sorts the window (``np.percentile``: about 0.1 ms for 10,000 samples
    on a host, several ms in the HIL VM), so its result is reused until more than 1 % of the
    window's samples are newer than it (:data:`REFRESH_FRACTION`): every health snapshot
    carried it, and a client polling health 4 times a second cost the emulated guest's daemon
    7 % of its CPU in those percentiles alone (2026-12-17).  A window that is still filling
    up, or small, recomputes at every new sample.
    """

    __slots__ = ("_added", "_buf", "_cached", "_count", "_max", "_next")

    #: Percentiles are recomputed once more than ``count // REFRESH_FRACTION`` samples are new.
    REFRESH_FRACTION = 100

    def __init__(self, size: int = 10_000) -> None:
        self._buf = np.zeros(size, dtype=np.float64)
        self._next = 0
        self._count = 0
        self._max = 0.0
        self._added = 0
        self._cached: tuple[int, tuple[float, ...], tuple[float, ...]] | None = None

    def add(self, value_s: float) -> None:
        """Record one sample."""
        self._buf[self._next] = value_s
        self._next = (self._next + 1) % self._buf.size
        self._count = min(self._count + 1, self._buf.size)
        self._max = max(self._max, value_s)
        self._added += 1

    def percentiles_s(self, *qs: float) -> tuple[float, ...]:
        """Percentiles (0-100) over the window; NaN when empty.  At most ``count // 100`` of
        the window's samples are newer than the result (see the class)."""
        if self._count == 0:
            return tuple(math.nan for _ in qs)
        added = self._added
        cached = self._cached
        if cached is not None:
            at, cached_qs, values = cached
            if cached_qs == qs and added - at <= self._count // self.REFRESH_FRACTION:
                return values
        data = self._buf[: self._count]
        values = tuple(float(v) for v in np.percentile(data, qs))
        self._cached = (added, qs, values)
        return values

    @property
    def max_s(self) -> float:
        """The largest sample since start (not only in the window)."""
        return self._max

    @property
    def count(self) -> int:
        """Samples currently in the window."""
        return self._count


@dataclass(frozen=True, slots=True)
class StreamHealth:
    """One supervised stream (a board's WheelFeedback or WheelStatus, the IMU's ImuYawRate).

    :param state: ``NODATA``, ``INIT``, ``VALID`` or ``INVALID`` (docs/control.md,
        "Supervision").
    :param missed: deadlines missed in a row now.
    :param window_errors: sequence errors among the last ``window_frames`` frames.
    :param frames: frames of the stream seen since start.
    :param period_s: the expected period.
    :param detection_s: how long after its last frame a silent stream is declared.
    :param problem: why it is not VALID (None: it is, or no data yet).
    """

    state: str
    missed: int
    window_errors: int
    frames: int
    period_s: float
    detection_s: float
    problem: str | None

    @classmethod
    def from_verdict(cls, verdict: StreamVerdict, rule: StreamRule) -> StreamHealth:
        """From the supervision's verdict and the stream's rule."""
        return cls(
            state=verdict.state.value,
            missed=verdict.missed,
            window_errors=verdict.window_errors,
            frames=verdict.frames,
            period_s=rule.period_s,
            detection_s=rule.detection_s,
            problem=None if verdict.problem is None else verdict.problem.text,
        )


@dataclass(frozen=True, slots=True)
class BoardHealth:
    """One board as the host sees it.

    :param firmware_major: the protocol major its status reports (None: no status yet).
    :param feedback: the supervision of its WheelFeedback; :param status: of its WheelStatus.
    :param problem: what holds this board against the drive now (a reason's text), or None.
    """

    wheel: str
    node_id: int
    status_age_s: float | None
    feedback_age_s: float | None
    state: str | None
    faults: tuple[str, ...]
    armed: bool
    rejected_frames: int | None
    measured_speed_radps: float | None
    firmware_major: int | None = None
    feedback: StreamHealth | None = None
    status: StreamHealth | None = None
    problem: str | None = None

    @classmethod
    def from_view(
        cls,
        view: BoardView,
        node_id: int,
        rejected_frames: int | None,
        measured_speed_radps: float | None,
        *,
        feedback: StreamHealth | None = None,
        status: StreamHealth | None = None,
        problem: Reason | None = None,
    ) -> BoardHealth:
        """From the state machine's view of the board."""
        return cls(
            wheel=view.wheel.value,
            node_id=node_id,
            status_age_s=view.status_age_s,
            feedback_age_s=view.feedback_age_s,
            state=None if view.state is None else view.state.name,
            faults=tuple(f.name for f in FaultFlags if f in view.faults and f.name),
            armed=view.armed,
            rejected_frames=rejected_frames,
            measured_speed_radps=measured_speed_radps,
            firmware_major=view.firmware_major,
            feedback=feedback,
            status=status,
            problem=None if problem is None else problem.text,
        )


@dataclass(frozen=True, slots=True)
class LoopStats:
    """Loop timing: cycles run, cycles missed (more than one period late), lateness and CPU.

    Lateness is how late a cycle woke up against its deadline *before* the schedule
    re-aligns: a 1 s stall shows as about 1 s.  ``stalls`` counts gaps between two cycles
    longer than ``firmware.command_timeout_s`` (a FAULT while ARMING or ACTIVE);
    ``max_gap_s`` is the longest gap.
    """

    loop_hz: float
    cycles: int
    missed_cycles: int
    cycle_errors: int
    lateness_p50_s: float
    lateness_p99_s: float
    lateness_p999_s: float
    lateness_max_s: float
    cpu_p50_s: float
    cpu_p99_s: float
    stalls: int = 0
    max_gap_s: float = 0.0


@dataclass(frozen=True, slots=True)
class SetpointStats:
    """What happened to setpoints: rejected (never reached the wheels), clamped, timed out."""

    rejected: int
    clamped: int
    timeouts: int
    last_rejection: str | None
    age_s: float | None


@dataclass(frozen=True, slots=True)
class HealthSnapshot:
    """Everything an operator needs to know about the drive, at one instant (monotonic time)."""

    stamp_s: float
    state: DriveState
    reason: str
    boards: tuple[BoardHealth, ...]
    target: Twist
    commanded: Twist
    wheel_speeds: WheelSpeeds
    link: LinkStats
    setpoints: SetpointStats
    loop: LoopStats
    receiver_alive: bool
    realtime: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON (:func:`~mecanum_drive.plain_data.to_plain`: NaN becomes None,
        ``state`` its name)."""
        data: dict[str, Any] = to_plain(self)
        return data
