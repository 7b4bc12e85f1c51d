"""The calibration sequence on a wired drive: plan the legs, drive each one, record the wheels;
and the truth sources that need no simulator (the user's measurement, the IMU).

The thin shell around :mod:`mecanum_drive.core.calibration`: it arms the drive only once the
plan is checked, drives each leg with a constant twist for its planned time, waits for the
wheels to stand still, and records each wheel's rotation over the leg from the boards' encoder
positions; a :class:`TruthSource` says where the robot really went (the simulator's truth, the
user's measurement, an IMU).  Any error, a drive that leaves ACTIVE, or a stop request ends the
sequence: zero twist and DISARM (the caller's :meth:`~mecanum_drive.runtime.drive.Drive.stop`
then closes the port).  docs/calibration.md.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import IO, Any, Protocol

from firmware_proto.messages import FeedbackFlags
from mecanum_drive.bus.port import DriveHardware
from mecanum_drive.command.drive_state import DriveState, Request
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.calibration import CalibrationError, Geometry, Leg, LegMotion
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.odometry.encoders import wrap_counts_delta
from mecanum_drive.runtime.drive import Drive

#: The legs of the full sequence, in the order driven: (name, unit twist direction).
SEQUENCE: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("forward", (1.0, 0.0, 0.0)),
    ("back", (-1.0, 0.0, 0.0)),
    ("strafe_left", (0.0, 1.0, 0.0)),
    ("strafe_right", (0.0, -1.0, 0.0)),
    ("rotate_ccw", (0.0, 0.0, 1.0)),
    ("rotate_cw", (0.0, 0.0, -1.0)),
)
LEG_NAMES = tuple(name for name, _ in SEQUENCE)
ROTATION_LEGS = ("rotate_ccw", "rotate_cw")
#: Wheels slower than this count as standing still, rad/s.
_STILL_RADPS = 0.02
#: ... for this long.
_STILL_FOR_S = 0.2
#: How often the sequence re-sends its twist and polls the truth, s.
_POLL_S = 0.01


@dataclass(frozen=True, slots=True)
class LegPlan:
    """One leg as planned: the twist commanded for ``duration_s``.

    :param nominal: the leg's nominal length, m (translation) or rad (rotation).
    """

    name: str
    twist: Twist
    duration_s: float
    nominal: float

    @property
    def is_rotation(self) -> bool:
        return self.twist.vx == 0.0 and self.twist.vy == 0.0


def _ramp_time_s(speed: float, accel: float | None, decel: float | None) -> float:
    """The time a step to ``speed`` and back loses to the limiter's ramps: it lags by
    ``v / (2 a)`` when starting and gains ``v / (2 d)`` when stopping (jerk is not counted:
    the truth is measured anyway, the plan only aims at the nominal length)."""
    lag = speed / (2.0 * accel) if accel else 0.0
    gain = speed / (2.0 * decel) if decel else 0.0
    return lag - gain


def plan_sequence(
    cfg: RobotConfig,
    *,
    distance_m: float,
    speed_mps: float,
    angle_rad: float,
    angular_speed_radps: float,
    legs: Sequence[str] = LEG_NAMES,
) -> list[LegPlan]:
    """The legs to drive, checked against the configured limits.

    :raises CalibrationError: a speed above the configured velocity limit of its axis, a
        non-positive value, or an unknown leg (each names the option).
    """
    checks = (
        ("--distance", distance_m, None),
        (
            "--speed",
            speed_mps,
            min(_limit(cfg.limits.vx.velocity_mps), _limit(cfg.limits.vy.velocity_mps)),
        ),
        ("--angle", angle_rad, None),
        ("--angular-speed", angular_speed_radps, _limit(cfg.limits.wz.velocity_radps)),
    )
    for option, value, limit in checks:
        if not (math.isfinite(value) and value > 0.0):
            raise CalibrationError(f"{option}: got {value!r}, expected a number > 0")
        if limit is not None and value > limit:
            raise CalibrationError(
                f"{option}: got {value:g}, above the configured velocity limit {limit:g} "
                "(limits.*.velocity_*)"
            )
    unit = dict(SEQUENCE)
    out = []
    for name in legs:
        if name not in unit:
            raise CalibrationError(f"unknown leg {name!r}; expected one of {', '.join(LEG_NAMES)}")
        ux, uy, uw = unit[name]
        if uw:
            lim = cfg.limits.wz
            ramp = _ramp_time_s(
                angular_speed_radps, lim.acceleration_radps2, lim.deceleration_radps2
            )
            duration = angle_rad / angular_speed_radps + ramp
            twist = Twist(0.0, 0.0, uw * angular_speed_radps)
            nominal = angle_rad
        else:
            lin = cfg.limits.vx if ux else cfg.limits.vy
            ramp = _ramp_time_s(speed_mps, lin.acceleration_mps2, lin.deceleration_mps2)
            duration = distance_m / speed_mps + ramp
            twist = Twist(ux * speed_mps, uy * speed_mps, 0.0)
            nominal = distance_m
        out.append(LegPlan(name, twist, max(duration, _POLL_S), nominal))
    return out


def _limit(value: float | None) -> float:
    return math.inf if value is None else value


class TruthSource(Protocol):
    """Where the robot really went over each leg."""

    #: True when it asks a person (the drive is disarmed while it waits).
    asks_user: bool

    def begin(self, leg: LegPlan) -> None:
        """The robot stands still at the leg's start (before the drive arms for it)."""
        ...

    def poll(self) -> None:
        """Called every few milliseconds while the leg runs."""
        ...

    def end(self, leg: LegPlan) -> LegMotion:
        """The robot stands still at the leg's end: its true displacement over the leg.

        :raises CalibrationError: the truth is unusable (a fault during the leg, no answer).
        """
        ...


