"""What happens to a ``cmd_vel`` message before it reaches the daemon, and the counts of it.

Pure: :meth:`CommandGate.admit` takes the message's stamp and the ROS time it arrived (ns).
A stamped command older than ``reference_timeout`` is dropped (a late message must not move the
robot); one stamped that far in the future is dropped too (the publisher's clock is not ours).
A zero stamp (a publisher that fills in no header) is taken as "now", counted, and warned about
once, as ros2_controllers' drive controllers do.  What passes goes to the daemon's
``set_twist``, which validates it as it validates every client's: the outcome is counted with
:meth:`CommandGate.count_reply` (forwarded, clamped) or :meth:`CommandGate.count_refusal` (the
API's error code: ``not_finite``, ``out_of_range``, ...).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field


class Admission(enum.Enum):
    """What :meth:`CommandGate.admit` decided."""

    PASS = "pass"
    UNSTAMPED = "unstamped"  # zero stamp: taken as now
    STALE = "stale"
    FUTURE = "future"


@dataclass(slots=True)
class GateCounters:
    """Counts since start.

    :param received: ``cmd_vel`` messages received.
    :param forwarded: accepted by the daemon (clamped ones included).
    :param clamped: accepted with a clamped value (``control.out_of_range_setpoint: clamp``).
    :param stale: dropped, stamped older than the timeout.
    :param future: dropped, stamped later than now plus the timeout.
    :param unstamped: taken with a zero stamp as now.
    :param refused: refused by the daemon or the client, by error code (``not_finite``,
        ``out_of_range``, ``timeout``, ``connection``, ...).
    """

    received: int = 0
    forwarded: int = 0
    clamped: int = 0
    stale: int = 0
    future: int = 0
    unstamped: int = 0
    refused: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        """Plain data (for diagnostics)."""
        return {
            "cmd_vel_received": self.received,
            "cmd_vel_forwarded": self.forwarded,
            "cmd_vel_clamped": self.clamped,
            "cmd_vel_stale": self.stale,
            "cmd_vel_future": self.future,
            "cmd_vel_unstamped": self.unstamped,
            "cmd_vel_refused": dict(sorted(self.refused.items())),
        }


class CommandGate:
    """See the module docstring.

    :param timeout_s: ``reference_timeout``, s (> 0).
    """

    def __init__(self, timeout_s: float) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        self.timeout_ns = round(timeout_s * 1e9)
        self.counters = GateCounters()

    def admit(self, stamp_ns: int | None, now_ns: int) -> Admission:
        """Judge one message; ``stamp_ns`` None: an unstamped ``Twist`` (always passes)."""
        c = self.counters
        c.received += 1
        if stamp_ns is None:
            return Admission.PASS
        if stamp_ns == 0:
            c.unstamped += 1
            return Admission.UNSTAMPED
        age_ns = now_ns - stamp_ns
        if age_ns > self.timeout_ns:
            c.stale += 1
            return Admission.STALE
        if -age_ns > self.timeout_ns:
            c.future += 1
            return Admission.FUTURE
        return Admission.PASS

    def count_reply(self, *, clamped: bool) -> None:
        """The daemon took the twist."""
        self.counters.forwarded += 1
        if clamped:
            self.counters.clamped += 1

    def count_refusal(self, code: str) -> None:
        """The daemon (or the client, for non-finite values) refused it with ``code``."""
        refused = self.counters.refused
        refused[code] = refused.get(code, 0) + 1
