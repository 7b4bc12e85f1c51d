"""The CAN implementation of the hardware port, over any python-can bus.

A reader thread of its own (not python-can's Notifier, whose thread dies on the first exception
from ``recv``: python-can #1039, #1667) receives and hands every frame to the one receive path,
:class:`~mecanum_drive.bus.receiver.FrameReceiver` (decode, node to wheel, alive counters, newest
sample per board; the replay uses the same).  Every per-frame problem is counted and never stops
the reader; the reader's heartbeat lets the
loop detect a dead or hung receive path.  Sends are non-blocking: a full kernel queue (ENOBUFS) or
a link error drops the frame and counts it, because a queued stale motor command is worse than
none.  Kernel-side id filters (``can_filters``) keep other traffic off this process's CPU on
SocketCAN; other interfaces apply them in software.

:func:`restart_ms_warning` reads a SocketCAN interface's ``restart-ms`` (``ip -details link
show``): 0 means a controller that went bus-off stays off until someone restarts it by hand.
"""

from __future__ import annotations

import logging
import re
import subprocess
import threading
import time
from collections.abc import Callable, Sequence

import can

from firmware_proto.codec import Codec, default_codec
from firmware_proto.messages import Message
from mecanum_drive.bus.port import RxSnapshot
from mecanum_drive.bus.receiver import RECEIVED_MESSAGES, FrameReceiver, TxCounters
from mecanum_drive.bus.timestamps import bus_stamp_on_monotonic
from mecanum_drive.config import CanConfig, RobotConfig
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.errors import DriveError
from mecanum_drive.throttle import ThrottledLogger

log = logging.getLogger(__name__)


#: How long one ``recv`` waits; bounds how stale the heartbeat gets on a quiet bus.
RECV_TIMEOUT_S = 0.02
#: A gap this long between two of the reader's wake-ups logs a warning (throttled), s.
READER_STALL_WARN_S = 0.1
#: How long ``ip -details link show`` may take, s.
IP_TIMEOUT_S = 2.0

_RESTART_MS = re.compile(r"\brestart-ms (\d+)\b")