class CalibrationRun:
    """Drives planned legs on a started drive and records them.

    :param drive: a wired, started drive (its loop runs).
    :param truth: the truth source.
    :param progress: one line per event (stderr in the command).
    :param stop_requested: polled; True ends the sequence (a signal arrived).
    :param clock: monotonic seconds; :param sleep: seconds -> None.
    """

    def __init__(
        self,
        drive: Drive[Any],
        truth: TruthSource,
        *,
        progress: Callable[[str], None] = lambda _line: None,
        stop_requested: Callable[[], bool] = lambda: False,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        settle_timeout_s: float = 5.0,
    ) -> None:
        self._drive = drive
        self._cfg = drive.loop.config
        self._truth = truth
        self._progress = progress
        self._stop_requested = stop_requested
        self._clock = clock
        self._sleep = sleep
        self._settle_timeout_s = settle_timeout_s

    def run(self, plans: Sequence[LegPlan]) -> list[Leg]:
        """Drive every leg; zero twist and DISARM at the end and on any error.

        :raises CalibrationError: the drive would not arm, left ACTIVE during a leg (the health's
            reason is named), the wheels did not stop, or the truth source refused a leg.
        :raises KeyboardInterrupt: Ctrl-C (after the zero twist and DISARM).
        """
        legs: list[Leg] = []
        try:
            for index, plan in enumerate(plans, 1):
                # Before arming: a source that asks a person lets them stand clear first.
                self._truth.begin(plan)
                self._arm()
                self._settle(plan.name)
                start = self._encoder_counts(plan.name)
                self._progress(
                    f"leg {index}/{len(plans)} {plan.name}: vx={plan.twist.vx:g} m/s "
                    f"vy={plan.twist.vy:g} m/s wz={plan.twist.wz:g} rad/s for "
                    f"{plan.duration_s:.2f} s"
                )
                self._drive_leg(plan)
                self._settle(plan.name)
                end = self._encoder_counts(plan.name)
                if self._truth.asks_user:
                    self._disarm()
                motion = self._truth.end(plan)
                rotation = self._rotation(start, end)
                legs.append(Leg(plan.name, rotation, motion))
                self._progress(
                    f"leg {index}/{len(plans)} {plan.name}: done, true dx={_fmt(motion.dx_m)} m "
                    f"dy={_fmt(motion.dy_m)} m dtheta={math.degrees(motion.dtheta_rad):.2f} deg; "
                    "wheels " + " ".join(f"{math.degrees(a):.1f}" for a in rotation) + " deg"
                )
        finally:
            self._zero_and_disarm()
        return legs

    # -- steps ---------------------------------------------------------------------------------

    def _state(self) -> DriveState:
        """The drive's state now (a function: the loop's thread changes it)."""
        return self._drive.loop.state

    def _check_stop(self) -> None:
        if self._stop_requested():
            raise KeyboardInterrupt

    def _arm(self) -> None:
        loop = self._drive.loop
        if self._state() is DriveState.ACTIVE:
            return
        self._wait_boards_disarmed()
        loop.request(Request.ARM)
        deadline = self._clock() + self._cfg.health.arming_timeout_s + 1.0
        while (state := self._state()) is not DriveState.ACTIVE:
            self._check_stop()
            if state is DriveState.FAULT or self._clock() > deadline:
                raise CalibrationError(
                    f"the drive did not arm ({state.value}: {loop.health().reason})"
                )
            self._sleep(_POLL_S)

    def _wait_boards_disarmed(self) -> None:
        """Before arming again: until every board's newest feedback shows the disarm.  ARMING
        takes a board's newest report as its state, so an ARMED report sent before the board
        processed the DISARM would make the drive ACTIVE at once and then FAULT on the board's
        next, disarmed, frame ('not armed (WheelFeedback: ARMED flag clear)': seen on a
        disarm, measure, re-arm at once)."""
        deadline = self._clock() + 1.0
        while self._clock() < deadline:
            feedback = self._drive.hardware.snapshot().feedback
            if not any(int(s.flags) & int(FeedbackFlags.ARMED) for s in feedback.values()):
                return
            self._check_stop()
            self._sleep(_POLL_S)

    def _disarm(self) -> None:
        self._drive.loop.set_twist(Twist.zero())
        self._drive.loop.request(Request.DISARM)

    def _zero_and_disarm(self) -> None:
        loop = self._drive.loop
        # Zero first (a setpoint error here must not keep the disarm from going out).
        try:
            loop.set_twist(Twist.zero())
        finally:
            loop.request(Request.DISARM)

    def _check_active(self, leg: str) -> None:
        loop = self._drive.loop
        if loop.state is not DriveState.ACTIVE:
            raise CalibrationError(
                f"leg {leg!r}: the drive left ACTIVE ({loop.state.value}: "
                f"{loop.health().reason}); the leg is not used"
            )

    def _drive_leg(self, plan: LegPlan) -> None:
        loop = self._drive.loop
        start = self._clock()
        end = start + plan.duration_s
        while (now := self._clock()) < end:
            self._check_stop()
            self._check_active(plan.name)
            loop.set_twist(plan.twist)
            self._truth.poll()
            self._sleep(min(_POLL_S, max(0.0, end - now)))
        loop.set_twist(Twist.zero())

    def _settle(self, leg: str) -> None:
        """Wait until every wheel stands still (the truth polled meanwhile)."""
        deadline = self._clock() + self._settle_timeout_s
        still_since: float | None = None
        while True:
            self._check_stop()
            self._check_active(leg)
            now = self._clock()
            feedback = self._drive.hardware.snapshot().feedback
            moving = len(feedback) < len(WHEEL_ORDER) or any(
                abs(s.velocity_radps) > _STILL_RADPS for s in feedback.values()
            )
            if moving:
                still_since = None
            elif still_since is None:
                still_since = now
            elif now - still_since >= _STILL_FOR_S:
                return
            if now > deadline:
                raise CalibrationError(
                    f"leg {leg!r}: the wheels did not stand still within "
                    f"{self._settle_timeout_s:g} s"
                )
            self._truth.poll()
            self._sleep(_POLL_S)

    def _encoder_counts(self, leg: str) -> list[int]:
        feedback = self._drive.hardware.snapshot().feedback
        missing = [w.value for w in WHEEL_ORDER if w not in feedback]
        if missing:
            raise CalibrationError(f"leg {leg!r}: no feedback from {', '.join(missing)}")
        return [feedback[w].position_counts for w in WHEEL_ORDER]

    def _rotation(
        self, start: Sequence[int], end: Sequence[int]
    ) -> tuple[float, float, float, float]:
        """Each wheel's rotation, rad, positive rolls forward (``wheel = direction * board``)."""
        out = []
        for wheel, a, b in zip(WHEEL_ORDER, start, end, strict=True):
            wcfg = self._cfg.wheels[wheel]
            out.append(wcfg.direction * wrap_counts_delta(b, a) / wcfg.counts_per_wheel_rad)
        return (out[0], out[1], out[2], out[3])


