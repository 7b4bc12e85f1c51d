"""CAN traffic recording (``run --record FILE``) and the offline odometry replay (``replay``).

Recording: :class:`TrafficRecorder` is the ``on_frame`` hook of
:class:`~mecanum_drive.bus.can_port.CanDriveHardware`, which calls it from two threads (the
receiver for every received frame, the control loop for every sent one).  The hook only puts the
frame on a bounded queue (never blocks, never does I/O: a slow disk must not stall the loop; a
full queue drops and counts); one writer thread writes with python-can's writer for the file's
extension (``can.Logger``): candump ``.log``, Vector ``.asc`` or ``.blf``.  Received frames keep
the bus's timestamp (wall-clock epoch seconds on SocketCAN and ``virtual``); sent frames are
stamped with the wall clock when handed over, and recorded with ``is_rx = False``.  What the host
receives passes the kernel's id filters first: the recording holds the frames this host sees.

Replay: :func:`replay_odometry` re-runs :class:`~mecanum_drive.odometry.estimator.Odometry` over a
recording's received ``WheelFeedback`` (and ``ImuYawRate``) frames, with each frame's timestamp
as time, and returns the track.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import defaultdict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from firmware_proto.codec import Codec, default_codec
from firmware_proto.counter import AliveCounterChecker, CounterStatus
from firmware_proto.errors import ProtocolError
from firmware_proto.messages import ImuYawRate, WheelFeedback
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import ConfigError, ConfigIssue
from mecanum_drive.odometry.estimator import Odometry, UpdateOutcome

log = logging.getLogger(__name__)

#: File extensions a recording may have (python-can's writer/reader chosen by it).
RECORDING_SUFFIXES = (".log", ".asc", ".blf")
#: Frames waiting for the writer at most; more are dropped and counted.
QUEUE_FRAMES = 100_000
_STOP = object()


def check_recording_path(path: Path, option: str, *, for_writing: bool) -> None:
    """Refuse an unsupported extension (or a missing file, for reading) up front.

    :raises ConfigError: naming ``option``.
    """
    suffix = path.suffix.lower()
    if suffix not in RECORDING_SUFFIXES:
        raise ConfigError(
            [
                ConfigIssue(
                    option,
                    f"got {str(path)!r}, expected a file ending in "
                    f"{', '.join(RECORDING_SUFFIXES)} (candump log, Vector ASC or BLF)",
                )
            ],
            "command line",
        )
    if not for_writing and not path.is_file():
        raise ConfigError([ConfigIssue(option, f"{str(path)!r} does not exist")], "command line")


class TrafficRecorder:
    """Writes every frame handed to it to a python-can log file (see the module docstring).

    :param path: the file; its extension picks the format.
    :param channel: channel name written for frames that carry none.
    """

    def __init__(
        self, path: Path, *, channel: str = "can0", queue_frames: int = QUEUE_FRAMES
    ) -> None:
        check_recording_path(path, "--record", for_writing=True)
        try:
            self._writer: Any = can.Logger(str(path))
        except (OSError, ValueError) as exc:
            raise ConfigError(
                [ConfigIssue("--record", f"cannot write {str(path)!r}: {exc}")], "command line"
            ) from exc
        self.path = path
        self._channel = channel
        self._queue: queue.Queue[object] = queue.Queue(maxsize=queue_frames)
        self.recorded = 0
        self.dropped = 0
        self.write_errors = 0
        self._closed = False
        self._thread = threading.Thread(target=self._write, name="mecanum-record", daemon=True)
        self._thread.start()

    def __call__(self, msg: can.Message) -> None:
        """The ``on_frame`` hook (any thread; never blocks)."""
        # A frame CanDriveHardware sent is one it built itself: no timestamp, no channel.
        if msg.is_rx and msg.timestamp != 0.0:
            frame = msg
        else:
            frame = can.Message(
                timestamp=time.time(),  # wall clock, as the bus stamps received frames
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                dlc=msg.dlc,
                data=bytes(msg.data),
                is_rx=False,
                channel=msg.channel or self._channel,
            )
        if frame.channel is None:
            frame.channel = self._channel
        try:
            self._queue.put_nowait(frame)
        except queue.Full:
            self.dropped += 1  # GIL-atomic enough for a counter read only for reporting

    def _write(self) -> None:
        writer = self._writer
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            assert isinstance(item, can.Message)
            try:
                writer.on_message_received(item)
                self.recorded += 1
            except Exception as exc:  # a full disk must not kill the daemon
                self.write_errors += 1
                if self.write_errors == 1:
                    log.error("recording to %s failed: %s (further errors counted)", self.path, exc)

    def close(self) -> None:
        """Write what is queued, then close the file.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join(timeout=10.0)
        try:
            self._writer.stop()
        except Exception as exc:
            log.error("closing the recording %s failed: %s", self.path, exc)
        log.info(
            "recording %s: %d frames written, %d dropped, %d write errors",
            self.path,
            self.recorded,
            self.dropped,
            self.write_errors,
        )


def read_recording(path: Path) -> Iterator[can.Message]:
    """The frames of a recording, in file order (python-can's ``can.LogReader``).

    :raises ConfigError: unsupported extension, missing or unreadable file.
    """
    check_recording_path(path, "FILE", for_writing=False)
    try:
        reader = can.LogReader(str(path))
    except (OSError, ValueError) as exc:
        raise ConfigError(
            [ConfigIssue("FILE", f"cannot read {str(path)!r}: {exc}")], "command line"
        ) from exc
    try:
        yield from reader
    finally:
        reader.stop()


