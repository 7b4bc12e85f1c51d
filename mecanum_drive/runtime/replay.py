"""The offline odometry replay (``mecanum-drive replay``): the live drive's wiring, run over a
recording instead of a bus.

:func:`replay_odometry` wires the drive (:func:`~mecanum_drive.runtime.drive.wire_drive`: the
odometry feed as the control loop's observer) on a
:class:`~mecanum_drive.bus.replay.ReplayHardware` port and runs the loop's cycles on a
``control.loop_hz`` grid laid over the recording's timestamps, from its first received frame.
Each cycle is the live one (:meth:`~mecanum_drive.runtime.loop.DriveLoop.run_cycle`): the port
has received every frame stamped before it, and the feed hands the odometry the newest sample
of each wheel and the newest IMU yaw rate, exactly as in the daemon.  A cycle after which
nothing arrived would hand over nothing new, so the grid skips ahead to the next frame's cycle.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import can

from firmware_proto.codec import Codec
from mecanum_drive.bus.receiver import FrameKind
from mecanum_drive.bus.replay import ReplayHardware, ReplayTally
from mecanum_drive.config import RobotConfig
from mecanum_drive.odometry.estimator import OdometrySnapshot
from mecanum_drive.runtime.drive import wire_drive

#: The track's columns, in the order of :class:`TrackPoint`'s fields.
TRACK_COLUMNS = ("t_s", "x_m", "y_m", "theta_rad", "vx_mps", "vy_mps", "wz_radps")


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
        """The point keyed by :data:`TRACK_COLUMNS`."""
        return dataclasses.asdict(self)


@dataclass(frozen=True, slots=True)
class ReplayStats:
    """What the replay read.

    :param frames: every frame of the recording; :param sent_frames: the host's own (skipped).
    :param feedback_frames: WheelFeedback of the configured boards (repeated counters included).
    :param status_frames: WheelStatus of the configured boards.
    :param imu_frames: ImuYawRate frames.
    :param decode_errors: received frames the codec refused.
    :param counter_repeats: board frames dropped for a repeated alive counter.
    :param unknown_nodes: board frames from node ids no wheel is configured with.
    :param other_frames: the other received frames (status, error, remote, extended frames and
        host-to-board traffic).
    :param first_stamp_s: timestamp of the first received frame (NaN: none), s.
    :param last_stamp_s: timestamp of the last received frame, s.
    :param outcomes: the odometry's update outcomes (``UpdateOutcome`` values) and their counts.
    """

    frames: int
    sent_frames: int
    feedback_frames: int
    status_frames: int
    imu_frames: int
    decode_errors: int
    counter_repeats: int
    unknown_nodes: int
    other_frames: int
    first_stamp_s: float
    last_stamp_s: float
    outcomes: Mapping[str, int]

    @property
    def board_frames(self) -> int:
        """Received frames this robot's boards (or its IMU) sent."""
        return self.feedback_frames + self.status_frames + self.imu_frames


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
    """Run the live drive's cycles over recorded frames (see the module docstring).

    :param frames: the recording, in file order (:func:`mecanum_drive.bus.recording.
        read_recording`).
    :param every_s: keep at most one track point per this many seconds (0: every update).
    :raises UsageError: the recording cannot be read (from ``frames``).
    """
    port = ReplayHardware(frames, cfg, codec=codec)
    drive = wire_drive(cfg, port, clock=port.clock, realtime=False)
    track = _Track(every_s, drive.odometry.snapshot())
    try:
        first_s = port.next_stamp_s()
        if first_s is not None:
            track.t0_s = first_s
            period_s = drive.loop.period_s
            cycle_s = first_s + period_s
            while (stamp_s := port.next_stamp_s()) is not None:
                if stamp_s >= cycle_s:  # no frame since the last cycle: skip to the next one's
                    cycle_s += period_s * (math.floor((stamp_s - cycle_s) / period_s) + 1)
                port.advance(cycle_s)
                drive.loop.run_cycle(cycle_s)
                track.add(drive.odometry.snapshot())
                cycle_s += period_s
    finally:
        port.close()  # the loop never ran a thread; there is no bus to zero and disarm
    link = port.snapshot().stats
    outcomes = {o.value: n for o, n in drive.odometry.outcomes().items()}
    return ReplayResult(
        track.finish(),
        track.last,
        _stats(port.tally, link.counter_repeats, outcomes),
        track.distance_m,
    )


def _stats(tally: ReplayTally, counter_repeats: int, outcomes: Mapping[str, int]) -> ReplayStats:
    return ReplayStats(
        frames=tally.frames,
        sent_frames=tally.sent_frames,
        feedback_frames=tally.count(FrameKind.FEEDBACK),
        status_frames=tally.count(FrameKind.STATUS),
        imu_frames=tally.count(FrameKind.IMU),
        decode_errors=tally.count(FrameKind.REFUSED),
        counter_repeats=counter_repeats,
        unknown_nodes=tally.count(FrameKind.UNKNOWN_NODE),
        other_frames=sum(
            tally.count(k) for k in (FrameKind.STATUS, FrameKind.ERROR_FRAME, FrameKind.IGNORED)
        ),
        first_stamp_s=tally.first_stamp_s,
        last_stamp_s=tally.last_stamp_s,
        outcomes=outcomes,
    )


class _Track:
    """The track points of every new odometry estimate, decimated to one per ``every_s``."""

    def __init__(self, every_s: float, initial: OdometrySnapshot) -> None:
        self.every_s = every_s
        self.t0_s = 0.0
        self.last: TrackPoint | None = None
        self.distance_m = 0.0
        self._points: list[TrackPoint] = []
        self._last_kept_s = -math.inf
        self._snapshot = initial

    def add(self, snap: OdometrySnapshot) -> None:
        """Add ``snap`` if the feed published a new estimate (a new snapshot object)."""
        if snap is self._snapshot:
            return
        self._snapshot = snap
        pose, twist = snap.pose, snap.twist
        time_s = snap.stamp_s if snap.initialized else self.t0_s
        point = TrackPoint(
            time_s - self.t0_s, pose.x, pose.y, pose.theta, twist.vx, twist.vy, twist.wz
        )
        if self.last is not None:
            self.distance_m += math.hypot(point.x_m - self.last.x_m, point.y_m - self.last.y_m)
        self.last = point
        if point.t_s - self._last_kept_s >= self.every_s:
            self._points.append(point)
            self._last_kept_s = point.t_s

    def finish(self) -> tuple[TrackPoint, ...]:
        """The kept points, ending with the final one."""
        if self.last is not None and (not self._points or self._points[-1] is not self.last):
            self._points.append(self.last)
        return tuple(self._points)