def _fmt(value: float | None) -> str:
    return "?" if value is None else f"{value:.4f}"


# ------------------------------------------------------------------------------------------------
# Truth sources without a simulator (the simulator's own is the command's: it needs sim/)
# ------------------------------------------------------------------------------------------------


class MeasuredTruth:
    """The user's measurement: from ``--measured`` or asked on stdin after each leg."""

    def __init__(
        self,
        answers: Mapping[str, LegMotion] | None,
        stdin: IO[str],
        prompt: Callable[[str], None],
    ) -> None:
        self._answers = answers
        self._stdin = stdin
        self._prompt = prompt
        self.asks_user = answers is None

    def begin(self, leg: LegPlan) -> None:
        if not self.asks_user:
            return
        # Nothing moves until the person says so: the drive arms after this answer.
        self._prompt(
            f"{leg.name} next: mark the robot's position and heading, stand clear, and press "
            "Enter to drive it"
        )
        if not self._stdin.readline():
            raise CalibrationError(f"leg {leg.name!r}: stdin closed before it started")

    def poll(self) -> None:
        return None

    def end(self, leg: LegPlan) -> LegMotion:
        if self._answers is not None:
            return self._answers[leg.name]
        for _attempt in range(3):
            self._prompt(
                f"{leg.name}: the drive is disarmed; measure from the mark, in the robot's "
                "start frame, and type 'DX_M DY_M DTHETA_DEG' (forward, left, counter-"
                "clockwise) or 'DTHETA_DEG' alone:"
            )
            line = self._stdin.readline()
            if not line:
                raise CalibrationError(f"leg {leg.name!r}: stdin closed before its measurement")
            motion = parse_measurement(line)
            if motion is not None:
                return motion
            self._prompt(f"not understood: {line.strip()!r}")
        raise CalibrationError(f"leg {leg.name!r}: no usable measurement after 3 tries")


