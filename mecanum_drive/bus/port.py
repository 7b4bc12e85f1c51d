"""The hardware port: what the control loop needs from the boards, as a small Protocol.

The control loop talks to :class:`DriveHardware` only.  :class:`mecanum_drive.bus.can_port.
CanDriveHardware` implements it over python-can; tests implement it with a fake.  The simulated
firmware is *not* a special case here: it sits on the other end of a CAN bus.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from firmware_proto.messages import BoardState, FaultFlags, FeedbackFlags, Message, WheelStatus
from mecanum_drive.command.drive_state import BoardView
from mecanum_drive.command.supervision import Arrival, StreamKind, Supervisor
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel


@dataclass(frozen=True, slots=True)
class FeedbackSample:
    """The newest WheelFeedback of one board, as received.

    :param position_counts: raw encoder counts, board sign, int32 wrapping: the receiver sums
        the wire's 19-bit differences (:class:`~mecanum_drive.bus.receiver.FeedbackUnwrapper`),
        so deltas of two samples of one board are the counts moved between them.
    :param velocity_radps: measured wheel speed, board sign.
    :param stamp_s: host monotonic time the reader got the frame (what staleness is
        measured against: a frame the host was slow to read is not the board's fault).
    :param bus_stamp_s: the bus's own receive time of the frame on the same clock (SocketCAN:
        the kernel's stamp), or None when the bus gave no plausible one.  The time the sample
        was taken, as closely as the host knows it: see :attr:`sample_s`.
    :param board_time_s: the board's own clock when it took the sample, seconds, unwrapped per
        board by the receiver (one time base per board, not the host's), or None when the frame
        carries none.  Differences of two samples of one board are the measurement interval
        (to one 50 us tick; across a gap of 409.6 ms or more, or a reboot, the host's gap
        instead: firmware_proto/README.md "Clock rules for boards").
    """

    position_counts: int
    velocity_radps: float
    flags: FeedbackFlags
    counter: int
    stamp_s: float
    bus_stamp_s: float | None = None
    board_time_s: float | None = None

    @property
    def sample_s(self) -> float:
        """When the sample was taken, for the odometry's intervals: the bus's receive time
        where known (the reader's scheduling delay left out), else :attr:`stamp_s`."""
        return self.stamp_s if self.bus_stamp_s is None else self.bus_stamp_s


@dataclass(frozen=True, slots=True)
class StatusSample:
    """The newest WheelStatus of one board and its host monotonic reception time (as
    :class:`FeedbackSample`: ``stamp_s`` when the reader got it, ``bus_stamp_s`` the bus's own
    receive time on the same clock, or None)."""

    status: WheelStatus
    stamp_s: float
    bus_stamp_s: float | None = None

    @property
    def sample_s(self) -> float:
        """When the frame was on the bus, where known, else :attr:`stamp_s`."""
        return self.stamp_s if self.bus_stamp_s is None else self.bus_stamp_s


@dataclass(frozen=True, slots=True)
class ImuSample:
    """The newest ImuYawRate frame: yaw rate (rad/s, CCW), validity, reception time."""

    yaw_rate_radps: float
    valid: bool
    stamp_s: float


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters of the bus link since start.

    ``decode_errors`` counts every frame the codec refused, by error class name.

    The controller's error state comes from SocketCAN's error frames (linux/can/error.h):
    ``error_state`` is ``active``, ``warning`` (an error counter reached 96), ``passive`` (one
    exceeds 127: a warning in the health, the controller still sends) or ``bus-off`` (it does
    not: a FAULT), back to ``active`` on a restart or error-active frame.  ``warnings`` is
    filled by the control loop's health (this state, the interface's ``restart-ms``, the IMU's
    supervision); ``transmit_failures_in_window`` likewise (the host's transmit check).
    """

    frames_sent: int = 0
    send_errors: int = 0
    frames_received: int = 0
    frames_ignored: int = 0
    decode_errors: Mapping[str, int] = field(default_factory=dict)
    counter_repeats: int = 0
    counter_skips: int = 0
    error_frames: int = 0
    receive_errors: int = 0
    #: Feedback frames timed when the reader got them: the bus gave no plausible timestamp.
    reader_stamped_frames: int = 0
    bus_off: bool = False
    last_error: str | None = None
    #: Bus-off events since start (a bus-off and its restart between two cycles still counts).
    bus_off_count: int = 0
    error_state: str = "active"
    #: Error frames that reported the error-passive state.
    error_passive_events: int = 0
    #: The controller's transmit and receive error counters, where an error frame gave them.
    tx_error_counter: int | None = None
    rx_error_counter: int | None = None
    #: What the last error frame said, in words.
    last_error_frame: str | None = None
    warnings: tuple[str, ...] = ()
    transmit_failures_in_window: int = 0


@dataclass(frozen=True, slots=True)
class RxSnapshot:
    """Everything received so far, newest sample per board, at one instant.

    :param receiver_heartbeat_s: host monotonic time the receiver last completed a wait; a
        receiver that stops updating it is dead or hung.
    :param arrivals: the most recent frames of the supervised streams, oldest first, each
        with its running number (the supervision takes the ones it has not seen).
    """

    feedback: Mapping[Wheel, FeedbackSample]
    status: Mapping[Wheel, StatusSample]
    imu: ImuSample | None
    receiver_heartbeat_s: float
    stats: LinkStats
    arrivals: Sequence[Arrival] = ()


class DriveHardware(Protocol):
    """The boards, as the control loop sees them."""

    def send(self, messages: Sequence[Message]) -> int:
        """Send messages in order; return how many were sent.  Never raises: failures are
        counted in :attr:`LinkStats.send_errors` and logged (throttled)."""
        ...

    def snapshot(self) -> RxSnapshot:
        """The newest received samples and the link counters."""
        ...

    def close(self) -> None:
        """Stop receiving and release the bus."""
        ...


_ARMED_BIT = int(FeedbackFlags.ARMED)
_FAULT_BIT = int(FeedbackFlags.FAULT)
_NO_FAULTS = FaultFlags(0)


def board_views(
    snapshot: RxSnapshot, now_s: float, supervisor: Supervisor | None = None
) -> list[BoardView]:
    """What the host knows of each board at ``now_s``, in :data:`WHEEL_ORDER`.

    A board counts as armed according to its *newest* frame: feedback (fast) or status (slow).
    Ages count up to the receive thread's last wake-up (or ``now_s``, if that is earlier):
    while the receive thread is hung, what it has not read is not the boards' fault, and the
    host's own check says so (``host: receive path dead``).

    :param supervisor: the windowed supervision, for each board's stream verdicts.
    """
    horizon_s = min(now_s, snapshot.receiver_heartbeat_s)
    views = []
    for wheel in WHEEL_ORDER:
        fb = snapshot.feedback.get(wheel)
        st = snapshot.status.get(wheel)
        status = st.status if st is not None else None
        if fb is not None and (st is None or fb.stamp_s >= st.stamp_s):
            armed = bool(int(fb.flags) & _ARMED_BIT)
            armed_from: str | None = StreamKind.FEEDBACK.value
        else:
            armed = status is not None and status.state is BoardState.ARMED
            armed_from = StreamKind.STATUS.value if status is not None else None
        views.append(
            BoardView(
                wheel=wheel,
                status_age_s=None if st is None else max(0.0, horizon_s - st.stamp_s),
                feedback_age_s=None if fb is None else max(0.0, horizon_s - fb.stamp_s),
                state=None if status is None else status.state,
                faults=_NO_FAULTS if status is None else status.faults,
                armed=armed,
                feedback_fault=fb is not None and bool(int(fb.flags) & _FAULT_BIT),
                firmware_major=None if status is None else status.firmware_major,
                armed_from=armed_from,
                status_problem=(
                    None if supervisor is None else supervisor.problem(StreamKind.STATUS, wheel)
                ),
                feedback_problem=(
                    None if supervisor is None else supervisor.problem(StreamKind.FEEDBACK, wheel)
                ),
                status_on_bus_s=None if st is None else st.sample_s,
                feedback_on_bus_s=None if fb is None else fb.sample_s,
            )
        )
    return views
