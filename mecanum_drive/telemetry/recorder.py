"""The daemon's telemetry: every CAN frame and every control cycle, as ROS 2 messages, to the MCAP
recording and the Foxglove live view.

:class:`TelemetryRecorder` plugs into the drive twice, as the traffic recorder does: as the
hardware port's ``on_frame`` hook (the receive thread and the control loop call it with every
frame) and as a cycle observer of the control loop (after the odometry feed, so it sees that
cycle's estimate).  Both only put a reference on a bounded queue (never block, never encode: a
slow disk or a slow client must not stall the loop; a full queue drops and counts).  One writer
thread turns the items into messages (:mod:`~mecanum_drive.telemetry.messages`), encodes each
once (:class:`~mecanum_drive.telemetry.cdr.CdrEncoder`) and hands the bytes to every sink.

What it writes (:data:`~mecanum_drive.telemetry.messages.CHANNELS`):

* each frame on ``/from_can_bus`` or ``/to_can_bus``, stamped with the bus's receive time or
  the hand-over time of a sent frame (epoch, as the candump recording does);
* each new odometry estimate on ``/odom`` and ``/tf``, stamped with the time of the wheel
  measurement it refers to;
* each cycle with new wheel feedback, the four wheels on ``/joint_states``: angle (unwrapped
  from the encoder counts, wheel sign) and speed, stamped with the newest sample's time;
* each cycle, the setpoint on ``/cmd_vel`` and the twist commanded on ``/cmd_vel_out``;
* every ``diagnostics_period_s``, ``/diagnostics`` from the loop's health, with each board's
  bus voltage, motor current and temperature from its latest WheelStatus;
* with ``--simulate``, every ``truth_period_s``, the simulator's ground truth on
  ``/sim/ground_truth``.

Monotonic stamps go to the epoch by :func:`~mecanum_drive.telemetry.stamps.wall_clock_map`,
re-read for every item.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import can

from firmware_proto.messages import position_delta_counts
from mecanum_drive.bus.port import RxSnapshot
from mecanum_drive.command.controller import CycleResult
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Pose2D, Twist
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.odometry.estimator import OdometrySnapshot
from mecanum_drive.odometry.feed import OdometryFeed, odometry_to_dict
from mecanum_drive.runtime.health import HealthSnapshot
from mecanum_drive.telemetry import messages as m
from mecanum_drive.telemetry.cdr import CdrEncoder
from mecanum_drive.telemetry.stamps import StampMap, seconds_to_ns, wall_clock_map

log = logging.getLogger(__name__)

#: Items waiting for the writer at most (about 10 s of a running drive); more are dropped.
QUEUE_ITEMS = 20_000
#: The ground truth is sampled this often by default, s.
TRUTH_PERIOD_S = 0.02
#: Diagnostics are written this often by default, s (diagnostic_updater's default period).
DIAGNOSTICS_PERIOD_S = 1.0
_STOP = object()


class Sink(Protocol):
    """Where encoded messages go (:class:`~mecanum_drive.telemetry.mcap_sink.McapSink`,
    :class:`~mecanum_drive.telemetry.foxglove_sink.FoxgloveSink`)."""

    name: str

    def write(self, channel: m.Channel, data: bytes, stamp_ns: int) -> None:
        """Take one message."""
        ...

    def close(self) -> None:
        """Flush and close."""
        ...


class TruthSource(Protocol):
    """What the recorder reads of the simulator (``SimRunner.truth()``)."""

    def __call__(self) -> Any:
        """A sample with ``time_s`` (monotonic), ``pose`` and ``twist``."""
        ...


class TelemetryRecorder:
    """See the module docstring.

    :param cfg: the robot configuration (encoder scales, frame ids, health limits).
    :param sinks: where the messages go; closed by :meth:`close`.
    :param truth: the simulator's ground truth, with ``--simulate``.
    :param channel_name: written as the frame id of frames that carry no channel.
    """

    def __init__(
        self,
        cfg: RobotConfig,
        sinks: Sequence[Sink],
        *,
        truth: TruthSource | None = None,
        channel_name: str = "can0",
        diagnostics_period_s: float = DIAGNOSTICS_PERIOD_S,
        truth_period_s: float = TRUTH_PERIOD_S,
        queue_items: int = QUEUE_ITEMS,
        encoder: CdrEncoder | None = None,
    ) -> None:
        self._cfg = cfg
        self._sinks = tuple(sinks)
        self._truth = truth
        self._channel_name = channel_name
        self._diagnostics_period_s = diagnostics_period_s
        self._truth_period_s = truth_period_s
        self._encoder = encoder or CdrEncoder()
        self._queue: queue.Queue[object] = queue.Queue(maxsize=queue_items)
        self._odometry: OdometryFeed | None = None
        self._health: Callable[[], HealthSnapshot] | None = None
        self._limits = m.DiagnosticLimits(
            cfg.health.status_timeout_s, cfg.health.feedback_timeout_s
        )
        self._angles = _WheelAngles(cfg)
        self._last_odometry: OdometrySnapshot | None = None
        self._next_diagnostics_s = -float("inf")
        self._next_truth_s = -float("inf")
        #: Messages written, by topic.
        self.written: dict[str, int] = {}
        self.dropped = 0
        self.write_errors = 0
        self._closed = False
        self._thread = threading.Thread(target=self._write, name="mecanum-telemetry", daemon=True)
        self._thread.start()

    def attach(self, odometry: OdometryFeed, health: Callable[[], HealthSnapshot]) -> None:
        """The drive it records (the recorder exists before the drive is wired on it)."""
        self._odometry = odometry
        self._health = health

    # -- the hooks (any thread; never block) ------------------------------------------------------

    def __call__(self, msg: can.Message) -> None:
        """The ``on_frame`` hook."""
        self._put(("frame", msg, time.time()))

    def observe(self, now_s: float, result: CycleResult, snap: RxSnapshot) -> None:
        """The cycle observer (the loop thread)."""
        odometry = self._odometry.snapshot() if self._odometry is not None else None
        self._put(("cycle", now_s, result, snap, odometry))

    def _put(self, item: tuple[Any, ...]) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1  # read only for reporting

    # -- the writer thread ------------------------------------------------------------------------

    def _write(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            assert isinstance(item, tuple)
            try:
                if item[0] == "frame":
                    self._frame(item[1], item[2])
                else:
                    self._cycle(wall_clock_map(), *item[1:])
            except Exception:  # a bug here must not kill the thread and fill the queue
                self.write_errors += 1
                if self.write_errors == 1:
                    log.exception("telemetry: a message could not be written (further counted)")

    def _emit(self, channel: m.Channel, message: Mapping[str, Any], stamp_ns: int) -> None:
        data = self._encoder.encode(channel.type_name, message)
        for sink in self._sinks:
            try:
                sink.write(channel, data, stamp_ns)
            except Exception as exc:  # a full disk must not stop the live view, nor the daemon
                self.write_errors += 1
                if self.write_errors == 1:
                    log.error("telemetry: %s failed: %s (further errors counted)", sink.name, exc)
        self.written[channel.topic] = self.written.get(channel.topic, 0) + 1

    def _frame(self, msg: can.Message, handed_over_s: float) -> None:
        # A frame CanDriveHardware sent is one it built itself: no timestamp, no channel.
        received = msg.is_rx and msg.timestamp != 0.0
        stamp_ns = seconds_to_ns(msg.timestamp if received else handed_over_s)
        message = m.can_frame_message(
            stamp_ns,
            str(msg.channel or self._channel_name),
            arbitration_id=msg.arbitration_id,
            data=bytes(msg.data),
            dlc=msg.dlc,
            is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame,
            is_error_frame=msg.is_error_frame,
        )
        self._emit(m.FROM_CAN_BUS if received else m.TO_CAN_BUS, message, stamp_ns)

    def _cycle(
        self,
        clock: StampMap,
        now_s: float,
        result: CycleResult,
        snap: RxSnapshot,
        odometry: OdometrySnapshot | None,
    ) -> None:
        frame_id = self._cfg.odometry.child_frame_id
        if odometry is not None and odometry is not self._last_odometry and odometry.initialized:
            self._last_odometry = odometry
            odom = m.odometry_message(odometry_to_dict(odometry), clock.to_ns(odometry.stamp_s))
            if odom is not None:
                stamp_ns = m.stamp_ns_of(odom["header"]["stamp"])
                self._emit(m.ODOM, odom, stamp_ns)
                self._emit(m.TF, m.transform_message(odom), stamp_ns)
        newest_s = self._angles.update(snap)
        if newest_s is not None:
            stamp_ns = clock.to_ns(newest_s)
            positions, speeds = self._angles.state()
            self._emit(
                m.JOINT_STATES,
                m.joint_state_message(stamp_ns, m.WHEEL_JOINT_NAMES, positions, speeds),
                stamp_ns,
            )
        cycle_ns = clock.to_ns(now_s)
        self._emit(
            m.CMD_VEL, m.twist_stamped_message(cycle_ns, frame_id, _twist(result.target)), cycle_ns
        )
        self._emit(
            m.CMD_VEL_OUT,
            m.twist_stamped_message(cycle_ns, frame_id, _twist(result.commanded)),
            cycle_ns,
        )
        if self._health is not None and now_s >= self._next_diagnostics_s:
            self._next_diagnostics_s = now_s + self._diagnostics_period_s
            health = self._health()
            data = _with_board_status(health.to_dict(), snap)
            statuses = m.drive_statuses(data, self._cfg.robot_name, self._limits)
            stamp_ns = clock.to_ns(health.stamp_s)
            self._emit(m.DIAGNOSTICS, m.diagnostic_array_message(stamp_ns, statuses), stamp_ns)
        if self._truth is not None and now_s >= self._next_truth_s:
            self._next_truth_s = now_s + self._truth_period_s
            sample = self._truth()
            truth = m.odometry_message(
                {
                    "pose": _pose(sample.pose),
                    "twist": _twist(sample.twist),
                    "frame_id": self._cfg.odometry.frame_id,
                    "child_frame_id": frame_id,
                },
                clock.to_ns(sample.time_s),
            )
            if truth is not None:
                self._emit(m.GROUND_TRUTH, truth, m.stamp_ns_of(truth["header"]["stamp"]))

    def close(self) -> None:
        """Write what is queued, then close the sinks.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join(timeout=10.0)
        for sink in self._sinks:
            try:
                sink.close()
            except Exception as exc:
                log.error("closing the %s sink failed: %s", sink.name, exc)
        log.info(
            "telemetry: %d messages written (%s), %d dropped, %d write errors",
            sum(self.written.values()),
            ", ".join(f"{t} {n}" for t, n in sorted(self.written.items())) or "none",
            self.dropped,
            self.write_errors,
        )