def parse_measurement(line: str) -> LegMotion | None:
    """``DX_M DY_M DTHETA_DEG`` or ``DTHETA_DEG``; None when it is neither."""
    try:
        values = [float(v) for v in line.replace(",", " ").split()]
    except ValueError:
        return None
    if not all(math.isfinite(v) for v in values):
        return None
    if len(values) == 3:
        return LegMotion(math.radians(values[2]), values[0], values[1])
    if len(values) == 1:
        return LegMotion(math.radians(values[0]))
    return None


class ImuTruth:
    """The chassis IMU's yaw rate, integrated over the leg (each new sample's rate over the
    interval since the previous one); yaw only."""

    asks_user = False

    def __init__(self, hardware: DriveHardware) -> None:
        self._hardware = hardware
        self._last_s: float | None = None
        self._angle = 0.0
        self._samples = 0

    def begin(self, leg: LegPlan) -> None:
        imu = self._hardware.snapshot().imu
        self._last_s = None if imu is None else imu.stamp_s
        self._angle = 0.0
        self._samples = 0

    def poll(self) -> None:
        imu = self._hardware.snapshot().imu
        if imu is None or (self._last_s is not None and imu.stamp_s <= self._last_s):
            return
        if not imu.valid:
            raise CalibrationError("the IMU reports its yaw rate invalid")
        if self._last_s is not None:
            self._angle += imu.yaw_rate_radps * (imu.stamp_s - self._last_s)
            self._samples += 1
        self._last_s = imu.stamp_s

    def end(self, leg: LegPlan) -> LegMotion:
        self.poll()
        if self._samples == 0:
            raise CalibrationError(f"leg {leg.name!r}: no IMU yaw-rate frames arrived")
        return LegMotion(self._angle)


def prior_geometry(cfg: RobotConfig) -> Geometry:
    """The configuration's values of what the fit estimates."""
    geo = cfg.geometry
    scales = tuple(cfg.wheels[w].radius_scale for w in WHEEL_ORDER)
    return Geometry(
        geo.wheel_radius_m,
        (scales[0], scales[1], scales[2], scales[3]),
        geo.half_wheelbase_m + geo.half_track_m,
        geo.lateral_scale,
    )
