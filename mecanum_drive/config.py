"""The robot configuration: typed, immutable sections loaded and validated once from YAML.

Every section is a frozen dataclass; its fields, their types, defaults and bounds *are* the
schema.  :func:`parse_config` walks that schema, rejects unknown keys (with a "did you mean"),
checks every value, and reports *all* problems together in one :class:`ConfigError`, each naming
the YAML key path, the bad value and what was expected.  Cross-field rules (unique node ids,
timeouts longer than periods, ...) run after the per-field checks.

``config/robot.yaml`` documents every key with its default.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from firmware_proto.busload import MAX_FRACTION, BusLoad, worst_case_bus_load
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import ConfigError, ConfigIssue

#: Where the documented default configuration lives (a copy is shipped inside the package).
_PACKAGED_DEFAULT = Path(__file__).with_name("data") / "robot.yaml"
_REPO_DEFAULT = Path(__file__).resolve().parent.parent / "config" / "robot.yaml"


def default_config_path() -> Path:
    """``config/robot.yaml`` of the source tree, or the copy installed with the package."""
    return _REPO_DEFAULT if _REPO_DEFAULT.is_file() else _PACKAGED_DEFAULT


@dataclass(frozen=True, slots=True)
class Bounds:
    """Numeric bounds of one field (any of them may be None)."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def describe(self) -> str:
        parts = []
        if self.gt is not None:
            parts.append(f"> {self.gt:g}")
        if self.ge is not None:
            parts.append(f">= {self.ge:g}")
        if self.lt is not None:
            parts.append(f"< {self.lt:g}")
        if self.le is not None:
            parts.append(f"<= {self.le:g}")
        return " and ".join(parts)

    def holds(self, value: float) -> bool:
        return not (
            (self.gt is not None and not value > self.gt)
            or (self.ge is not None and not value >= self.ge)
            or (self.lt is not None and not value < self.lt)
            or (self.le is not None and not value <= self.le)
        )


