"""The receive path, once: CAN frames in, the newest sample per board and the link counters out.

:class:`FrameReceiver` is what both sides of the hardware port share: the live port
(:class:`~mecanum_drive.bus.can_port.CanDriveHardware`) hands it every frame its reader thread
gets, the replay (:class:`~mecanum_drive.bus.replay.ReplayHardware`) every received frame of a
recording.  It decodes (:mod:`firmware_proto.codec`), maps the node id to the configured wheel,
applies the alive-counter rule (a repeated counter is a stuck sender: dropped and counted; skipped
counters are counted, the frame kept), keeps the newest feedback, status and IMU sample, and
counts error frames, ignored and refused frames.  It has no clock and no thread: the caller
says when each frame was read (and, where it knows, when it was on the bus).

It also hands every frame of a supervised stream (feedback and status of a configured board,
the IMU), refused and repeated ones included, to the windowed supervision
(:mod:`mecanum_drive.command.supervision`, run by the control cycle) as an
:class:`~mecanum_drive.command.supervision.Arrival`: the last :data:`ARRIVAL_WINDOW` of them,
numbered, go out with every snapshot.  SocketCAN's error frames set the controller's error
state (error-warning, error-passive, bus-off, restarted) and count bus-off events.

The feedback's wrapping fields are unwrapped here, per board (:class:`FeedbackUnwrapper`,
firmware_proto/README.md "Clock rules for boards"): the 19-bit ``Position`` into the int32
wrapping ``FeedbackSample.position_counts`` the odometry takes deltas of, and the 13-bit
``SampleTime`` into ``FeedbackSample.board_time_s``, seconds on that board's clock.

Threading: one thread calls :meth:`FrameReceiver.receive`; another may call
:meth:`FrameReceiver.snapshot`, which copies the dicts (each copy is atomic under the GIL) and
never sees a half-built sample (samples are immutable).
"""

from __future__ import annotations

import enum
import threading
from collections import defaultdict, deque
from dataclasses import dataclass

import can

from firmware_proto.codec import Codec, default_codec
from firmware_proto.counter import AliveCounterChecker, CounterStatus
from firmware_proto.errors import ProtocolError
from firmware_proto.messages import (
    FeedbackFlags,
    ImuYawRate,
    WheelFeedback,
    WheelStatus,
    wrap_position_counts,
    wrap_signed,
)
from mecanum_drive.bus.port import FeedbackSample, ImuSample, LinkStats, RxSnapshot, StatusSample
from mecanum_drive.command.supervision import Arrival, StreamKind
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.throttle import ThrottledLogger

#: The messages the receiver uses, the kernel id filters' list (``Codec.receive_filters``).
RECEIVED_MESSAGES = (WheelFeedback, WheelStatus, ImuYawRate)
#: Supervised frames handed over with each snapshot (0.58 s of four boards at 100 Hz, their
#: status and an IMU: a control loop that did not take them for longer has stalled, a FAULT).
ARRIVAL_WINDOW = 256
#: SocketCAN error-frame class bits in the arbitration id (linux/can/error.h).
CAN_ERR_TX_TIMEOUT = 0x1
CAN_ERR_LOSTARB = 0x2
CAN_ERR_CRTL = 0x4
CAN_ERR_PROT = 0x8
CAN_ERR_TRX = 0x10
CAN_ERR_ACK = 0x20
CAN_ERR_BUSOFF = 0x40
CAN_ERR_BUSERROR = 0x80
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CNT = 0x200
#: ``data[1]`` of a CAN_ERR_CRTL error frame: the controller's error status.
CAN_ERR_CRTL_RX_OVERFLOW = 0x01
CAN_ERR_CRTL_TX_OVERFLOW = 0x02
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40

