"""The drive's stamps (host monotonic seconds) on a ROS clock (nanoseconds).

The drive stamps everything with ``time.monotonic()`` (CLOCK_MONOTONIC, shared by every process
on the host), so a stamp says when a wheel was measured, not when a message was built.  ROS time
is another clock (the system clock, or ``/clock`` under ``use_sim_time``).  :class:`StampMap`
carries a stamp from one to the other by their offset, read from both clocks back to back; the
offset is re-read for every batch of messages, so a stepped or simulated ROS clock is followed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

NS_PER_S = 1_000_000_000
#: Tries of :meth:`StampMap.read`.
READS = 3


@dataclass(frozen=True, slots=True)
class StampMap:
    """``ros_ns = monotonic_s * 1e9 + offset_ns``.

    :param offset_ns: the target clock minus the monotonic clock, ns.
    """

    offset_ns: int

    @classmethod
    def read(
        cls,
        target_ns: Callable[[], int],
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
    ) -> StampMap:
        """The offset now: the target clock read between two monotonic reads (their mean), the
        tightest of :data:`READS` tries (a thread preempted between two reads would be off by
        half the time it lost)."""
        best: tuple[int, int] | None = None
        for _ in range(READS):
            before = monotonic_ns()
            target = target_ns()
            after = monotonic_ns()
            if best is None or after - before < best[0]:
                best = (after - before, target - (before + after) // 2)
        assert best is not None
        return cls(best[1])

    def to_ns(self, monotonic_s: float) -> int:
        """A monotonic stamp (s) on the target clock (ns).

        :raises ValueError: ``monotonic_s`` is not finite.
        """
        if not math.isfinite(monotonic_s):
            raise ValueError(f"stamp must be finite, got {monotonic_s!r}")
        return round(monotonic_s * NS_PER_S) + self.offset_ns


def wall_clock_map() -> StampMap:
    """Monotonic to the system clock (epoch ns): what ROS time is without ``use_sim_time``, and
    what MCAP log times are."""
    return StampMap.read(time.time_ns)


def seconds_to_ns(stamp_s: float) -> int:
    """Seconds (an epoch stamp such as python-can's ``Message.timestamp``) to integer ns."""
    return round(stamp_s * NS_PER_S)
