"""Per-wheel encoder tracking: raw wrapping counts from the wire to wheel-angle deltas.

Pure and clock-free: every method takes the sample's own timestamp.  One
:class:`EncoderTracker` per wheel turns the board's raw position (int32 counts of the motor
encoder, wrapping modulo 2^32, in the board's own sign) into

* the unwrapped wheel angle in rad, positive when the wheel rolls the robot forward
  (``wheel = direction * board``, since ``board = direction * wheel`` with ``direction = +-1``);
* the wheel rotation between two consecutive samples, over the *actual* interval between them,
  so a missed feedback frame simply yields one delta over two periods.  The interval is the
  difference of the board's own sample times when the frames carry them (a frame the host
  received late is still a period after the previous one), else of the host stamps.

A change of position that no plausible wheel speed explains (a board that rebooted and restarted
from 0, a corrupted frame) is not turned into a huge delta: the tracker re-synchronises on the new
reading, keeps its unwrapped angle continuous and counts the event.  So does a sample after a gap
longer than ``max_interval_s`` (whatever happened in the gap is unknown).  Equations:
docs/odometry.md, section "Encoders".
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

#: Raw positions wrap modulo 2^32 (int32 on the wire).
COUNTS_MODULUS = 1 << 32
_HALF_MODULUS = 1 << 31


def wrap_counts_delta(new_counts: int, old_counts: int) -> int:
    """Signed difference ``new - old`` of two wrapping int32 positions, in [-2^31, 2^31).

    Either value may be given signed (int32) or unsigned (uint32); only its residue modulo 2^32
    matters.  Exact as long as the true motion between the samples is under 2^31 counts.
    """
    return ((new_counts - old_counts + _HALF_MODULUS) % COUNTS_MODULUS) - _HALF_MODULUS


def to_int32(counts: int) -> int:
    """The residue of ``counts`` modulo 2^32 as a signed int32."""
    return ((counts + _HALF_MODULUS) % COUNTS_MODULUS) - _HALF_MODULUS


class EncoderEvent(enum.Enum):
    """What the latest call to :meth:`EncoderTracker.update` did with its sample."""

    NONE = "none"  # no sample yet
    PRIMED = "primed"  # first sample: a reference, no delta yet
    DELTA = "delta"  # a delta over the interval since the previous sample
    DUPLICATE = "duplicate"  # same timestamp as the previous sample: ignored
    OUT_OF_ORDER = "out_of_order"  # older than the previous sample (or not finite): ignored
    RESYNC_JUMP = "resync_jump"  # implausible jump (board reboot?): re-based, no delta
    RESYNC_GAP = "resync_gap"  # interval longer than max_interval_s: re-based, no delta


@dataclass(frozen=True, slots=True)
class EncoderDelta:
    """One wheel's rotation between two consecutive samples.

    :param delta_rad: wheel rotation in rad, positive rolls the robot forward.
    :param interval_s: time between the two samples' timestamps, s (> 0).
    :param stamp_s: timestamp of the newer sample, s.
    :param delta_counts: the same rotation in raw counts, in the board's sign.
    """

    delta_rad: float
    interval_s: float
    stamp_s: float
    delta_counts: int

    @property
    def rate_radps(self) -> float:
        """Mean wheel speed over the interval, rad/s."""
        return self.delta_rad / self.interval_s


class EncoderTracker:
    """Unwraps one wheel's raw encoder position and produces deltas between samples.

    :param counts_per_wheel_rad: encoder counts per radian of *wheel* rotation
        (``WheelConfig.counts_per_wheel_rad``).
    :param direction: +1 when the board's positive position rolls the robot forward, -1 for a
        mirrored motor.
    :param jump_limit_radps: a position change faster than this wheel speed (rad/s) is not
        motion but a reset or a fault; the tracker re-synchronises instead.
    :param max_interval_s: a sample more than this many seconds after the previous one
        re-synchronises the tracker (the motion in the gap is unknown).
    :param jump_slack_counts: counts always allowed on top of ``jump_limit_radps * dt``
        (encoder noise around a standstill).
    :param min_interval_s: the least ``dt`` the plausibility check assumes: the board's
        feedback period.  Two frames of one board are that far apart on its own clock even when
        they reach the host back to back (a sender or a reader that fell behind), so their
        stamps' difference must not make ordinary motion look like a jump.
    """

    __slots__ = (
        "_counts_per_rad",
        "_direction",
        "_ever_primed",
        "_jump_limit_counts_ps",
        "_jump_slack_counts",
        "_last_board_s",
        "_last_counts",
        "_last_delta_counts",
        "_last_interval_s",
        "_last_stamp_s",
        "_max_interval_s",
        "_min_interval_s",
        "_unwrapped_counts",
        "gap_resyncs",
        "ignored_samples",
        "jump_resyncs",
        "last_event",
    )

    def __init__(
        self,
        counts_per_wheel_rad: float,
        direction: int = 1,
        *,
        jump_limit_radps: float = 50.0,
        max_interval_s: float = 0.5,
        jump_slack_counts: int = 8,
        min_interval_s: float = 0.0,
    ) -> None:
        if not (math.isfinite(counts_per_wheel_rad) and counts_per_wheel_rad > 0.0):
            raise ValueError(f"counts_per_wheel_rad must be > 0, got {counts_per_wheel_rad!r}")
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction!r}")
        if not (math.isfinite(jump_limit_radps) and jump_limit_radps > 0.0):
            raise ValueError(f"jump_limit_radps must be > 0, got {jump_limit_radps!r}")
        if not (math.isfinite(max_interval_s) and max_interval_s > 0.0):
            raise ValueError(f"max_interval_s must be > 0, got {max_interval_s!r}")
        if jump_slack_counts < 0:
            raise ValueError(f"jump_slack_counts must be >= 0, got {jump_slack_counts!r}")
        if not (math.isfinite(min_interval_s) and 0.0 <= min_interval_s <= max_interval_s):
            raise ValueError(
                f"min_interval_s must be in [0, max_interval_s], got {min_interval_s!r}"
            )
        self._counts_per_rad = float(counts_per_wheel_rad)
        self._direction = direction
        self._jump_limit_counts_ps = jump_limit_radps * self._counts_per_rad
        self._max_interval_s = float(max_interval_s)
        self._jump_slack_counts = int(jump_slack_counts)
        self._min_interval_s = float(min_interval_s)
        self._last_counts: int | None = None
        self._last_stamp_s = -math.inf
        self._last_board_s: float | None = None
        self._last_interval_s = 0.0
        self._unwrapped_counts = 0
        self._last_delta_counts = 0
        self._ever_primed = False
        #: Re-synchronisations after an implausible jump.
        self.jump_resyncs = 0
        #: Re-synchronisations after a gap longer than ``max_interval_s``.
        self.gap_resyncs = 0
        #: Duplicate, out-of-order or non-finite samples ignored.
        self.ignored_samples = 0
        #: What the latest :meth:`update` did.
        self.last_event = EncoderEvent.NONE

    @property
    def counts_per_wheel_rad(self) -> float:
        """Encoder counts per radian of wheel rotation."""
        return self._counts_per_rad

    @property
    def resolution_rad(self) -> float:
        """One encoder count as a wheel angle, rad."""
        return 1.0 / self._counts_per_rad

    @property
    def primed(self) -> bool:
        """True once a reference sample has been seen."""
        return self._last_counts is not None

    @property
    def last_stamp_s(self) -> float:
        """Timestamp of the latest accepted sample, s (-inf before the first)."""
        return self._last_stamp_s

    @property
    def last_interval_s(self) -> float:
        """The interval the latest delta spans, s: board time when both samples carried it,
        else host stamps (equation N4)."""
        return self._last_interval_s

    @property
    def angle_rad(self) -> float:
        """Unwrapped wheel angle, rad, positive rolls the robot forward.

        Starts at the first sample's position (read as a signed int32) and stays continuous
        across wrap-arounds and re-synchronisations.
        """
        return self._direction * self._unwrapped_counts / self._counts_per_rad

    @property
    def resyncs(self) -> int:
        """All re-synchronisations (jumps and gaps)."""
        return self.jump_resyncs + self.gap_resyncs

    def reset(self) -> None:
        """Forget the reference sample; the next sample primes the tracker again."""
        self._last_counts = None
        self._last_stamp_s = -math.inf
        self._last_board_s = None
        self.last_event = EncoderEvent.NONE

    def update(
        self, position_counts: int, stamp_s: float, board_time_s: float | None = None
    ) -> EncoderDelta | None:
        """Feed one raw sample; return the wheel rotation since the previous one, if usable.

        :param position_counts: raw encoder position from the wire (int32 or uint32; wraps).
        :param stamp_s: the sample's timestamp, s (any monotonic time base).
        :param board_time_s: the board's own sample time, s, or None (see :meth:`advance`).
        :returns: the delta, or None when the sample primes, re-synchronises, or is ignored
            (see :attr:`last_event`).
        """
        delta_rad = self.advance(position_counts, stamp_s, board_time_s)
        if delta_rad is None:
            return None
        return EncoderDelta(
            delta_rad=delta_rad,
            interval_s=self._last_interval_s,
            stamp_s=stamp_s,
            delta_counts=self._last_delta_counts,
        )

    def advance(
        self, position_counts: int, stamp_s: float, board_time_s: float | None = None
    ) -> float | None:
        """:meth:`update` without the result object (the odometry's per-cycle path).

        :param board_time_s: the board's own clock at the sample, s (one time base per board),
            or None.  When this and the previous sample both carry one, their difference is the
            delta's interval (:attr:`last_interval_s`) for the gap and plausibility checks too;
            a board time that does not advance (a board that rebooted its clock) re-synchronises.
            The host stamp still orders the samples and finds duplicates.
        :returns: the wheel rotation in rad since the previous sample (whose timestamp was
            :attr:`last_stamp_s` before the call), or None as :meth:`update`.
        """
        counts = int(position_counts) % COUNTS_MODULUS
        last = self._last_counts
        if not math.isfinite(stamp_s):
            self.ignored_samples += 1
            self.last_event = EncoderEvent.OUT_OF_ORDER
            return None
        if last is None:
            if not self._ever_primed:
                # The very first reading fixes the absolute angle; a later re-prime (after
                # reset()) keeps the angle continuous.
                self._unwrapped_counts = to_int32(counts)
                self._ever_primed = True
            self._accept(counts, stamp_s, EncoderEvent.PRIMED)
            self._last_board_s = _finite_or_none(board_time_s)
            return None
        interval_s = stamp_s - self._last_stamp_s
        if interval_s <= 0.0:
            self.ignored_samples += 1
            self.last_event = (
                EncoderEvent.DUPLICATE if interval_s == 0.0 else EncoderEvent.OUT_OF_ORDER
            )
            return None
        # Signed int32 difference, as wrap_counts_delta (inlined: this runs 4x per cycle).
        delta_counts = ((counts - last + _HALF_MODULUS) % COUNTS_MODULUS) - _HALF_MODULUS
        self._last_counts = counts
        self._last_stamp_s = stamp_s
        board_s = _finite_or_none(board_time_s)
        last_board_s = self._last_board_s
        self._last_board_s = board_s
        if board_s is not None and last_board_s is not None:
            # N4: the board's own interval; a late frame's host stamp says nothing about it.
            interval_s = board_s - last_board_s
            if interval_s <= 0.0:
                self.gap_resyncs += 1
                self.last_event = EncoderEvent.RESYNC_GAP
                return None
        self._last_interval_s = interval_s
        if interval_s > self._max_interval_s:
            self.gap_resyncs += 1
            self.last_event = EncoderEvent.RESYNC_GAP
            return None
        # Two samples of one board are at least a feedback period apart on the board's clock,
        # however close their host stamps (a burst of late frames): bound the motion by that.
        plausible_s = interval_s if interval_s > self._min_interval_s else self._min_interval_s
        if abs(delta_counts) > self._jump_limit_counts_ps * plausible_s + self._jump_slack_counts:
            self.jump_resyncs += 1
            self.last_event = EncoderEvent.RESYNC_JUMP
            return None
        self._unwrapped_counts += delta_counts
        self._last_delta_counts = delta_counts
        self.last_event = EncoderEvent.DELTA
        return self._direction * delta_counts / self._counts_per_rad

    def _accept(self, counts: int, stamp_s: float, event: EncoderEvent) -> None:
        self._last_counts = counts
        self._last_stamp_s = stamp_s
        self.last_event = event


def _finite_or_none(value: float | None) -> float | None:
    """``value`` when it is a finite number, else None (a bad board time is no board time)."""
    return value if value is not None and math.isfinite(value) else None