_ERROR_CLASSES = (
    (CAN_ERR_TX_TIMEOUT, "tx timeout"),
    (CAN_ERR_LOSTARB, "lost arbitration"),
    (CAN_ERR_CRTL, "controller"),
    (CAN_ERR_PROT, "protocol violation"),
    (CAN_ERR_TRX, "transceiver"),
    (CAN_ERR_ACK, "no ack"),
    (CAN_ERR_BUSOFF, "bus-off"),
    (CAN_ERR_BUSERROR, "bus error"),
    (CAN_ERR_RESTARTED, "restarted"),
    (CAN_ERR_CNT, "error counters"),
)
_CRTL_STATES = (
    (CAN_ERR_CRTL_RX_OVERFLOW, "rx overflow"),
    (CAN_ERR_CRTL_TX_OVERFLOW, "tx overflow"),
    (CAN_ERR_CRTL_RX_WARNING, "rx warning"),
    (CAN_ERR_CRTL_TX_WARNING, "tx warning"),
    (CAN_ERR_CRTL_RX_PASSIVE, "rx passive"),
    (CAN_ERR_CRTL_TX_PASSIVE, "tx passive"),
    (CAN_ERR_CRTL_ACTIVE, "back to error-active"),
)
_STREAMS: dict[type, StreamKind] = {
    WheelFeedback: StreamKind.FEEDBACK,
    WheelStatus: StreamKind.STATUS,
    ImuYawRate: StreamKind.IMU,
}


def describe_error_frame(arbitration_id: int, data: bytes) -> str:
    """A SocketCAN error frame in words: its classes, and the controller's status bits."""
    classes = [name for bit, name in _ERROR_CLASSES if arbitration_id & bit]
    if arbitration_id & CAN_ERR_CRTL and len(data) > 1:
        states = [name for bit, name in _CRTL_STATES if data[1] & bit]
        if states:
            classes[classes.index("controller")] = f"controller ({', '.join(states)})"
    return ", ".join(classes) or f"class 0x{arbitration_id:x}"


class FrameKind(enum.Enum):
    """What :meth:`FrameReceiver.receive` made of one frame."""

    FEEDBACK = "feedback"  # WheelFeedback of a configured board (kept unless its counter repeats)
    STATUS = "status"  # WheelStatus of a configured board (likewise)
    IMU = "imu"  # ImuYawRate (likewise)
    ERROR_FRAME = "error_frame"  # a CAN error frame
    UNKNOWN_NODE = "unknown_node"  # a board frame from a node id no wheel is configured with
    REFUSED = "refused"  # the codec refused it (unknown id, length, CRC, range)
    IGNORED = "ignored"  # extended or remote frames; host-to-board traffic


@dataclass(slots=True)
class _BoardTrack:
    """What :class:`FeedbackUnwrapper` remembers of one board's last feedback."""

    raw_ticks: int  # SampleTime as sent, in ticks
    raw_position: int  # Position as sent (signed, wrapping)
    restarted: bool  # RESTARTED as sent
    stamp_s: float  # the host's stamp of that frame
    ticks: int  # the unwrapped board clock, ticks
    position: int  # the unwrapped position, counts


