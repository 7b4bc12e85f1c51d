"""The sections of the robot configuration: frozen dataclasses whose fields *are* the schema.

Each field's type, default and :func:`~mecanum_drive.schema.bounded` /
:func:`~mecanum_drive.schema.spec` metadata say what the YAML key allows; a check on a single
value sits on its field (``daemon.socket_mode``), rules across fields live in
:mod:`mecanum_drive.config.rules`.  ``config/robot.yaml`` documents every key with its default.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import Any, Literal

from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import IssueKind
from mecanum_drive.schema import Problem, bounded, spec

#: Longest AF_UNIX socket path (sun_path is 108 bytes with the terminating NUL).
MAX_SOCKET_PATH_BYTES = 107


def _octal_socket_mode(mode: str, _context: object) -> Problem | None:
    """``daemon.socket_mode``: a quoted octal file mode the daemon's own user can still use."""
    if not (1 <= len(mode) <= 4 and all(c in "01234567" for c in mode)) or int(mode, 8) > 0o777:
        return Problem(
            f"got {mode!r}, expected an octal file mode from '0000' to '0777' as a quoted "
            "string, e.g. '0660'"
        )
    if int(mode, 8) & 0o600 != 0o600:
        return Problem(
            f"got {mode!r}, expected the owner to keep read and write (0600 at least): the "
            "daemon's own user must be able to connect"
        )
    return None


def _socket_path(path: str, _context: object) -> Problem | None:
    """``daemon.socket_path``: absolute, and short enough for AF_UNIX."""
    if not path.startswith("/"):
        return Problem(f"got {path!r}, expected an absolute path")
    size = len(os.fsencode(path))
    if size > MAX_SOCKET_PATH_BYTES:
        return Problem(
            f"got a path of {size} bytes, expected at most {MAX_SOCKET_PATH_BYTES} "
            "(the AF_UNIX limit)",
            IssueKind.OUT_OF_RANGE,
        )
    return None


@dataclass(frozen=True, slots=True)
class GeometryConfig:
    """Chassis geometry of the four-wheel X layout (docs/kinematics.md)."""

    wheel_radius_m: float = bounded(gt=0.0, le=1.0)
    half_wheelbase_m: float = bounded(gt=0.0, le=5.0)  # lx, along body x
    half_track_m: float = bounded(gt=0.0, le=5.0)  # ly, along body y
    #: Lateral roller skid: the body's true vy over what the wheels' kinematics say (1.0: none;
    #: mecanum bases typically strafe 11-12 % short, 0.88).  Forward kinematics multiply their
    #: vy by it, inverse kinematics divide the commanded vy by it (docs/kinematics.md, K7);
    #: ``mecanum-drive calibrate`` fits it (docs/calibration.md).
    lateral_scale: float = bounded(1.0, ge=0.5, le=1.2)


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

    loop_hz: float = bounded(100.0, ge=10.0, le=1000.0)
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
    #: 20 ms, frames or not): the receive path is dead or hung (FAULT).  A hung receiver never
    #: shows as stale boards, whatever the limits: ages count up to its last wake-up.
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
class StreamSupervisionConfig:
    """Windowed supervision of one cyclic message of each board (docs/control.md,
    "Supervision"): the deadline rule and the error window."""

    #: The expected period; None: the ``firmware`` section's period of this message.
    period_s: float | None = bounded(None, ge=0.001, le=5.0)
    #: A frame is due within ``(1 + tolerance)`` periods of the previous one (CANopen's
    #: heartbeat consumer: 1.5); also how far from one period a gap may be for the frame to
    #: count as on schedule.
    tolerance: float = bounded(0.5, gt=0.0, lt=1.0)
    #: Further deadlines missed in a row still tolerated; one more is a FAULT.
    miss_budget: int = bounded(2, ge=0, le=100)
    #: Largest alive-counter step taken as in sequence, beyond the frames the time since the
    #: previous one explains (1: no frame may be lost).
    max_counter_delta: int = bounded(2, ge=1, le=14)
    #: Frames over which sequence errors (repeated or jumping counters, refused frames) count.
    window_frames: int = bounded(16, ge=1, le=1000)
    #: More errors than this within the window: a FAULT.
    max_window_errors: int = bounded(2, ge=0, le=999)