def bounded(
    default: Any = dataclasses.MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> Any:
    """A dataclass field with numeric bounds (and an optional default)."""
    meta = {"bounds": Bounds(gt=gt, ge=ge, lt=lt, le=le)}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


# --------------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class GeometryConfig:
    """Chassis geometry of the four-wheel X layout (docs/kinematics.md)."""

    wheel_radius_m: float = bounded(gt=0.0, le=1.0)
    half_wheelbase_m: float = bounded(gt=0.0, le=5.0)  # lx, along body x
    half_track_m: float = bounded(gt=0.0, le=5.0)  # ly, along body y


@dataclass(frozen=True, slots=True)
class WheelConfig:
    """One wheel board: its CAN node id and how its motor relates to the wheel."""

    node_id: int = bounded(ge=0, le=15)
    #: +1 when the board's positive speed rolls the robot forward, -1 for a mirrored motor.
    direction: Literal[1, -1] = 1
    #: Motor revolutions per wheel revolution.
    gear_ratio: float = bounded(1.0, gt=0.0, le=1000.0)
    #: Encoder counts per *motor* revolution (after quadrature decoding).
    encoder_counts_per_rev: int = bounded(4096, gt=0, le=1 << 24)
    #: Calibration multiplier on the nominal wheel radius.
    radius_scale: float = bounded(1.0, ge=0.5, le=1.5)

    @property
    def counts_per_wheel_rad(self) -> float:
        """Encoder counts per radian of wheel rotation."""
        return self.encoder_counts_per_rev * self.gear_ratio / math.tau


@dataclass(frozen=True, slots=True)
class WheelsConfig:
    """The four wheel boards, by wheel name."""

    front_left: WheelConfig
    front_right: WheelConfig
    rear_left: WheelConfig
    rear_right: WheelConfig

    def __getitem__(self, wheel: Wheel) -> WheelConfig:
        value: WheelConfig = getattr(self, wheel.value)
        return value

    def items(self) -> tuple[tuple[Wheel, WheelConfig], ...]:
        """(wheel, config) pairs in WHEEL_ORDER."""
        return tuple((w, self[w]) for w in WHEEL_ORDER)


@dataclass(frozen=True, slots=True)
class CanConfig:
    """The CAN bus, in python-can's terms (``interface``, ``channel``, ``bitrate``)."""

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = bounded(500_000, ge=10_000, le=1_000_000)


@dataclass(frozen=True, slots=True)
class ControlConfig:
    """The fixed-rate control loop and its safety behaviour."""

    loop_hz: float = bounded(100.0, ge=50.0, le=1000.0)
    #: A setpoint older than this is replaced by zero twist.
    cmd_timeout_s: float = bounded(0.5, gt=0.0, le=10.0)
    #: How a timed-out setpoint reaches zero: through the limiter's deceleration, or at once.
    timeout_stop: Literal["ramp", "hard"] = "ramp"
    #: What happens to a setpoint outside the velocity limits (NaN/inf are always rejected).
    out_of_range_setpoint: Literal["reject", "clamp"] = "reject"
    max_wheel_speed_radps: float = bounded(20.0, gt=0.0, le=30.0)
    #: Cycles of zero commands sent on shutdown before the disarm.
    shutdown_zero_cycles: int = bounded(5, ge=1, le=1000)
    #: SCHED_FIFO priority when permitted (None: leave the scheduler alone).
    realtime_priority: int | None = bounded(None, ge=1, le=99)
    lock_memory: bool = False
    gc_freeze: bool = True


@dataclass(frozen=True, slots=True)
class LinearAxisLimits:
    """Limits of one linear body axis; ``null`` (None) turns a limit off."""

    velocity_mps: float | None = bounded(1.0, gt=0.0)
    acceleration_mps2: float | None = bounded(1.0, gt=0.0)
    deceleration_mps2: float | None = bounded(2.0, gt=0.0)
    jerk_mps3: float | None = bounded(None, gt=0.0)


@dataclass(frozen=True, slots=True)
class AngularAxisLimits:
    """Limits of the yaw axis; ``null`` (None) turns a limit off."""

    velocity_radps: float | None = bounded(2.0, gt=0.0)
    acceleration_radps2: float | None = bounded(3.0, gt=0.0)
    deceleration_radps2: float | None = bounded(6.0, gt=0.0)
    jerk_radps3: float | None = bounded(None, gt=0.0)


@dataclass(frozen=True, slots=True)
class LimitsConfig:
    """Per-axis twist limits, applied before inverse kinematics."""

    vx: LinearAxisLimits = field(default_factory=LinearAxisLimits)
    vy: LinearAxisLimits = field(default_factory=LinearAxisLimits)
    wz: AngularAxisLimits = field(default_factory=AngularAxisLimits)


@dataclass(frozen=True, slots=True)
class HealthConfig:
    """How long the host waits for the boards before it declares a fault."""

    #: No WheelStatus from a board within this time: the board is stale (FAULT).
    status_timeout_s: float = bounded(0.35, gt=0.0, le=10.0)
    #: No WheelFeedback from a board within this time while ACTIVE: FAULT.
    feedback_timeout_s: float = bounded(0.2, gt=0.0, le=10.0)
    #: ARMING gives up (FAULT) if not all boards report armed within this time.
    arming_timeout_s: float = bounded(1.0, gt=0.0, le=30.0)
    #: The host's receive thread not heard from within this time (it wakes at least every
    #: 20 ms, frames or not): the receive path is dead or hung (FAULT).
    receiver_timeout_s: float = bounded(0.25, ge=0.05, le=10.0)


@dataclass(frozen=True, slots=True)
class FirmwareConfig:
    """Settings of the wheel boards' firmware (what the boards are configured to do)."""

    #: A board that receives no valid WheelCommand within this time ramps to zero and faults.
    command_timeout_s: float = bounded(0.1, gt=0.0, le=5.0)
    feedback_period_s: float = bounded(0.01, ge=0.001, le=1.0)
    status_period_s: float = bounded(0.1, ge=0.01, le=5.0)
    #: Deceleration of the board's own stop ramp (command timeout, disarm).
    stop_deceleration_radps2: float = bounded(100.0, gt=0.0)
    #: Optional chassis IMU: period of its ImuYawRate frame (None: no IMU on the bus).
    imu_period_s: float | None = bounded(None, ge=0.001, le=1.0)


@dataclass(frozen=True, slots=True)
class OdometryConfig:
    """Frames, noise models and gates of the odometry filter (docs/odometry.md).

    A "density" ``q`` makes a variance grow by ``q^2 * dt``; per-distance and per-angle terms by
    ``q^2 * |v| dt`` and ``q^2 * |wz| dt``.
    """

    frame_id: str = "odom"
    child_frame_id: str = "base_link"
    #: 1-sigma noise of one wheel's mean speed over one feedback period (rollers, contact).
    wheel_speed_noise_radps: float = bounded(0.05, gt=0.0)
    #: 1-sigma noise of a feedback sample's timestamp.
    stamp_noise_s: float = bounded(2e-5, ge=0.0, le=0.01)
    #: Floor added to each variance of the measured twist, (m/s)^2 and (rad/s)^2.
    twist_variance_floor: float = bounded(1e-8, gt=0.0, le=1.0)
    #: Twist random walk: density of the linear acceleration, m/s^2/sqrt(Hz).
    linear_accel_noise_mps2: float = bounded(0.1, gt=0.0, le=100.0)
    #: Twist random walk: density of the angular acceleration, rad/s^2/sqrt(Hz).
    angular_accel_noise_radps2: float = bounded(0.3, gt=0.0, le=1000.0)
    #: The twist may also change by this many times (measured acceleration * dt) per interval.
    accel_noise_gain: float = bounded(1.0, ge=0.0, le=100.0)
    #: Position drift density at standstill, m/sqrt(s) (never zero: coarse encoders).
    position_noise_floor_m: float = bounded(1e-4, gt=0.0, le=1.0)
    #: Position noise per square root of the distance travelled, m/sqrt(m).
    position_noise_per_sqrt_m: float = bounded(2e-3, ge=0.0, le=1.0)
    #: Heading drift density at standstill, rad/sqrt(s).
    heading_noise_floor_rad: float = bounded(1e-4, gt=0.0, le=1.0)
    #: Heading noise per square root of the angle turned, rad/sqrt(rad).
    heading_noise_per_sqrt_rad: float = bounded(2e-3, ge=0.0, le=1.0)
    #: Heading noise per square root of the distance travelled, rad/sqrt(m).
    heading_noise_per_sqrt_m: float = bounded(1e-3, ge=0.0, le=1.0)
    #: Slip gate: the kinematic residual's chi-square (1 dof) above which a wheel is suspected.
    slip_gate_chi2: float = bounded(10.83, gt=0.0)
    #: The innovation's chi-square (3 dof) above which a twist measurement is down-weighted.
    innovation_gate_chi2: float = bounded(16.27, gt=0.0)
    #: The innovation's chi-square above which a twist measurement is rejected outright.
    reject_gate_chi2: float = bounded(400.0, gt=0.0)
    #: After this many rejections in a row the next measurement is taken (down-weighted).
    max_consecutive_rejections: int = bounded(10, ge=1, le=10_000)
    #: An encoder position change faster than this wheel speed is a reset, not motion.
    encoder_jump_limit_radps: float = bounded(60.0, gt=0.0)
    #: A wheel silent for longer than this is re-synchronised, not integrated across the gap.
    max_sample_interval_s: float = bounded(0.5, gt=0.0, le=10.0)
    #: 1-sigma noise of the IMU yaw rate.
    imu_yaw_rate_noise_radps: float = bounded(0.01, gt=0.0)
    #: The IMU yaw rate's chi-square (1 dof) above which it is rejected.
    imu_gate_chi2: float = bounded(10.83, gt=0.0)
    #: Variance published for the axes a planar robot does not estimate (z, roll, pitch...).
    unused_axis_variance: float = bounded(1e6, gt=0.0, le=1e12)


@dataclass(frozen=True, slots=True)
class SimConfig:
    """The simulated wheel firmware's motor and sensor models."""

    motor_time_constant_s: float = bounded(0.03, gt=0.0, le=5.0)
    max_wheel_accel_radps2: float = bounded(200.0, gt=0.0)
    max_wheel_speed_radps: float = bounded(25.0, gt=0.0)
    velocity_noise_radps: float = bounded(0.005, ge=0.0)
    feedback_jitter_s: float = bounded(0.0002, ge=0.0)
    seed: int = 0
    #: The chassis IMU (sent when firmware.imu_period_s is set): 1-sigma noise and bias.
    imu_noise_radps: float = bounded(0.002, ge=0.0)
    imu_bias_radps: float = bounded(0.0, ge=-1.0, le=1.0)
    #: Longest interval over which the ground truth takes the wheel speeds as constant while a
    #: wheel changes speed (a steady robot is integrated in one exact step).  The motors are
    #: integrated in closed form whatever it is; only the truth's path is approximated.
    truth_step_s: float = bounded(0.001, gt=0.0, le=0.05)


@dataclass(frozen=True, slots=True)
class JogConfig:
    """The keyboard jog tool, ``mecanum-drive jog`` (docs/jog.md).

    The deadman stops motion when keys stop arriving: ``deadman_timeout_s`` after a new key
    (longer than a terminal's key-repeat delay, typically 0.5-0.66 s, so a held key never
    stutters), ``repeat_timeout_s`` once that key repeats (longer than the repeat interval,
    typically 30-40 ms, plus network jitter over SSH), so a release stops quickly.
    """

    #: Starting speeds (conservative: teleop_twist_keyboard starts at 0.5 m/s and 1.0 rad/s).
    linear_speed_mps: float = bounded(0.2, gt=0.0, le=5.0)
    angular_speed_radps: float = bounded(0.5, gt=0.0, le=10.0)
    #: Ceilings of the speed keys (q/z, w/x, e/c); ``limits.*.velocity_*`` caps them too.
    max_linear_speed_mps: float = bounded(0.5, gt=0.0, le=5.0)
    max_angular_speed_radps: float = bounded(1.0, gt=0.0, le=10.0)
    #: Deadman after a new key press: longer than the terminal's initial key-repeat delay.
    deadman_timeout_s: float = bounded(0.7, gt=0.0, le=5.0)
    #: Deadman while a key repeats: longer than the repeat interval (plus jitter).
    repeat_timeout_s: float = bounded(0.3, gt=0.0, le=5.0)
    #: How often the jog re-sends its twist (the daemon's control.cmd_timeout_s must not trip).
    send_hz: float = bounded(20.0, ge=2.0, le=200.0)
    #: Status refresh rate of the screen.
    status_hz: float = bounded(10.0, ge=1.0, le=100.0)
    #: Disarm the drive when the jog exits (after commanding zero).
    disarm_on_exit: bool = True


@dataclass(frozen=True, slots=True)
class DaemonConfig:
    """The daemon, ``mecanum-drive run``: its local command and telemetry socket (docs/api.md).

    There is no network listener: the API is a Unix domain socket only.
    """

    #: Path of the AF_UNIX SOCK_SEQPACKET socket (``--socket`` overrides it).
    socket_path: str = "/run/mecanum-drive/drive.sock"
    #: File mode of the socket, an octal string (quote it in YAML: "0660").
    socket_mode: str = "0660"
    #: Group that owns the socket (None: the daemon's own group).
    socket_group: str | None = None
    #: Highest (and default) rate of a telemetry subscription.
    telemetry_hz: float = bounded(20.0, gt=0.0, le=200.0)
    #: Connected clients at most; one more is refused.
    max_clients: int = bounded(16, ge=1, le=256)
    #: Requests per second one client may send (token bucket); the rest are dropped, counted.
    client_rate_hz: float = bounded(200.0, gt=0.0, le=100_000.0)
    #: Requests one client may send in a burst above ``client_rate_hz``.
    client_burst: int = bounded(50, ge=1, le=100_000)
    #: Seconds between two STATUS= notifications to systemd.
    notify_status_period_s: float = bounded(1.0, gt=0.0, le=60.0)

    @property
    def socket_mode_bits(self) -> int:
        """``socket_mode`` as permission bits (validated at load)."""
        return int(self.socket_mode, 8)


@dataclass(frozen=True, slots=True)
class RobotConfig:
    """The whole robot configuration."""

    geometry: GeometryConfig
    wheels: WheelsConfig
    can: CanConfig = field(default_factory=CanConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    health: HealthConfig = field(default_factory=HealthConfig)
    firmware: FirmwareConfig = field(default_factory=FirmwareConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    jog: JogConfig = field(default_factory=JogConfig)
    daemon: DaemonConfig = field(default_factory=DaemonConfig)
    robot_name: str = "mecanum"

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration as plain data (for printing and JSON)."""
        return dataclasses.asdict(self)

    def replace(self, **sections: Any) -> RobotConfig:
        """A copy with whole sections replaced (e.g. ``can=CanConfig(...)``)."""
        return dataclasses.replace(self, **sections)


# --------------------------------------------------------------------------------------------
# Schema walker
# --------------------------------------------------------------------------------------------

_NO_VALUE = object()


def _describe(value: object) -> str:
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(value).__name__})"


class _Parser:
    """Walks a dataclass schema over YAML data, collecting issues."""

    def __init__(self) -> None:
        self.issues: list[ConfigIssue] = []

    def fail(self, path: str, message: str) -> None:
        self.issues.append(ConfigIssue(path, message))

    def parse_dataclass(self, cls: type[Any], data: object, path: str) -> Any:
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            self.fail(path or "<top>", f"got {_describe(data)}, expected a mapping of keys")
            return None
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for key in data:
            if not isinstance(key, str) or key not in fields:
                close = _suggest(str(key), list(fields))
                hint = f"; did you mean {close!r}?" if close else ""
                self.fail(
                    _join(path, str(key)),
                    f"unknown key{hint} (allowed: {', '.join(fields)})",
                )
        values: dict[str, Any] = {}
        ok = True
        for name, fld in fields.items():
            sub = _join(path, name)
            if name in data:
                value = self.parse_value(hints[name], data[name], sub, fld)
            elif fld.default is not dataclasses.MISSING:
                value = fld.default
            elif fld.default_factory is not dataclasses.MISSING:
                value = fld.default_factory()
            else:
                self.fail(sub, f"missing required key ({_expected(hints[name], fld)})")
                value = _NO_VALUE
            if value is _NO_VALUE:
                ok = False
            else:
                values[name] = value
        return cls(**values) if ok else _NO_VALUE

    def parse_value(self, tp: Any, raw: object, path: str, fld: dataclasses.Field[Any]) -> Any:
        origin = typing.get_origin(tp)
        args = typing.get_args(tp)
        if origin in (typing.Union, types.UnionType):
            non_none = [a for a in args if a is not type(None)]
            if raw is None and len(non_none) < len(args):
                return None
            if len(non_none) == 1:
                return self.parse_value(non_none[0], raw, path, fld)
            raise TypeError(f"unsupported union {tp!r}")  # schema bug, not user input
        if origin is Literal:
            if raw in args and type(raw) in {type(a) for a in args}:
                return raw
            allowed = ", ".join(repr(a) for a in args)
            self.fail(path, f"got {_describe(raw)}, expected one of {allowed}")
            return _NO_VALUE
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            return self.parse_dataclass(tp, raw, path)
        if tp is bool:
            if isinstance(raw, bool):
                return raw
            self.fail(path, f"got {_describe(raw)}, expected true or false")
            return _NO_VALUE
        if tp is str:
            if isinstance(raw, str) and raw.strip():
                return raw
            self.fail(path, f"got {_describe(raw)}, expected a non-empty string")
            return _NO_VALUE
        if tp in (int, float):
            return self._number(tp, raw, path, fld)
        raise TypeError(f"unsupported schema type {tp!r}")

    def _number(self, tp: type, raw: object, path: str, fld: dataclasses.Field[Any]) -> Any:
        bounds: Bounds = fld.metadata.get("bounds", Bounds())
        expected = _expected(tp, fld)
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            self.fail(path, f"got {_describe(raw)}, expected {expected}")
            return _NO_VALUE
        if tp is int and not isinstance(raw, int):
            self.fail(path, f"got {_describe(raw)}, expected {expected}")
            return _NO_VALUE
        if not math.isfinite(raw):
            self.fail(path, f"got {raw!r}, expected a finite number ({expected})")
            return _NO_VALUE
        if not bounds.holds(raw):
            self.fail(path, f"got {raw!r}, expected {expected}")
            return _NO_VALUE
        return tp(raw)


def _suggest(key: str, allowed: list[str]) -> str | None:
    """The allowed key a typo most likely meant: a close match, or one the key is a prefix of
    (``jerk`` -> ``jerk_radps3``: the unit suffix was forgotten)."""
    close = difflib.get_close_matches(key, allowed, n=1)
    if close:
        return close[0]
    prefixed = [a for a in allowed if a.startswith(key + "_")]
    return prefixed[0] if len(prefixed) == 1 else None


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _expected(tp: Any, fld: dataclasses.Field[Any]) -> str:
    origin = typing.get_origin(tp)
    nullable = ""
    if origin in (typing.Union, types.UnionType):
        nullable = " or null"
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
    bounds: Bounds = fld.metadata.get("bounds", Bounds())
    rng = bounds.describe()
    if tp is int:
        base = "an integer"
    elif tp is float:
        base = "a number"
    elif dataclasses.is_dataclass(tp):
        base = "a mapping"
    elif typing.get_origin(tp) is Literal:
        base = "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    else:
        base = f"a {getattr(tp, '__name__', tp)}"
    return f"{base}{' ' + rng if rng else ''}{nullable}"


# Cross-field rules: each takes the parsed config and reports issues.
_Rule = Callable[[RobotConfig, Callable[[str, str], None]], None]


def _rule_unique_node_ids(cfg: RobotConfig, fail: Callable[[str, str], None]) -> None:
    seen: dict[int, Wheel] = {}
    for wheel, wcfg in cfg.wheels.items():
        if wcfg.node_id in seen:
            fail(
                f"wheels.{wheel.value}.node_id",
                f"got {wcfg.node_id}, already used by wheels.{seen[wcfg.node_id].value}; "
                "expected a node id unique to each board",
            )
        else:
            seen[wcfg.node_id] = wheel


def _rule_timeouts(cfg: RobotConfig, fail: Callable[[str, str], None]) -> None:
    period = 1.0 / cfg.control.loop_hz
    fw, health = cfg.firmware, cfg.health
    if health.status_timeout_s <= fw.status_period_s:
        fail(
            "health.status_timeout_s",
            f"got {health.status_timeout_s:g}, expected more than firmware.status_period_s "
            f"({fw.status_period_s:g}); 2-3 periods is usual",
        )
    if health.feedback_timeout_s <= fw.feedback_period_s:
        fail(
            "health.feedback_timeout_s",
            f"got {health.feedback_timeout_s:g}, expected more than "
            f"firmware.feedback_period_s ({fw.feedback_period_s:g})",
        )
    if fw.command_timeout_s <= 2.0 * period:
        fail(
            "firmware.command_timeout_s",
            f"got {fw.command_timeout_s:g}, expected more than two control periods "
            f"({2.0 * period:g} s at control.loop_hz = {cfg.control.loop_hz:g})",
        )
    if cfg.control.cmd_timeout_s <= period:
        fail(
            "control.cmd_timeout_s",
            f"got {cfg.control.cmd_timeout_s:g}, expected more than one control period "
            f"({period:g} s)",
        )


def _rule_jerk_needs_acceleration(cfg: RobotConfig, fail: Callable[[str, str], None]) -> None:
    for axis in ("vx", "vy", "wz"):
        lim = getattr(cfg.limits, axis)
        names = [f.name for f in dataclasses.fields(lim)]
        jerk, acc = getattr(lim, names[3]), getattr(lim, names[1])
        if jerk is not None and acc is None:
            fail(
                f"limits.{axis}.{names[3]}",
                f"got {jerk:g} with {names[1]} off; expected an acceleration limit "
                "whenever jerk is limited",
            )


def _rule_jog(cfg: RobotConfig, fail: Callable[[str, str], None]) -> None:
    jog = cfg.jog
    if jog.linear_speed_mps > jog.max_linear_speed_mps:
        fail(
            "jog.linear_speed_mps",
            f"got {jog.linear_speed_mps:g}, expected at most jog.max_linear_speed_mps "
            f"({jog.max_linear_speed_mps:g})",
        )
    if jog.angular_speed_radps > jog.max_angular_speed_radps:
        fail(
            "jog.angular_speed_radps",
            f"got {jog.angular_speed_radps:g}, expected at most jog.max_angular_speed_radps "
            f"({jog.max_angular_speed_radps:g})",
        )
    if jog.repeat_timeout_s > jog.deadman_timeout_s:
        fail(
            "jog.repeat_timeout_s",
            f"got {jog.repeat_timeout_s:g}, expected at most jog.deadman_timeout_s "
            f"({jog.deadman_timeout_s:g})",
        )
    if 2.0 / jog.send_hz > cfg.control.cmd_timeout_s:
        fail(
            "jog.send_hz",
            f"got {jog.send_hz:g}, expected at least 2 / control.cmd_timeout_s "
            f"({2.0 / cfg.control.cmd_timeout_s:g} Hz), so a held key never times out",
        )


_RULES: list[_Rule] = [
    _rule_unique_node_ids,
    _rule_timeouts,
    _rule_jerk_needs_acceleration,
    _rule_jog,
]


def bus_load(cfg: RobotConfig) -> BusLoad:
    """The worst-case CAN bus load of a configuration (``firmware_proto.busload``)."""
    fw = cfg.firmware
    return worst_case_bus_load(
        bitrate=cfg.can.bitrate,
        loop_hz=cfg.control.loop_hz,
        feedback_hz=1.0 / fw.feedback_period_s,
        status_hz=1.0 / fw.status_period_s,
        boards=len(WHEEL_ORDER),
        imu_hz=None if fw.imu_period_s is None else 1.0 / fw.imu_period_s,
    )


def _rule_bus_load(cfg: RobotConfig, fail: Callable[[str, str], None]) -> None:
    load = bus_load(cfg)
    if load.fraction > MAX_FRACTION:
        fail(
            "can.bitrate",
            f"got {cfg.can.bitrate} with control.loop_hz = {cfg.control.loop_hz:g} and "
            f"firmware.feedback_period_s = {cfg.firmware.feedback_period_s:g}: worst-case bus "
            f"load {load.percent:.1f} %, expected at most {100 * MAX_FRACTION:g} %; raise "
            "can.bitrate or lower control.loop_hz (or the feedback rate)",
        )


_RULES.append(_rule_bus_load)

#: Longest AF_UNIX socket path (sun_path is 108 bytes with the terminating NUL).
MAX_SOCKET_PATH_BYTES = 107


def _rule_daemon(cfg: RobotConfig, fail: Callable[[str, str], None]) -> None:
    daemon = cfg.daemon
    mode = daemon.socket_mode
    if not (1 <= len(mode) <= 4 and all(c in "01234567" for c in mode)) or int(mode, 8) > 0o777:
        fail(
            "daemon.socket_mode",
            f"got {mode!r}, expected an octal file mode from '0000' to '0777' as a quoted "
            "string, e.g. '0660'",
        )
    elif int(mode, 8) & 0o600 != 0o600:
        fail(
            "daemon.socket_mode",
            f"got {mode!r}, expected the owner to keep read and write (0600 at least): the "
            "daemon's own user must be able to connect",
        )
    path = daemon.socket_path
    if not path.startswith("/"):
        fail("daemon.socket_path", f"got {path!r}, expected an absolute path")
    elif len(os.fsencode(path)) > MAX_SOCKET_PATH_BYTES:
        fail(
            "daemon.socket_path",
            f"got a path of {len(os.fsencode(path))} bytes, expected at most "
            f"{MAX_SOCKET_PATH_BYTES} (the AF_UNIX limit)",
        )


_RULES.append(_rule_daemon)


def parse_config(data: object, source: str = "configuration") -> RobotConfig:
    """Validate already-loaded YAML data into a :class:`RobotConfig`.

    :raises ConfigError: listing every problem found.
    """
    parser = _Parser()
    cfg = parser.parse_dataclass(RobotConfig, data, "")
    if cfg is _NO_VALUE or cfg is None:
        raise ConfigError(parser.issues, source)
    for rule in _RULES:
        rule(cfg, parser.fail)
    if parser.issues:
        raise ConfigError(parser.issues, source)
    assert isinstance(cfg, RobotConfig)
    return cfg


class _UniqueKeyLoader(yaml.SafeLoader):
    """A SafeLoader that rejects duplicate keys (PyYAML silently keeps the last one)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(key)
    return dict(loader.construct_pairs(node))


_UniqueKeyLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
    _construct_mapping,
)


def load_yaml_text(text: str, source: str) -> object:
    """Parse YAML text, wrapping syntax errors and duplicate keys into :class:`ConfigError`."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "<yaml>"
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError([ConfigIssue(where, f"invalid YAML: {problem}")], source) from exc


def load_config(path: str | Path | None = None) -> RobotConfig:
    """Load and validate a configuration file (default: :func:`default_config_path`).

    :raises ConfigError: the file is missing, unreadable, not YAML, or invalid.
    """
    file = Path(path) if path is not None else default_config_path()
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(
            [ConfigIssue(str(file), f"cannot read: {exc.strerror}")], str(file)
        ) from exc
    return parse_config(load_yaml_text(text, str(file)), str(file))