class FeedbackUnwrapper:
    """The wrapping ``Position`` and ``SampleTime`` of each board's feedback, unwrapped.

    Per board, on the board's own time base (README "Clock rules for boards"):

    * the sample clock advances by ``(raw - last) mod 2**13`` ticks, exact while two frames
      are less than one wrap (409.6 ms) apart, and the position by the signed 19-bit
      difference, exact while the wheel turns less than 2**18 counts between them (0.88 s at
      the wire's top speed, 32.767 rad/s with a 57,344-count wheel revolution);
    * **a gap** longer than one wrap on the host's stamps: how many wraps the board's clock
      made is taken from the host's gap (the nearest whole number), not from the frame alone;
      the position keeps its modular difference;
    * **a reboot** (``RESTARTED`` set again, or the sample time going back while it is set):
      the board's clock and count restarted at 0, so the clock goes on from the last sample by
      the host's gap (at least one tick: it never goes back) and the position restarts at the
      board's count, as the board reports it.

    The first frame of a board starts its clock at the frame's ``SampleTime`` and its position
    at the frame's ``Position``.  Pure: the caller gives every stamp.

    :param codec: the codec whose DBC gives the fields' widths and the tick.
    """

    def __init__(self, codec: Codec) -> None:
        signals = codec.signal_layouts(WheelFeedback)
        self._position_bits = signals["Position"].length
        self._tick_s = signals["SampleTime"].scale
        self._wrap_ticks = signals["SampleTime"].raw_max + 1
        self._tracks: dict[Wheel, _BoardTrack] = {}
        #: Resynchronisations so far, by cause ("gap", "reboot"), for tests and diagnostics.
        self.resyncs: dict[str, int] = {"gap": 0, "reboot": 0}

    def update(self, wheel: Wheel, feedback: WheelFeedback, stamp_s: float) -> tuple[int, float]:
        """Take one accepted frame of ``wheel`` stamped ``stamp_s`` (host clock, s); return its
        position (int32 wrapping counts) and its board time (s, unwrapped)."""
        raw_ticks = round(feedback.sample_time_s / self._tick_s)
        restarted = FeedbackFlags.RESTARTED in feedback.flags
        last = self._tracks.get(wheel)
        if last is None:
            ticks, position = raw_ticks, feedback.position_counts
        else:
            gap_s = stamp_s - last.stamp_s
            step = (raw_ticks - last.raw_ticks) % self._wrap_ticks
            moved = wrap_signed(feedback.position_counts - last.raw_position, self._position_bits)
            if restarted and (not last.restarted or raw_ticks < last.raw_ticks):
                self.resyncs["reboot"] += 1
                ticks = last.ticks + max(1, round(gap_s / self._tick_s))
                position = feedback.position_counts
            elif gap_s >= self._wrap_ticks * self._tick_s:
                self.resyncs["gap"] += 1
                wraps = max(0, round((gap_s / self._tick_s - step) / self._wrap_ticks))
                ticks = last.ticks + step + wraps * self._wrap_ticks
                position = last.position + moved
            else:
                ticks, position = last.ticks + step, last.position + moved
        self._tracks[wheel] = _BoardTrack(
            raw_ticks, feedback.position_counts, restarted, stamp_s, ticks, position
        )
        return wrap_position_counts(position), ticks * self._tick_s


@dataclass(slots=True)
class TxCounters:
    """Send-side counters of a port; written by the sending (loop) thread only."""

    frames_sent: int = 0
    send_errors: int = 0
    last_error: str | None = None


@dataclass(slots=True)
class _RxCounters:
    """Receive-side counters; written by the receiving thread only."""

    frames_received: int = 0
    frames_ignored: int = 0
    counter_repeats: int = 0
    counter_skips: int = 0
    error_frames: int = 0
    receive_errors: int = 0
    reader_stamped: int = 0
    bus_off: bool = False
    last_error: str | None = None
    bus_off_count: int = 0
    error_state: str = "active"
    error_passive_events: int = 0
    tx_error_counter: int | None = None
    rx_error_counter: int | None = None
    last_error_frame: str | None = None