def socketcan_restart_ms(channel: str, *, ip_command: Sequence[str] = ("ip",)) -> int | None:
    """The ``restart-ms`` of a SocketCAN interface, from ``ip -details link show dev CHANNEL``
    (the kernel's ``IFLA_CAN_RESTART_MS``; sysfs does not show it).

    :param ip_command: the ``ip`` program (and any leading arguments).
    :returns: milliseconds (0: no automatic restart after bus-off), or None: no such
        interface, not a CAN controller (vcan has no restart-ms: it never goes bus-off), or no
        ``ip`` program.
    """
    try:
        shown = subprocess.run(
            [*ip_command, "-details", "link", "show", "dev", channel],
            capture_output=True,
            text=True,
            timeout=IP_TIMEOUT_S,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if shown.returncode != 0:
        return None
    found = _RESTART_MS.search(shown.stdout)
    return int(found.group(1)) if found else None


def restart_ms_warning(can_cfg: CanConfig, *, ip_command: Sequence[str] = ("ip",)) -> str | None:
    """A warning when the configured SocketCAN interface restarts no controller after bus-off
    (``restart-ms`` 0), else None (another interface, vcan, restart-ms set, or unknown)."""
    if can_cfg.interface != "socketcan":
        return None
    channel = can_cfg.channel
    if socketcan_restart_ms(channel, ip_command=ip_command) != 0:
        return None
    return (
        f"{channel}: restart-ms is 0: after a bus-off the controller stays off until "
        f"'ip link set {channel} type can restart'; set one (ip link set {channel} down; ip "
        f"link set {channel} type can restart-ms 100; ip link set {channel} up).  The drive "
        "faults on bus-off either way and waits for clear_faults and arm"
    )


def open_bus(
    can_cfg: CanConfig, *, receive_filters: list[dict[str, int]] | None = None
) -> can.BusABC:
    """Open the configured bus (python-can ``interface``/``channel``/``bitrate``).

    :raises DriveError: the interface cannot be opened (wraps python-can's error).
    """
    kwargs: dict[str, object] = {"interface": can_cfg.interface, "channel": can_cfg.channel}
    if can_cfg.interface not in ("virtual", "socketcan"):
        kwargs["bitrate"] = can_cfg.bitrate  # SocketCAN's bitrate is set with `ip link`
    if can_cfg.interface == "virtual":
        kwargs["receive_own_messages"] = False
    try:
        return can.Bus(can_filters=receive_filters, **kwargs)  # type: ignore[arg-type]
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise DriveError(
            f"cannot open CAN bus interface={can_cfg.interface!r} "
            f"channel={can_cfg.channel!r}: {exc}"
        ) from exc


def open_drive_bus(cfg: RobotConfig, *, codec: Codec | None = None) -> can.BusABC:
    """Open the configured bus with kernel-side filters for exactly the frames the receiver
    uses (:data:`~mecanum_drive.bus.receiver.RECEIVED_MESSAGES`): feedback and status of the
    configured boards, and the chassis IMU's yaw rate.

    :raises DriveError: the bus cannot be opened.
    """
    codec = codec or default_codec()
    nodes = [cfg.wheels[w].node_id for w in WHEEL_ORDER]
    # Named, not the codec's default (what a WheelBoard sends): the IMU is another sender.
    filters = codec.receive_filters(nodes, RECEIVED_MESSAGES)
    return open_bus(cfg.can, receive_filters=filters)


class CanDriveHardware:
    """:class:`mecanum_drive.bus.port.DriveHardware` over a python-can bus.

    :param bus: an open bus; closed by :meth:`close` when ``owns_bus``.
    :param clock: monotonic clock in seconds (injectable for tests).
    :param wall_clock: the clock of python-can's ``Message.timestamp`` (``time.time``), or
        ``None`` to ignore bus timestamps.  Feedback samples carry the bus's own receive time
        where it has one (``FeedbackSample.bus_stamp_s``; SocketCAN: the kernel's, when the
        frame arrived; virtual: when it was sent), mapped onto ``clock``: the reader thread's
        scheduling delay (it shares the GIL with the control loop) then does not perturb the
        intervals between encoder samples the odometry divides by.  A timestamp that is
        missing or implausible (a device clock of its own epoch; see
        :func:`mecanum_drive.bus.timestamps.bus_stamp_on_monotonic`) is not used (the sample is
        timed when read), and is counted in ``LinkStats.reader_stamped_frames``.  Staleness is
        always measured from the reading (``stamp_s``).
    """

    def __init__(
        self,
        bus: can.BusABC,
        cfg: RobotConfig,
        *,
        codec: Codec | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] | None = time.time,
        owns_bus: bool = True,
        on_frame: Callable[[can.Message], None] | None = None,
    ) -> None:
        self._bus = bus
        self._codec = codec or default_codec()
        self._clock = clock
        self._wall_clock = wall_clock
        self._owns_bus = owns_bus
        self._on_frame = on_frame
        self._recv_log = ThrottledLogger(log, interval_s=5.0)
        self._receiver = FrameReceiver(cfg, codec=self._codec, log=self._recv_log)
        self._tx = TxCounters()
        self._heartbeat_s = clock()
        self._running = threading.Event()
        self._send_log = ThrottledLogger(log, interval_s=5.0)
        self._stall_log = ThrottledLogger(log, interval_s=5.0)
        self._running.set()
        self._thread = threading.Thread(target=self._reader, name="mecanum-can-rx", daemon=True)
        self._thread.start()

    @classmethod
    def open(
        cls,
        cfg: RobotConfig,
        *,
        codec: Codec | None = None,
        on_frame: Callable[[can.Message], None] | None = None,
    ) -> CanDriveHardware:
        """Open the configured bus with kernel-side filters for exactly the frames the host
        needs (:func:`open_drive_bus`) and start receiving.

        :raises DriveError: the bus cannot be opened.
        """
        codec = codec or default_codec()
        return cls(open_drive_bus(cfg, codec=codec), cfg, codec=codec, on_frame=on_frame)

    # -- receive ---------------------------------------------------------------------------------

    def _reader(self) -> None:
        receiver = self._receiver
        while self._running.is_set():
            try:
                msg = self._bus.recv(timeout=RECV_TIMEOUT_S)
            except Exception as exc:  # a dead link must not kill the receiver
                receiver.count_receive_error(f"receive: {exc}")
                self._recv_log.warning("receive error (%s): %s", type(exc).__name__, exc)
                time.sleep(RECV_TIMEOUT_S)
                self._heartbeat_s = self._clock()
                continue
            now = self._clock()
            if now - self._heartbeat_s > READER_STALL_WARN_S:
                self._stall_log.warning(
                    "receive thread stalled %.0f ms (the process or machine did not run it)",
                    (now - self._heartbeat_s) * 1000.0,
                )
            self._heartbeat_s = now
            if msg is None:
                continue
            try:
                if self._on_frame is not None:
                    self._on_frame(msg)
                receiver.receive(msg, now, self._bus_stamp(msg, now))
            except Exception as exc:  # never let one frame kill the receiver
                receiver.count_decode_error(f"internal:{type(exc).__name__}")
                self._recv_log.exception("error handling frame 0x%03x", msg.arbitration_id)

    def _bus_stamp(self, msg: can.Message, now: float) -> float | None:
        """The frame's receive time on ``clock`` from the bus's timestamp, where plausible."""
        if self._wall_clock is None:
            return None
        return bus_stamp_on_monotonic(msg.timestamp, now, self._wall_clock())

    # -- port ------------------------------------------------------------------------------------

    def send(self, messages: Sequence[Message]) -> int:
        """See :meth:`mecanum_drive.bus.port.DriveHardware.send`."""
        sent = 0
        tx = self._tx
        for message in messages:
            try:
                arbitration_id, data = self._codec.encode(message)
                frame = can.Message(
                    arbitration_id=arbitration_id,
                    data=data,
                    is_extended_id=False,
                    is_rx=False,
                    timestamp=time.time(),  # a log stamp only, as the bus stamps rx frames
                )
                self._bus.send(frame, timeout=0.0)
            except Exception as exc:  # ENOBUFS, link down, bus-off, encode error: drop, count
                tx.send_errors += 1
                tx.last_error = f"send: {exc}"
                self._send_log.warning("send failed (%s): %s", type(exc).__name__, exc)
            else:
                sent += 1
                if self._on_frame is not None:
                    self._on_frame(frame)
        tx.frames_sent += sent
        return sent

    def snapshot(self) -> RxSnapshot:
        """See :meth:`mecanum_drive.bus.port.DriveHardware.snapshot`."""
        return self._receiver.snapshot(self._heartbeat_s, self._tx)

    def reader_alive(self) -> bool:
        """True while the reader thread runs."""
        return self._thread.is_alive()

    def close(self) -> None:
        """Stop the reader, then shut the bus down (if owned)."""
        self._running.clear()
        self._thread.join(timeout=1.0)
        if self._owns_bus:
            self._bus.shutdown()
