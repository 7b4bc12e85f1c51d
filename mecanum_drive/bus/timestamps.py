"""A received frame's bus timestamp on the monotonic clock.

python-can stamps each received ``Message`` with wall-clock seconds (``time.time()``'s epoch):
SocketCAN with the kernel's receive time, ``virtual`` with the send time.  That time says when
the frame was on the bus, however late the reading thread got to it, so both sides of the link
use it: the host times encoder samples by it, the simulated boards take commands at it.  It is
mapped onto ``time.monotonic()`` (what every deadline here is measured on) by the offset between
the two clocks read together, and used only where plausible: an interface with a clock of its
own epoch, or none, gives a time far from the reading's, and then the reading's time is used.
"""

from __future__ import annotations

#: A bus timestamp is used when it falls at most this far before the reading, s (older: a
#: device clock of its own epoch) ...
MAX_BUS_STAMP_AGE_S = 2.0
#: ... or this far after it (the two clocks are read a few microseconds apart), s.
MAX_BUS_STAMP_LEAD_S = 0.005


def bus_stamp_on_monotonic(timestamp_s: float, now_s: float, wall_now_s: float) -> float | None:
    """``timestamp_s`` (wall clock) on the clock of ``now_s``, at most ``now_s``; None when it is
    missing (0) or not within ``MAX_BUS_STAMP_AGE_S`` before / ``MAX_BUS_STAMP_LEAD_S`` after.

    :param timestamp_s: the frame's ``Message.timestamp``.
    :param now_s: the monotonic clock, read when the frame was read.
    :param wall_now_s: the wall clock, read right after ``now_s``.
    """
    if timestamp_s <= 0.0:
        return None
    stamp_s = timestamp_s - (wall_now_s - now_s)
    if now_s - MAX_BUS_STAMP_AGE_S <= stamp_s <= now_s + MAX_BUS_STAMP_LEAD_S:
        return min(stamp_s, now_s)
    return None