@dataclass(frozen=True, slots=True)
class StatusSupervisionConfig(StreamSupervisionConfig):
    """:class:`StreamSupervisionConfig` of ``WheelStatus``: ten times slower than the feedback,
    so one miss fewer and a shorter window (0.8 s at 10 Hz) by default."""

    miss_budget: int = bounded(1, ge=0, le=100)
    window_frames: int = bounded(8, ge=1, le=1000)


@dataclass(frozen=True, slots=True)
class SupervisionConfig:
    """The windowed supervision of the boards' cyclic frames and the host's transmit path
    (docs/control.md, "Supervision").  The absolute limits of ``health`` stay behind it."""

    #: WheelFeedback of each board.
    feedback: StreamSupervisionConfig = field(default_factory=StreamSupervisionConfig)
    #: WheelStatus of each board.
    status: StatusSupervisionConfig = field(default_factory=StatusSupervisionConfig)
    #: ImuYawRate (only with ``firmware.imu_period_s``): a warning, never a FAULT.
    imu: StreamSupervisionConfig = field(default_factory=StreamSupervisionConfig)
    #: The window of the transmit check, s; None: ``firmware.command_timeout_s`` (the boards
    #: stop the wheels themselves after that long without a command).
    transmit_window_s: float | None = bounded(None, gt=0.0, le=10.0)
    #: Frames whose send failed within the window, beyond this: FAULT, the host cannot
    #: transmit.
    transmit_error_budget: int = bounded(8, ge=0, le=100_000)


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
    #: With an IMU: 1-sigma of the gyro's yaw-rate bias at start (its state's prior).
    gyro_bias_initial_radps: float = bounded(0.01, gt=0.0, le=1.0)
    #: With an IMU: random-walk density of the gyro bias, rad/s/sqrt(s).
    gyro_bias_noise_radps: float = bounded(1e-4, gt=0.0, le=1.0)
    #: The IMU wins on yaw rate after this many self-consistent samples in a row that disagree
    #: with the wheels' yaw rate (and gives it back after as many that agree).
    imu_override_samples: int = bounded(5, ge=1, le=1000)
    #: Largest yaw acceleration a self-consistent IMU shows between two samples.
    imu_max_yaw_accel_radps2: float = bounded(30.0, gt=0.0)
    #: How far back an absolute pose may be fused at its time (0: only at the filter's time).
    pose_history_s: float = bounded(1.0, ge=0.0, le=10.0)
    #: An absolute pose whose innovation's chi-square (3 dof) is above this is rejected.
    pose_gate_chi2: float = bounded(16.27, gt=0.0)
    #: Variance published for the axes a planar robot does not estimate (z, roll, pitch...).
    unused_axis_variance: float = bounded(1e6, gt=0.0, le=1e12)
    #: Most wheel measurements fused per second: the feedback of several cycles is fused at
    #: once (the encoder deltas merge exactly), so the filter costs this rate, not the loop's.
    max_update_hz: float = bounded(250.0, ge=10.0, le=1000.0)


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
    #: Lateral roller skid f: the body's true lateral velocity is (1 - f) times what the
    #: gripping wheels' kinematics give (mecanum users report strafing 11-12 % short: ~0.12).
    lateral_skid: float = bounded(0.0, ge=0.0, le=0.5)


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
    socket_path: str = spec("/run/mecanum-drive/drive.sock", check=_socket_path)
    #: File mode of the socket, an octal string (quote it in YAML: "0660").
    socket_mode: str = spec("0660", check=_octal_socket_mode)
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
    supervision: SupervisionConfig = field(default_factory=SupervisionConfig)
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
