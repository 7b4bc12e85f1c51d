"""The host's own part of the FAULT decision: its control cycle, receive path, transmit path, and
the CAN controller's bus state.

The boards' frames say whether the *boards* are well (:mod:`mecanum_drive.command.supervision`);
these checks say whether the *host* can still tell, and still command.  They come first, in
this order, so that the cause wins over its symptoms (docs/control.md, "Fault reasons"):

1. ``host: stalled``: the time between two control cycles exceeded the boards' command watchdog
   (``firmware.command_timeout_s``): the process or the machine did not run (SIGSTOP, a swap
   storm).  Every other check is then stale too, and would name a symptom.
2. ``host: receive path dead``: the receive thread has not woken up for
   ``health.receiver_timeout_s`` of the loop's own running time (a cycle that follows a stall
   excuses the receiver for the stall: it did not run either).
3. ``host: cannot transmit``: more than ``supervision.transmit_error_budget`` frames failed to
   send within ``supervision.transmit_window_s`` (default the boards' command timeout): ENOBUFS,
   a link that is down.  The boards would stop on their own watchdog and report a
   COMMAND_TIMEOUT; this says why, before they do.
4. ``bus: bus-off``: the controller reported bus-off (error frame), now or since the last
   cycle.  The drive stays in FAULT until ``clear_faults``; arming waits for the controller's
   restart (``ip link ... restart-ms``).

Pure: every time is an argument.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from mecanum_drive.command import reasons
from mecanum_drive.command.reasons import Reason
from mecanum_drive.config import RobotConfig


@dataclass(frozen=True, slots=True)
class HostSample:
    """What the cycle knows of the host and the bus at ``now_s``.

    :param dt_s: time since the previous cycle (the loop period on the first).
    :param receiver_heartbeat_s: when the receive thread last woke up.
    :param bus_off: the controller is bus-off now (until a restart error frame).
    :param bus_off_count: bus-off events since start.
    :param last_error: the port's last send (or receive) error, for the transmit reason.
    """

    now_s: float
    dt_s: float
    receiver_heartbeat_s: float
    bus_off: bool = False
    bus_off_count: int = 0
    last_error: str | None = None


@dataclass(frozen=True, slots=True)
class HostCounters:
    """What the checks have seen since start (the health's ``loop`` and ``link``).

    :param stalls: cycles that came more than ``stall_limit_s`` after the previous one.
    :param max_gap_s: the longest time between two cycles.
    :param transmit_failures_in_window: failed frames within the transmit window now.
    """

    stalls: int
    max_gap_s: float
    transmit_failures_in_window: int


class HostMonitor:
    """The checks of the module docstring.

    :param period_s: the control loop's period, s.
    :param stall_limit_s: longest gap between two cycles that is not a stall, s.
    :param receiver_timeout_s: longest silence of the receive thread, s.
    :param transmit_window_s: the window of the send-failure budget, s.
    :param transmit_error_budget: failed frames tolerated within the window.
    """

    def __init__(
        self,
        *,
        period_s: float,
        stall_limit_s: float,
        receiver_timeout_s: float,
        transmit_window_s: float,
        transmit_error_budget: int,
    ) -> None:
        self._period_s = period_s
        self._stall_limit_s = stall_limit_s
        self._receiver_timeout_s = receiver_timeout_s
        self._transmit_window_s = transmit_window_s
        self._transmit_error_budget = transmit_error_budget
        self._sends: deque[tuple[float, int]] = deque()
        self._failed_in_window = 0
        self._bus_off_count_seen = 0
        self._stalls = 0
        self._max_gap_s = 0.0

    @classmethod
    def from_config(cls, cfg: RobotConfig) -> HostMonitor:
        """The limits of ``cfg`` (see the module docstring for which key sets which)."""
        window = cfg.supervision.transmit_window_s
        return cls(
            period_s=1.0 / cfg.control.loop_hz,
            stall_limit_s=cfg.firmware.command_timeout_s,
            receiver_timeout_s=cfg.health.receiver_timeout_s,
            transmit_window_s=window if window is not None else cfg.firmware.command_timeout_s,
            transmit_error_budget=cfg.supervision.transmit_error_budget,
        )

    def counters(self) -> HostCounters:
        """What was seen so far."""
        return HostCounters(self._stalls, self._max_gap_s, self._failed_in_window)

    def record_send(self, now_s: float, failed: int) -> None:
        """Count the frames of one cycle's send that failed."""
        if failed > 0:
            self._sends.append((now_s, failed))
            self._failed_in_window += failed
        self._expire(now_s)

    def _expire(self, now_s: float) -> None:
        sends = self._sends
        while sends and now_s - sends[0][0] > self._transmit_window_s:
            self._failed_in_window -= sends.popleft()[1]

    def check(self, sample: HostSample) -> tuple[Reason, ...]:
        """The host's problems now, cause first (empty: none)."""
        found: list[Reason] = []
        gap_s = sample.dt_s
        self._max_gap_s = max(self._max_gap_s, gap_s)
        if gap_s > self._stall_limit_s:
            self._stalls += 1
            found.append(
                Reason(
                    reasons.HOST,
                    reasons.STALLED,
                    "control cycle",
                    f"{gap_s:.3f} s between two cycles > firmware.command_timeout_s "
                    f"{self._stall_limit_s:g} s: the process or the machine did not run "
                    "(the boards' own watchdogs stop the wheels)",
                )
            )
        # A cycle right after a stall excuses the receiver for the stall: it did not run either.
        excused_s = max(0.0, gap_s - self._period_s)
        silent_s = sample.now_s - sample.receiver_heartbeat_s
        if silent_s - excused_s > self._receiver_timeout_s:
            found.append(
                Reason(
                    reasons.HOST,
                    reasons.RECEIVE_PATH_DEAD,
                    "receive thread",
                    f"no wake-up for {silent_s:.3f} s > health.receiver_timeout_s "
                    f"{self._receiver_timeout_s:g} s",
                )
            )
        self._expire(sample.now_s)
        if self._failed_in_window > self._transmit_error_budget:
            last = f"; last: {sample.last_error}" if sample.last_error else ""
            found.append(
                Reason(
                    reasons.HOST,
                    reasons.CANNOT_TRANSMIT,
                    "WheelCommand",
                    f"{self._failed_in_window} frames failed to send within "
                    f"{self._transmit_window_s:g} s > supervision.transmit_error_budget "
                    f"{self._transmit_error_budget}{last}",
                )
            )
        new_bus_off = sample.bus_off_count > self._bus_off_count_seen
        self._bus_off_count_seen = sample.bus_off_count
        if sample.bus_off or new_bus_off:
            state = "is bus-off" if sample.bus_off else "went bus-off and restarted"
            found.append(
                Reason(
                    reasons.BUS,
                    reasons.BUS_OFF,
                    "CAN error frame",
                    f"the controller {state} ({sample.bus_off_count} bus-off events): no "
                    "frame goes out until it restarts (ip link ... restart-ms), then "
                    "clear_faults and arm",
                )
            )
        return tuple(found)