def _twist(twist: Twist) -> dict[str, float]:
    return {"vx": twist.vx, "vy": twist.vy, "wz": twist.wz}


def _pose(pose: Pose2D) -> dict[str, float]:
    return {"x": pose.x, "y": pose.y, "theta": pose.theta}


#: WheelStatus signals shown in a board's diagnostics.
_STATUS_SIGNALS = ("bus_voltage_v", "motor_current_a", "temperature_c", "firmware_major")


def _with_board_status(health: dict[str, Any], snap: RxSnapshot) -> dict[str, Any]:
    """The health payload with each board's latest WheelStatus signals added (where the health
    does not carry them already)."""
    for board in health.get("boards") or []:
        sample = snap.status.get(Wheel(board.get("wheel")))
        if sample is None:
            continue
        for key in _STATUS_SIGNALS:
            board.setdefault(key, getattr(sample.status, key, None))
    return health


class _WheelAngles:
    """Each wheel's angle, unwrapped from its encoder counts (wheel sign), and its speed."""

    def __init__(self, cfg: RobotConfig) -> None:
        wheels = cfg.wheels
        self._direction = {w: float(wheels[w].direction) for w in WHEEL_ORDER}
        self._rad_per_count = {w: 1.0 / wheels[w].counts_per_wheel_rad for w in WHEEL_ORDER}
        self._stamp: dict[Wheel, float] = {}
        self._counts: dict[Wheel, int] = {}
        self._angle_rad = dict.fromkeys(WHEEL_ORDER, 0.0)
        self._speed_radps = dict.fromkeys(WHEEL_ORDER, 0.0)

    def update(self, snap: RxSnapshot) -> float | None:
        """Take the new samples; the newest one's sample time, or None when none is new."""
        newest: float | None = None
        for wheel in WHEEL_ORDER:
            fb = snap.feedback.get(wheel)
            if fb is None or self._stamp.get(wheel) == fb.stamp_s:
                continue
            self._stamp[wheel] = fb.stamp_s
            previous = self._counts.get(wheel)
            # The first sample gives the angle since the board's power-up; later ones move it
            # by the wrapped difference (int32 counts wrap after about 65 h at 1 rad/s).
            delta = (
                fb.position_counts
                if previous is None
                else position_delta_counts(fb.position_counts, previous)
            )
            self._counts[wheel] = fb.position_counts
            direction = self._direction[wheel]
            self._angle_rad[wheel] += direction * delta * self._rad_per_count[wheel]
            self._speed_radps[wheel] = direction * fb.velocity_radps
            newest = fb.sample_s if newest is None else max(newest, fb.sample_s)
        return newest

    def state(self) -> tuple[list[float], list[float]]:
        """Angles (rad) and speeds (rad/s) in :data:`WHEEL_ORDER`."""
        return (
            [self._angle_rad[w] for w in WHEEL_ORDER],
            [self._speed_radps[w] for w in WHEEL_ORDER],
        )
