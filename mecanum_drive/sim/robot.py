"""The simulated robot: four wheel boards with their motors, the ground truth, fault injection.

Pure and deterministic: time is the explicit ``now_s`` of :meth:`SimulatedRobot.step` and
:meth:`SimulatedRobot.receive` (non-decreasing, any origin; the first call powers the boards up).
The same seed and the same calls give the same frames, bit for bit.

Ground truth (docs/sim.md, "Ground truth" and "Traction"): over each interval (at most
``sim.truth_step_s``, default 1 ms, and split at every event) each wheel's mean rolling speed, in
the "positive rolls forward" sign (``wheel = direction * board``), goes through the traction map
of :mod:`mecanum_drive.sim.traction`: the gripping wheels set the body twist (the least-squares
forward kinematics of the configured geometry, nominal radius times ``radius_scale``, when all four
grip), a slipping wheel (``Slip``) only what they leave open, and no wheel at all leaves the body
coasting.  The lateral velocity is then ``1 - sim.lateral_skid`` of that (the rollers skid
sideways), and :func:`mecanum_drive.core.se2.integrate` moves the pose exactly on the arc of the
twist.  A slipping wheel's encoder turns with its motor, whatever the ground does.  When the wheel
speeds keep their ratios within an interval (the four motors respond alike) this is exact,
whatever the step size.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_proto.codec import Codec, default_codec
from firmware_proto.messages import BoardState, FaultFlags, wrap_position_counts
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.kinematics import MecanumKinematics
from mecanum_drive.core.se2 import Pose2D, Twist, integrate
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.plain_data import to_plain
from mecanum_drive.sim.board import WheelBoard
from mecanum_drive.sim.faults import (
    AddLatency,
    CorruptFrames,
    Fault,
    FaultRecord,
    FreezeEncoder,
    LatchFault,
    Reboot,
    SilenceFrames,
    Slip,
)
from mecanum_drive.sim.firmware import Frame
from mecanum_drive.sim.imu import ImuSensor
from mecanum_drive.sim.motor import Motor, MotorParams
from mecanum_drive.sim.scenario import Scenario, ScenarioEvent
from mecanum_drive.sim.traction import traction_map

log = logging.getLogger(__name__)

#: Firmware release the simulated boards report (the major is the DBC's ProtocolVersion).
SIM_FIRMWARE_MINOR = 0


@dataclass(frozen=True, slots=True)
class WheelTruth:
    """What one wheel and its board really do (wheel sign: positive rolls forward).

    :param speed_radps: rolling speed of the wheel, rad/s (what its encoder follows).
    :param ground_speed_radps: the speed the ground moves under it, as the rolling speed that
        would follow it (inverse kinematics of the true twist), rad/s; the difference to
        ``speed_radps`` is the contact's slip.
    :param target_radps: the speed the board drives towards, rad/s.
    :param angle_rad: true wheel angle since power-up, rad.
    :param encoder_counts: what the board's encoder reads (board sign, int32 as on the wire).
    """

    wheel: Wheel
    node_id: int
    state: BoardState
    faults: FaultFlags
    speed_radps: float
    ground_speed_radps: float
    target_radps: float
    angle_rad: float
    encoder_counts: int
    #: The contact's traction (1 grips, below 1 slips; ``Slip.ground_fraction``).
    ground_fraction: float
    encoder_frozen: bool
    down: bool

    def as_dict(self) -> dict[str, Any]:
        """Plain data (for JSON): the fields but ``wheel`` (the key it is filed under), the
        state by name, the faults as a list of names."""
        data: dict[str, Any] = to_plain(self)
        del data["wheel"]
        return data


@dataclass(frozen=True, slots=True)
class TruthSample:
    """The true state of the robot at ``time_s`` (the robot's clock: monotonic seconds when run
    by :class:`~mecanum_drive.sim.runner.SimRunner`).

    :param pose: pose of ``base_link`` in ``odom`` (the start pose is the origin), m and rad.
    :param twist: instantaneous body twist over the ground, m/s and rad/s.
    :param distance_m: path length travelled over the ground, m.
    """

    time_s: float
    pose: Pose2D
    twist: Twist
    wheels: tuple[WheelTruth, ...]
    distance_m: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        """Plain data (one line of the truth log): ``time_s`` as ``t``, the wheels keyed by
        name."""
        data: dict[str, Any] = to_plain(
            {
                "t": self.time_s,
                "pose": self.pose,
                "twist": self.twist,
                "distance_m": self.distance_m,
                "wheels": {w.wheel: w.as_dict() for w in self.wheels},
            }
        )
        return data


class SimulatedRobot:
    """Four simulated wheel boards on one bus, with the robot's true motion.

    Frames go in with :meth:`receive` (every board sees every frame and keeps what is addressed to
    it) and come out of :meth:`step`.  Faults go in with :meth:`inject`, :meth:`schedule` or
    :meth:`load_scenario`; every one applied (and every end of one) is logged and appended to
    :attr:`fault_log`.

    :param cfg: the robot configuration (``wheels``, ``geometry``, ``firmware``, ``sim``).
    :param codec: the firmware_proto codec (default: :func:`firmware_proto.codec.default_codec`).
    :param seed: seed of every random draw (default: ``sim.seed``).
    """

    def __init__(
        self, cfg: RobotConfig, *, codec: Codec | None = None, seed: int | None = None
    ) -> None:
        self.cfg = cfg
        self.codec = codec or default_codec()
        geo = cfg.geometry
        self.kinematics = MecanumKinematics.standard(
            geo.wheel_radius_m,
            geo.half_wheelbase_m,
            geo.half_track_m,
            radius_scales={w: c.radius_scale for w, c in cfg.wheels.items()},
        )
        # Children by index: adding a stream at the end leaves the others unchanged.
        seeds = np.random.SeedSequence(cfg.sim.seed if seed is None else seed).spawn(
            2 * len(WHEEL_ORDER) + 1
        )
        self._boards: dict[Wheel, WheelBoard] = {}
        self._direction = np.array([cfg.wheels[w].direction for w in WHEEL_ORDER], dtype=float)
        for i, (wheel, wcfg) in enumerate(cfg.wheels.items()):
            motor = Motor(
                MotorParams.from_config(cfg.sim, wcfg), np.random.default_rng(seeds[2 * i])
            )
            self._boards[wheel] = WheelBoard(
                wcfg.node_id,
                motor,
                cfg.firmware,
                self.codec,
                np.random.default_rng(seeds[2 * i + 1]),
                feedback_jitter_s=min(
                    cfg.sim.feedback_jitter_s, 0.5 * cfg.firmware.feedback_period_s
                ),
                max_speed_radps=cfg.sim.max_wheel_speed_radps,
                firmware_version=(self.codec.protocol_version, SIM_FIRMWARE_MINOR),
            )
        self._board_list = [self._boards[w] for w in WHEEL_ORDER]
        self._imu: ImuSensor | None = None
        if cfg.firmware.imu_period_s is not None:
            self._imu = ImuSensor(
                cfg.firmware.imu_period_s,
                self.codec,
                np.random.default_rng(seeds[2 * len(WHEEL_ORDER)]),
                noise_radps=cfg.sim.imu_noise_radps,
                bias_radps=cfg.sim.imu_bias_radps,
            )
        self._slips: dict[Wheel, list[tuple[object, float, float]]] = {w: [] for w in WHEEL_ORDER}
        self._fraction = np.ones(len(WHEEL_ORDER))
        self._direction_gain = [float(d) for d in self._direction]
        self._truth_step_s = cfg.sim.truth_step_s
        # (A hair of tolerance: k steps must not split into one step + 1e-19 s.)
        self._chunk_max_s = self._truth_step_s * (1.0 + 1e-6)
        #: What the rollers keep of the lateral velocity (docs/sim.md, "Lateral skid").
        self._lateral_keep = 1.0 - cfg.sim.lateral_skid
        #: The chassis as a uniform rectangle over the wheel contacts: rho^2 = (lx^2 + ly^2) / 3,
        #: only used where the body coasts.
        self._gyration_radius_m = math.sqrt((geo.half_wheelbase_m**2 + geo.half_track_m**2) / 3.0)
        self._twist = Twist(0.0, 0.0, 0.0)
        self._rolling_rows: list[list[float]] = []
        self._coast_rows: list[list[float]] | None = None
        self._update_traction()
        self._pose = Pose2D.origin()
        self._distance_m = 0.0
        self._now_s: float | None = None
        self._start_s = math.nan
        self._pending_events: list[ScenarioEvent] = []
        self._outbox: list[Frame] = []
        self._events: list[tuple[float, int, Callable[[float], None]]] = []
        self._seq = itertools.count()
        #: Every fault applied or ended, in time order.
        self.fault_log: list[FaultRecord] = []
        #: Frames dropped by ``step(coalesce=True)`` because a newer one with the same id
        #: went out in the same call.
        self.superseded_frames = 0

    # ----------------------------------------------------------------------------------------
    # Time and frames
    # ----------------------------------------------------------------------------------------

    @property
    def started(self) -> bool:
        """True once the boards are powered up (at the first step or receive)."""
        return self._now_s is not None

    @property
    def start_s(self) -> float:
        """When the boards were powered up, s (NaN before)."""
        return self._start_s

    @property
    def now_s(self) -> float:
        """The robot's time, s (the last time stepped to)."""
        if self._now_s is None:
            raise RuntimeError("the simulated robot has not started (step or receive first)")
        return self._now_s

    def start(self, now_s: float) -> None:
        """Power the boards up at ``now_s`` (done by the first step or receive otherwise)."""
        if self._now_s is not None:
            raise RuntimeError("the simulated robot has already started")
        self._now_s = now_s
        self._start_s = now_s
        for board in self._board_list:
            board.power_up(now_s)
        if self._imu is not None:
            self._imu.power_up(now_s)
        for event in self._pending_events:
            self.schedule(event.fault, now_s + event.at_s)
        self._pending_events.clear()

    def advance(self, now_s: float) -> None:
        """Integrate to ``now_s`` without collecting frames (the next :meth:`step` returns those
        that fell due meanwhile): for reading :meth:`truth` at a given time."""
        self._advance(now_s)

    def step(self, now_s: float, *, coalesce: bool = False) -> list[Frame]:
        """Advance to ``now_s`` and return the frames the boards send by then, in time order.

        :param coalesce: keep only the newest frame of each id (the others are counted in
            :attr:`superseded_frames`): what a real-time caller that fell behind wants, since a
            board never sends a burst of stale feedback.  Off (the default), every frame.
        """
        self._advance(now_s)
        out, self._outbox = self._outbox, []
        if coalesce and len(out) > 1:
            newest = {frame.arbitration_id: i for i, frame in enumerate(out)}
            kept = [frame for i, frame in enumerate(out) if newest[frame.arbitration_id] == i]
            self.superseded_frames += len(out) - len(kept)
            out = kept
        return out

    def receive(self, now_s: float, arbitration_id: int, data: bytes) -> None:
        """A frame on the bus at ``now_s``, for whichever board it addresses."""
        self._advance(now_s)
        for board in self._board_list:
            board.receive(now_s, arbitration_id, data)

    def next_event_s(self) -> float:
        """The earliest time at which a board or the fault timeline has something to do, or a
        frame is due for sending, s.  Frames that fell due while :meth:`receive` or
        :meth:`advance` caught the boards up wait for the next :meth:`step`: they are due now
        (``now_s``), so a caller that steps only when this time has come sends them at once."""
        if self._outbox:
            assert self._now_s is not None
            return self._now_s
        return self._next_timer_s()

    def _next_timer_s(self) -> float:
        """The earliest time at which a board or the fault timeline has something to do, s."""
        soonest = min(board.next_event_s() for board in self._board_list)
        if self._imu is not None:
            soonest = min(soonest, self._imu.next_event_s())
        if self._events:
            soonest = min(soonest, self._events[0][0])
        return soonest

    # ----------------------------------------------------------------------------------------
    # Observation
    # ----------------------------------------------------------------------------------------

    def board(self, wheel: Wheel) -> WheelBoard:
        """The board of one wheel (for inspection; drive it through frames)."""
        return self._boards[wheel]

    @property
    def pose(self) -> Pose2D:
        return self._pose

    def rolling_speeds(self) -> np.ndarray[tuple[int], np.dtype[np.float64]]:
        """Instantaneous rolling speeds of the wheels, rad/s, in WHEEL_ORDER (wheel sign)."""
        result: np.ndarray[tuple[int], np.dtype[np.float64]] = (
            np.array([b.motor.velocity_radps for b in self._board_list]) * self._direction
        )
        return result

    def body_twist(self) -> Twist:
        """The instantaneous body twist over the ground (the traction map of the rolling speeds
        now; the last interval's twist where the body coasts), m/s and rad/s."""
        return self._twist_of(self.rolling_speeds().tolist())

    def ground_speeds(self) -> np.ndarray[tuple[int], np.dtype[np.float64]]:
        """Instantaneous speed of the ground under each wheel as the rolling speed that would
        follow it (inverse kinematics of the true twist), rad/s, in WHEEL_ORDER (wheel sign)."""
        twist = self.body_twist()
        result: np.ndarray[tuple[int], np.dtype[np.float64]] = self.kinematics.inverse_array(
            twist.vx, twist.vy, twist.wz
        )
        return result

    def truth(self) -> TruthSample:
        """The true pose, twist and wheel states now."""
        twist = self.body_twist()
        vx, vy, wz = twist.vx, twist.vy, twist.wz
        ground = self.kinematics.inverse_array(vx, vy, wz)
        wheels = []
        for i, wheel in enumerate(WHEEL_ORDER):
            board = self._board_list[i]
            sign = float(self._direction[i])
            wheels.append(
                WheelTruth(
                    wheel=wheel,
                    node_id=board.node_id,
                    state=board.state,
                    faults=board.faults,
                    speed_radps=sign * board.motor.velocity_radps,
                    ground_speed_radps=float(ground[i]),
                    target_radps=sign * board.target_radps,
                    angle_rad=sign * board.motor.angle_rad,
                    encoder_counts=wrap_position_counts(board.motor.encoder_counts()),
                    ground_fraction=float(self._fraction[i]),
                    encoder_frozen=board.motor.encoder_frozen,
                    down=board.is_down,
                )
            )
        return TruthSample(
            time_s=self._now_s if self._now_s is not None else math.nan,
            pose=self._pose,
            twist=Twist(float(vx), float(vy), float(wz)),
            wheels=tuple(wheels),
            distance_m=self._distance_m,
        )

    # ----------------------------------------------------------------------------------------
    # Fault injection
    # ----------------------------------------------------------------------------------------

    def inject(self, fault: Fault) -> None:
        """Apply a fault now (at the robot's present time)."""
        self._apply(fault, self.now_s)

    def schedule(self, fault: Fault, at_s: float) -> None:
        """Apply a fault at time ``at_s`` (the robot's clock; now if already past)."""
        self._push(at_s, lambda t: self._apply(fault, t))

    def load_scenario(self, scenario: Scenario, start_s: float | None = None) -> None:
        """Schedule every event of a scenario ``at_s`` after ``start_s`` (default: the robot's
        start time; before the start, the time the first step or receive will define)."""
        if start_s is None and self._now_s is None:
            self._pending_events.extend(scenario.events)
            return
        base = self._start_s if start_s is None else start_s
        for event in scenario.events:
            self.schedule(event.fault, base + event.at_s)

    # ----------------------------------------------------------------------------------------
    # Internals
    # ----------------------------------------------------------------------------------------

    def _push(self, at_s: float, action: Callable[[float], None]) -> None:
        heapq.heappush(self._events, (at_s, next(self._seq), action))

    def _advance(self, now_s: float) -> None:
        if self._now_s is None:
            self.start(now_s)
        assert self._now_s is not None
        if now_s < self._now_s:
            raise ValueError(f"time went back from {self._now_s} to {now_s}")
        while True:
            self._run_due_events()
            soonest = self._next_timer_s()
            if soonest <= self._now_s:
                self._move_to(self._now_s)  # service what is due at this very instant
                soonest = self._next_timer_s()
            if self._now_s >= now_s:
                return
            if soonest <= self._now_s:  # (never expected: a timer that does not move on)
                soonest = self._now_s + self._truth_step_s
            if all(board.is_steady() for board in self._board_list):
                # Every wheel at a constant speed until the next event anywhere: one interval,
                # exact however long (a wheel stays steady until an event changes its target).
                t_next = min(now_s, soonest)
            else:
                t_next = (
                    now_s
                    if now_s - self._now_s <= self._chunk_max_s
                    else self._now_s + self._truth_step_s
                )
                t_next = min(t_next, soonest)
            self._move_to(t_next)

    def _run_due_events(self) -> None:
        assert self._now_s is not None
        if not self._events or self._events[0][0] > self._now_s:
            return
        while self._events and self._events[0][0] <= self._now_s:
            _, _, action = heapq.heappop(self._events)
            action(self._now_s)
        # What a fault made due at once (a reboot's first frames) leaves now, not a step later.
        for board in self._board_list:
            self._outbox.extend(board.step(self._now_s))

    def _move_to(self, t_s: float) -> None:
        """Every board to ``t_s``; the ground truth over the interval."""
        assert self._now_s is not None
        dt = t_s - self._now_s
        before = [b.motor.angle_rad for b in self._board_list]
        for board in self._board_list:
            self._outbox.extend(board.step(t_s))
        if dt > 0.0:
            # Mean ground speed of each wheel over the interval, then T+ (plain floats: numpy
            # costs more than it saves on a 3 x 4 product, at 1 kHz).
            rolling = [
                (b.motor.angle_rad - a) * k / dt
                for b, a, k in zip(self._board_list, before, self._direction_gain, strict=True)
            ]
            twist = self._twist_of(rolling)
            self._twist = twist
            self._pose = integrate(self._pose, twist, dt)
            self._distance_m += math.hypot(twist.vx, twist.vy) * dt
        self._now_s = t_s
        if self._imu is not None and self._imu.next_event_s() <= t_s:
            # The gyro measures the instantaneous yaw rate over the ground.
            wz = self.body_twist().wz
            self._outbox.append(Frame(*self._imu.sample(wz)))

    def _twist_of(self, rolling: list[float]) -> Twist:
        """The body twist of the wheels' rolling speeds (wheel sign, rad/s) through the traction
        map; the previous interval's twist carries over in the directions no wheel sets."""
        # (Plain floats: numpy costs more than it saves on a 3 x 4 product, at 1 kHz.)
        vx, vy, wz = (
            sum(a * w for a, w in zip(row, rolling, strict=True)) for row in self._rolling_rows
        )
        if self._coast_rows is not None:
            last = (self._twist.vx, self._twist.vy, self._twist.wz)
            cx, cy, cz = (
                sum(b * v for b, v in zip(row, last, strict=True)) for row in self._coast_rows
            )
            vx, vy, wz = vx + cx, vy + cy, wz + cz
        return Twist(vx, vy, wz)

    def _record(self, time_s: float, event: str, fault: Fault) -> None:
        record = FaultRecord(time_s, "start" if event == "start" else "end", fault)
        self.fault_log.append(record)
        log.info("sim fault: %s", record.describe(self._start_s))

    def _apply(self, fault: Fault, now_s: float) -> None:
        board = self._boards[fault.wheel]
        self._record(now_s, "start", fault)
        token = object()
        end: Callable[[], None] | None = None
        if isinstance(fault, SilenceFrames):
            board.link.silence(token, fault.frames)
            end = lambda: board.link.unsilence(token)  # noqa: E731
        elif isinstance(fault, LatchFault):
            flag = FaultFlags[fault.flag.upper()]
            if fault.duration_s is None:
                board.latch_fault(flag)
            else:
                board.add_fault_cause(flag)
                end = lambda: board.remove_fault_cause(flag)  # noqa: E731
        elif isinstance(fault, FreezeEncoder):
            board.hardware.freeze_encoder()
            end = board.hardware.unfreeze_encoder
        elif isinstance(fault, Slip):
            self._slips[fault.wheel].append((token, fault.ground_fraction, fault.spin))
            self._update_fraction(fault.wheel)
            end = lambda: self._unslip(fault.wheel, token)  # noqa: E731
        elif isinstance(fault, CorruptFrames):
            ended = [False]

            def exhausted(t_s: float) -> None:
                ended[0] = True
                self._record(t_s, "end", fault)

            board.link.corrupt(token, fault.corruption, fault.frames, fault.count, exhausted)

            def end_corruption() -> None:
                if not ended[0]:
                    board.link.uncorrupt(token)
                    ended[0] = True
                    self._record(self.now_s, "end", fault)

            if fault.duration_s is not None:
                self._push(now_s + fault.duration_s, lambda _t: end_corruption())
            return
        elif isinstance(fault, AddLatency):
            rx = fault.direction in ("rx", "both")
            tx = fault.direction in ("tx", "both")
            board.link.add_latency(token, fault.latency_s, rx=rx, tx=tx)
            end = lambda: board.link.remove_latency(token)  # noqa: E731
        elif isinstance(fault, Reboot):
            board.reboot(fault.downtime_s)
            return
        duration = getattr(fault, "duration_s", None)
        if end is not None and duration is not None:
            finish = end

            def end_fault(t_s: float) -> None:
                finish()
                self._record(t_s, "end", fault)

            self._push(now_s + duration, end_fault)

    def _unslip(self, wheel: Wheel, token: object) -> None:
        self._slips[wheel] = [s for s in self._slips[wheel] if s[0] is not token]
        self._update_fraction(wheel)

    def _update_fraction(self, wheel: Wheel) -> None:
        # Overlapping slips: the worst one wins (least traction, most spin).
        fraction = min((f for _, f, _ in self._slips[wheel]), default=1.0)
        self._fraction[WHEEL_ORDER.index(wheel)] = fraction
        self._boards[wheel].motor.set_spin(max((s for _, _, s in self._slips[wheel]), default=0.0))
        self._update_traction()

    def _update_traction(self) -> None:
        """The rows of the traction map for the present tractions (docs/sim.md, "Traction"),
        the lateral skid folded into the vy row (the coasting part has had it already)."""
        if np.all(self._fraction == 1.0):
            # All four grip: the plain least-squares forward kinematics, as before slip existed.
            rolling = np.array(self.kinematics.forward_matrix, dtype=float)
            coast = None
        else:
            tmap = traction_map(
                self.kinematics.inverse_jacobian, self._fraction, self._gyration_radius_m
            )
            rolling = tmap.rolling_gain.copy()
            coast = tmap.coast_gain if tmap.coasts else None
        if self._lateral_keep != 1.0:
            rolling[1] *= self._lateral_keep
        self._rolling_rows = [[float(x) for x in row] for row in rolling]
        self._coast_rows = None if coast is None else [[float(x) for x in r] for r in coast]