class FrameReceiver:
    """Frames -> newest sample per board and the receive counters (see the module docstring).

    :param cfg: the robot configuration (which node id is which wheel).
    :param codec: the frame codec (default: the DBC's).
    :param log: where dropped and error frames are reported (throttled); None: counted only.
    """

    def __init__(
        self,
        cfg: RobotConfig,
        *,
        codec: Codec | None = None,
        log: ThrottledLogger | None = None,
    ) -> None:
        self._codec = codec or default_codec()
        self._log = log
        self._wheel_of_node = {cfg.wheels[w].node_id: w for w in WHEEL_ORDER}
        self._feedback: dict[Wheel, FeedbackSample] = {}
        self._status: dict[Wheel, StatusSample] = {}
        self._imu: ImuSample | None = None
        # One counter stream per message type and sender (the IMU has one sender, no wheel).
        self._checkers: defaultdict[tuple[type, Wheel | None], AliveCounterChecker] = defaultdict(
            AliveCounterChecker
        )
        self._rx = _RxCounters()
        self._decode_errors: dict[str, int] = {}
        self._arrivals: deque[Arrival] = deque(maxlen=ARRIVAL_WINDOW)
        self._next_seq = 0
        # Guards what snapshot() copies against the receive thread's writes.  A deque append
        # and a copy of it are not atomic together under the GIL: a copy that lets another
        # thread run (a collection running a finalizer) met an append midway and raised
        # "deque mutated during iteration" in the control cycle (tools/fuzz frames, bus
        # harness).
        self._lock = threading.Lock()
        self.unwrapper = FeedbackUnwrapper(self._codec)
        """Unwraps each board's position and sample time (receive thread only)."""

    def receive(
        self, msg: can.Message, now_s: float, bus_stamp_s: float | None = None
    ) -> FrameKind:
        """Take one frame.  Never raises for a frame's content: a bad one is counted.

        :param now_s: when the frame was read, on the clock the port's staleness is measured on.
        :param bus_stamp_s: when the frame was on the bus, on the same clock, or None when
            unknown (the feedback sample is then timed ``now_s``, and counted in
            ``LinkStats.reader_stamped_frames``).
        """
        rx = self._rx
        if msg.is_error_frame:
            self._error_frame(msg)
            return FrameKind.ERROR_FRAME
        rx.frames_received += 1
        if msg.is_extended_id or msg.is_remote_frame:
            rx.frames_ignored += 1
            return FrameKind.IGNORED
        stamp_s = now_s if bus_stamp_s is None else bus_stamp_s
        try:
            decoded = self._codec.decode(msg.arbitration_id, bytes(msg.data))
        except ProtocolError as exc:
            self.count_decode_error(type(exc).__name__)
            self._refused(msg.arbitration_id, stamp_s, type(exc).__name__)
            if self._log is not None:
                self._log.warning("dropped frame 0x%03x: %s", msg.arbitration_id, exc)
            return FrameKind.REFUSED
        if isinstance(decoded, WheelFeedback | WheelStatus):
            wheel = self._wheel_of_node.get(decoded.node_id)
            if wheel is None:
                rx.frames_ignored += 1
                return FrameKind.UNKNOWN_NODE
            kind = FrameKind.STATUS if isinstance(decoded, WheelStatus) else FrameKind.FEEDBACK
            self._arrive(_STREAMS[type(decoded)], wheel, stamp_s, decoded.counter)
            if not self._counter_ok(type(decoded), wheel, decoded.counter):
                return kind  # a repeated counter: a stuck sender, dropped (counted)
            if isinstance(decoded, WheelStatus):
                status = StatusSample(decoded, now_s, bus_stamp_s)
                with self._lock:
                    self._status[wheel] = status
                return kind
            if bus_stamp_s is None:
                rx.reader_stamped += 1
            position_counts, board_time_s = self.unwrapper.update(wheel, decoded, stamp_s)
            sample = FeedbackSample(
                position_counts,
                decoded.velocity_radps,
                decoded.flags,
                decoded.counter,
                now_s,
                bus_stamp_s,
                board_time_s,
            )
            with self._lock:
                self._feedback[wheel] = sample
            return kind
        if isinstance(decoded, ImuYawRate):
            self._arrive(StreamKind.IMU, None, stamp_s, decoded.counter)
            if self._counter_ok(ImuYawRate, None, decoded.counter):
                self._imu = ImuSample(decoded.yaw_rate_radps, decoded.valid, now_s)
            return FrameKind.IMU
        rx.frames_ignored += 1  # host-to-board traffic (another host, or our own echo)
        return FrameKind.IGNORED

    def _arrive(
        self,
        kind: StreamKind,
        wheel: Wheel | None,
        stamp_s: float,
        counter: int | None,
        error: str | None = None,
    ) -> None:
        """Hand one frame of a supervised stream over."""
        arrival = Arrival(self._next_seq, kind, wheel, stamp_s, counter, error)
        with self._lock:
            self._arrivals.append(arrival)
        self._next_seq += 1

    def _refused(self, arbitration_id: int, stamp_s: float, error: str) -> None:
        """A refused frame of a supervised stream still tells the supervision it came."""
        try:
            info, node = self._codec.identify(arbitration_id)
        except ProtocolError:
            return
        kind = _STREAMS.get(info.message_type)
        if kind is None:
            return
        wheel = None if node is None else self._wheel_of_node.get(node)
        if kind is not StreamKind.IMU and wheel is None:
            return
        self._arrive(kind, wheel, stamp_s, None, error)

    def _error_frame(self, msg: can.Message) -> None:
        """A SocketCAN error frame: the controller's error state, the bus-off count."""
        rx = self._rx
        arbitration_id = msg.arbitration_id
        data = bytes(msg.data)
        rx.error_frames += 1
        rx.last_error = f"error frame 0x{arbitration_id:x}"
        rx.last_error_frame = describe_error_frame(arbitration_id, data)
        if arbitration_id & CAN_ERR_CNT and len(data) >= 8:
            rx.tx_error_counter, rx.rx_error_counter = data[6], data[7]
        if arbitration_id & CAN_ERR_RESTARTED:
            rx.bus_off = False
            rx.error_state = "active"
        if arbitration_id & CAN_ERR_CRTL and len(data) > 1 and not rx.bus_off:
            status = data[1]
            if status & CAN_ERR_CRTL_ACTIVE:
                rx.error_state = "active"
            if status & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING):
                rx.error_state = "warning"
            if status & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
                rx.error_state = "passive"
                rx.error_passive_events += 1
        if arbitration_id & CAN_ERR_BUSOFF:
            if not rx.bus_off:
                rx.bus_off_count += 1
            rx.bus_off = True
            rx.error_state = "bus-off"
        if self._log is not None:
            self._log.warning("CAN error frame id=0x%x: %s", arbitration_id, rx.last_error_frame)

    def count_decode_error(self, kind: str) -> None:
        """Count a frame that could not be used, under ``kind`` (``LinkStats.decode_errors``);
        the live port also counts its own failures handling a frame here (``internal:...``)."""
        with self._lock:
            self._decode_errors[kind] = self._decode_errors.get(kind, 0) + 1

    def count_receive_error(self, text: str) -> None:
        """Count a failed receive of the bus itself (``LinkStats.receive_errors``)."""
        self._rx.receive_errors += 1
        self._rx.last_error = text

    def _counter_ok(self, kind: type, wheel: Wheel | None, counter: int) -> bool:
        """Classify the alive counter; a repeated counter means a stuck sender: drop it."""
        result = self._checkers[(kind, wheel)].check(counter)
        if result.status is CounterStatus.REPEATED:
            self._rx.counter_repeats += 1
            return False
        if result.status is CounterStatus.SKIPPED:
            self._rx.counter_skips += result.skipped
        return True

    def snapshot(self, receiver_heartbeat_s: float, tx: TxCounters) -> RxSnapshot:
        """Everything received so far, with the port's send counters and heartbeat.

        :param receiver_heartbeat_s: when the port's receiver last completed a wait.
        :param tx: the port's send counters; their last error wins over a receive error.
        """
        rx = self._rx
        with self._lock:
            feedback = dict(self._feedback)
            status = dict(self._status)
            decode_errors = dict(self._decode_errors)
            arrivals = tuple(self._arrivals)
        return RxSnapshot(
            feedback=feedback,
            status=status,
            imu=self._imu,
            receiver_heartbeat_s=receiver_heartbeat_s,
            stats=LinkStats(
                frames_sent=tx.frames_sent,
                send_errors=tx.send_errors,
                frames_received=rx.frames_received,
                frames_ignored=rx.frames_ignored,
                decode_errors=decode_errors,
                counter_repeats=rx.counter_repeats,
                counter_skips=rx.counter_skips,
                error_frames=rx.error_frames,
                receive_errors=rx.receive_errors,
                reader_stamped_frames=rx.reader_stamped,
                bus_off=rx.bus_off,
                last_error=tx.last_error or rx.last_error,
                bus_off_count=rx.bus_off_count,
                error_state=rx.error_state,
                error_passive_events=rx.error_passive_events,
                tx_error_counter=rx.tx_error_counter,
                rx_error_counter=rx.rx_error_counter,
                last_error_frame=rx.last_error_frame,
            ),
            arrivals=arrivals,
        )