# -- replay ---------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class TrackPoint:
    """One odometry estimate of the replay: time from the first frame, s; pose; twist."""

    t_s: float
    x_m: float
    y_m: float
    theta_rad: float
    vx_mps: float
    vy_mps: float
    wz_radps: float

    def as_dict(self) -> dict[str, float]:
        return {
            "t_s": self.t_s,
            "x_m": self.x_m,
            "y_m": self.y_m,
            "theta_rad": self.theta_rad,
            "vx_mps": self.vx_mps,
            "vy_mps": self.vy_mps,
            "wz_radps": self.wz_radps,
        }


TRACK_COLUMNS = ("t_s", "x_m", "y_m", "theta_rad", "vx_mps", "vy_mps", "wz_radps")


@dataclass(slots=True)
class ReplayStats:
    """What the replay read."""

    frames: int = 0
    sent_frames: int = 0
    feedback_frames: int = 0
    imu_frames: int = 0
    decode_errors: int = 0
    counter_repeats: int = 0
    unknown_nodes: int = 0
    other_frames: int = 0
    first_stamp_s: float = math.nan
    last_stamp_s: float = math.nan
    outcomes: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class ReplayResult:
    """The replayed track (decimated), its final point and what was read."""

    track: tuple[TrackPoint, ...]
    final: TrackPoint | None
    stats: ReplayStats
    distance_m: float


def replay_odometry(
    frames: Iterable[can.Message],
    cfg: RobotConfig,
    *,
    every_s: float = 0.0,
    codec: Codec | None = None,
) -> ReplayResult:
    """Run the odometry over recorded frames, as the live loop does, with frame timestamps as
    time.

    The live daemon hands the odometry, once per control cycle, the newest sample of each wheel;
    the replay does the same on a grid of ``control.loop_hz`` cycles laid over the recording.
    Only received frames (``is_rx``) are used, and the live receiver's alive-counter rule (a
    repeated counter is a stuck sender: dropped) applies.

    :param every_s: keep at most one track point per this many seconds (0: every update).
    """
    codec = codec or default_codec()
    odom = Odometry.from_config(cfg)
    period = 1.0 / cfg.control.loop_hz
    wheel_of_node = {cfg.wheels[w].node_id: w for w in WHEEL_ORDER}
    checkers: defaultdict[tuple[str, Wheel | None], AliveCounterChecker] = defaultdict(
        AliveCounterChecker
    )
    stats = ReplayStats()
    track: list[TrackPoint] = []
    pending: dict[Wheel, tuple[int, float, float] | None] = {}
    pending_imu: list[tuple[float, float]] = []
    state = _ReplayState()

    def counter_ok(kind: str, wheel: Wheel | None, counter: int) -> bool:
        if checkers[(kind, wheel)].check(counter).status is CounterStatus.REPEATED:
            stats.counter_repeats += 1
            return False
        return True

    def cycle(now_s: float) -> None:
        changed = False
        if pending:
            outcome = odom.update(now_s, pending)
            pending.clear()
            if outcome is not UpdateOutcome.NO_MEASUREMENT:
                stats.outcomes[outcome.value] = stats.outcomes.get(outcome.value, 0) + 1
                changed = True
        for stamp_s, rate in pending_imu:
            changed |= odom.update_yaw_rate(stamp_s, rate)
        pending_imu.clear()
        if changed:
            state.add_point(odom, track, every_s)

    next_cycle: float | None = None
    for msg in frames:
        stats.frames += 1
        if not msg.is_rx:
            stats.sent_frames += 1
            continue
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            stats.other_frames += 1
            continue
        stamp = float(msg.timestamp)
        if next_cycle is None:
            state.t0 = stamp
            stats.first_stamp_s = stamp
            next_cycle = stamp + period
        stats.last_stamp_s = stamp
        if stamp >= next_cycle:
            # The cycles since the last frame: only the first has anything new to hand over.
            cycle(next_cycle)
            next_cycle += period * (math.floor((stamp - next_cycle) / period) + 1)
        try:
            decoded = codec.decode(msg.arbitration_id, bytes(msg.data))
        except ProtocolError:
            stats.decode_errors += 1
            continue
        if isinstance(decoded, WheelFeedback):
            wheel = wheel_of_node.get(decoded.node_id)
            if wheel is None:
                stats.unknown_nodes += 1
                continue
            stats.feedback_frames += 1
            if counter_ok("feedback", wheel, decoded.counter):
                pending[wheel] = (decoded.position_counts, decoded.velocity_radps, stamp)
        elif isinstance(decoded, ImuYawRate):
            stats.imu_frames += 1
            if decoded.valid and counter_ok("imu", None, decoded.counter):
                pending_imu.append((stamp, decoded.yaw_rate_radps))
        else:
            stats.other_frames += 1
    if next_cycle is not None:
        cycle(next_cycle)
    final = state.last
    if final is not None and (not track or track[-1] is not final):
        track.append(final)
    return ReplayResult(tuple(track), final, stats, state.distance_m)


@dataclass(slots=True)
class _ReplayState:
    t0: float = 0.0
    last: TrackPoint | None = None
    last_kept_s: float = -math.inf
    distance_m: float = 0.0

    def add_point(self, odom: Odometry, track: list[TrackPoint], every_s: float) -> None:
        pose, twist = odom.pose, odom.twist
        time_s = odom.time_s if odom.time_s is not None else self.t0
        point = TrackPoint(
            time_s - self.t0, pose.x, pose.y, pose.theta, twist.vx, twist.vy, twist.wz
        )
        if self.last is not None:
            self.distance_m += math.hypot(point.x_m - self.last.x_m, point.y_m - self.last.y_m)
        self.last = point
        if point.t_s - self.last_kept_s >= every_s:
            track.append(point)
            self.last_kept_s = point.t_s
