"""Wheel odometry: an EKF over (x, y, theta, vx, vy, wz) fed by the four encoders, with slip gating.

Pure: no clock, no thread, no I/O; every call carries its timestamps.  The maths of the filter
(exact SE(2) prediction, Jacobians, Joseph-form updates) lives in
:mod:`mecanum_drive.odometry.ekf`; this module turns wheel feedback into twist measurements, gates
them and publishes snapshots.
Equations and the reasoning behind them: docs/odometry.md.

API, as the control loop uses it (one thread owns the object)::

    odom = Odometry.from_config(config)                      # RobotConfig
    # once per control cycle, with the latest feedback of each wheel (None: nothing new):
    outcome = odom.update(now_s, {Wheel.FRONT_LEFT: (position_counts, velocity_radps, stamp_s),
                                  Wheel.FRONT_RIGHT: None, ...})
    # whenever an IMU yaw-rate frame arrives (only if an IMU is on the bus):
    odom.update_yaw_rate(stamp_s, yaw_rate_radps)            # -> bool (fused or rejected)
    snap = odom.snapshot()                                   # OdometrySnapshot, frozen
    odom.reset(Pose2D(x, y, theta))                          # re-anchor the pose

* ``position_counts`` is the raw int32 encoder position from the wire (wrapping, board sign),
  ``stamp_s`` the sample's timestamp on the same monotonic time base as ``now_s``.  A sample
  stamped after ``now_s`` (plus a small tolerance) is ignored and counted.  Passing the same
  sample twice is harmless (same stamp: ignored).  A missing key means the same as None.
* ``velocity_radps`` (the board's reported speed) is accepted so the loop can pass the feedback
  triple as received, but not fused: the position delta already integrates the same rotation
  exactly, the reported speed is a noisy snapshot of it, and fusing both would count it twice.
* Each wheel's rotation is the position delta over the *actual* interval between its samples
  (a missed frame gives one delta over two periods).  Deltas wait per wheel until all four
  wheels have one (or three, once the fourth is more than 2.5 feedback periods late); then they
  form one twist measurement, timed at the mean of their stamps.
* The filter runs *update, then predict*: the measured mean twist over the interval just ended
  corrects the twist held over that interval, and the pose is then integrated over it.  So
  ``snapshot().stamp_s`` is the time of the latest measurement (the time the estimate refers to),
  not ``now_s``.
* Inside the loop nothing raises: bad input is ignored and counted in
  :class:`OdometryCounters`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import operator
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mecanum_drive.config import OdometryConfig, RobotConfig, WheelsConfig
from mecanum_drive.core.kinematics import MecanumKinematics, kinematics_from_config
from mecanum_drive.core.se2 import Pose2D, Twist, wrap_angle
from mecanum_drive.core.wheels import WHEEL_ORDER, FloatArray, Wheel
from mecanum_drive.errors import ConfigError, ConfigIssue
from mecanum_drive.odometry.ekf import (
    IB,
    STATE_DIM,
    STATE_DIM_WITH_BIAS,
    Backend,
    PlanarEkf,
    TwistInnovation,
    transition,
    transition_jacobian,
)
from mecanum_drive.odometry.encoders import EncoderEvent, EncoderTracker

#: ROS nav_msgs/Odometry covariance order: (x, y, z, roll, pitch, yaw) and (vx, vy, vz, wx, wy,
#: wz).  State index -> ROS index for the three planar axes of the pose and of the twist.
_ROS_POSE_AXES = ((0, 0), (1, 1), (2, 5))
_ROS_TWIST_AXES = ((3, 0), (4, 1), (5, 5))
_ROS_UNUSED_AXES = (2, 3, 4)

#: Initial variances: the pose is the odom origin by definition; the twist is unknown.
_INITIAL_POSE_VARIANCE = 1e-8
_INITIAL_TWIST_VARIANCE = 1.0
#: Covariance caps (m^2, m^2, rad^2, (m/s)^2, (m/s)^2, (rad/s)^2): bounded, never overflowing.
_COVARIANCE_CAPS = (1e6, 1e6, math.pi**2, 1e4, 1e4, 1e4)
#: A sample stamped this far after ``now_s`` is from a broken clock: ignored.
_FUTURE_TOLERANCE_S = 0.05
#: Time constant of the acceleration estimate that scales the twist's process noise.
_ACCEL_TIME_CONSTANT_S = 0.05
#: A wheel this many feedback periods behind the others is left out of a measurement.
_LATE_PERIODS = 2.5
#: Consecutive clean four-wheel updates after which a suspected slipping wheel is cleared.
_SUSPECT_CLEAR_UPDATES = 50
#: Variance added to the wheels' yaw rate while the IMU wins on it, (rad/s)^2: no information.
_YAW_DEWEIGHT_VAR = 1e4
#: Cap of the gyro-bias variance, (rad/s)^2.
_BIAS_CAP = 1.0
#: Two consecutive IMU rates differing by more than this many sigma (plus the largest yaw
#: acceleration over their interval) are not self-consistent (docs, rule I1).
_IMU_JUMP_SIGMA = 4.0


_Vec4 = tuple[float, float, float, float]
_Rows = tuple[_Vec4, _Vec4, _Vec4]


def _rows(matrix: FloatArray) -> _Rows:
    """A 3 x 4 array as a tuple of float rows."""
    (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3) = np.asarray(matrix).tolist()
    return ((a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3))


class WheelSample(NamedTuple):
    """One wheel's latest feedback as the control loop hands it over.

    :param position_counts: raw encoder position, int32 counts of the motor encoder (wraps).
    :param velocity_radps: the board's reported wheel speed, rad/s (not fused, see module).
    :param stamp_s: the sample's timestamp, s (host time base: orders samples, times the
        measurement).
    :param board_time_s: the board's own clock at the sample, s (one time base per board), or
        None: differences of it are the measurement interval (docs N4).
    """

    position_counts: int
    velocity_radps: float
    stamp_s: float
    board_time_s: float | None = None


#: What :meth:`Odometry.update` accepts per wheel: the feedback triple, or with the board time.
SampleInput = tuple[int, float, float] | tuple[int, float, float, float | None] | WheelSample


class UpdateOutcome(enum.Enum):
    """What :meth:`Odometry.update` did with the cycle's wheel feedback."""

    NO_MEASUREMENT = "no_measurement"  # fewer than three wheels with a new delta
    ACCEPTED = "accepted"  # fused with full weight
    EXCLUDED_WHEEL = "excluded_wheel"  # fused from three wheels, the slipping one left out
    DOWNWEIGHTED = "downweighted"  # fused with an inflated covariance
    REJECTED = "rejected"  # not fused; the pose was predicted with the held twist


class PoseOutcome(enum.Enum):
    """What :meth:`Odometry.add_pose` did with an absolute pose (every refusal has its reason)."""

    ACCEPTED = "accepted"
    NOT_INITIALIZED = "not_initialized"  # no wheel samples yet
    NON_FINITE = "non_finite"  # stamp or pose not a finite number
    COVARIANCE = "covariance"  # not a symmetric positive definite 3 x 3
    FUTURE = "future"  # stamped after the latest update's now_s (plus 50 ms)
    TOO_OLD = "too_old"  # older than odometry.pose_history_s
    INNOVATION = "innovation"  # failed odometry.pose_gate_chi2


#: The refusals, in the order of :attr:`OdometryCounters.pose_rejections`.
POSE_REJECTIONS = tuple(o for o in PoseOutcome if o is not PoseOutcome.ACCEPTED)


@dataclass(frozen=True, slots=True)
class OdometryCounters:
    """Lifetime counters of the odometry (they survive :meth:`Odometry.reset`).

    ``updates_accepted`` includes the updates with a wheel excluded; ``wheel_exclusions`` counts
    per wheel (in :data:`WHEEL_ORDER`) how often that wheel was the one left out.
    """

    updates_accepted: int = 0
    updates_downweighted: int = 0
    updates_rejected: int = 0
    wheel_exclusions: tuple[int, int, int, int] = (0, 0, 0, 0)
    three_wheel_updates: int = 0
    expired_deltas: int = 0
    encoder_resyncs: int = 0
    encoder_gaps: int = 0
    ignored_samples: int = 0
    imu_accepted: int = 0
    imu_rejected: int = 0
    covariance_clamps: int = 0
    numerical_faults: int = 0
    imu_overrides: int = 0
    poses_accepted: int = 0
    pose_rejections: tuple[int, ...] = (0,) * len(POSE_REJECTIONS)

    def rejections_of(self, reason: PoseOutcome) -> int:
        """How often an absolute pose was refused for ``reason``."""
        return self.pose_rejections[POSE_REJECTIONS.index(reason)]

    def exclusions_of(self, wheel: Wheel) -> int:
        """How often ``wheel`` was excluded as slipping."""
        return self.wheel_exclusions[WHEEL_ORDER.index(wheel)]


@dataclass(frozen=True, slots=True)
class OdometrySnapshot:
    """The estimate at one instant, laid out for nav_msgs/Odometry.

    :param stamp_s: time the estimate refers to (the latest wheel measurement), s.
    :param frame_id: the pose's frame (``odom``).
    :param child_frame_id: the twist's frame (``base_link``).
    :param pose: pose of ``child_frame_id`` in ``frame_id`` (m, m, rad in (-pi, pi]).
    :param twist: body twist in ``child_frame_id`` (m/s, m/s, rad/s).
    :param pose_covariance: 6 x 6 row-major over (x, y, z, roll, pitch, yaw), 36 floats; the
        axes a planar robot does not estimate carry a large finite variance.
    :param twist_covariance: 6 x 6 row-major over (vx, vy, vz, wx, wy, wz), 36 floats.
    :param counters: see :class:`OdometryCounters`.
    :param suspected_slip_wheel: the wheel currently excluded as slipping, if any.
    :param initialized: False until the first wheel samples arrived.
    :param gyro_bias_radps: the estimated gyro yaw-rate bias, rad/s (None without an IMU).
    :param imu_yaw_override: True while the IMU wins on yaw rate (docs, rule I2).
    """

    stamp_s: float
    frame_id: str
    child_frame_id: str
    pose: Pose2D
    twist: Twist
    pose_covariance: tuple[float, ...]
    twist_covariance: tuple[float, ...]
    counters: OdometryCounters
    suspected_slip_wheel: Wheel | None
    initialized: bool
    gyro_bias_radps: float | None = None
    imu_yaw_override: bool = False

    @property
    def orientation_quaternion(self) -> tuple[float, float, float, float]:
        """The heading as a quaternion ``(x, y, z, w)`` (rotation about z)."""
        half = 0.5 * self.pose.theta
        return (0.0, 0.0, math.sin(half), math.cos(half))


@dataclass(slots=True)
class _Memory:
    """What a filter step changes besides ``x`` and ``P``: saved and restored with them, so a
    replay from the history (an older pose, the IMU taking over) repeats the steps exactly."""

    time_s: float | None = None
    accel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    twist_lp: tuple[float, float, float] = (0.0, 0.0, 0.0)
    twist_last: tuple[float, float, float] = (0.0, 0.0, 0.0)
    consecutive_rejections: int = 0
    imu_consecutive_rejections: int = 0
    suspect: int | None = None
    clean_updates: int = 0
    last_slip_d2: float = 0.0
    last_slip: float = 0.0
    last_innovation_d2: float = 0.0
    accepted: int = 0
    downweighted: int = 0
    rejected: int = 0
    exclusions: tuple[int, int, int, int] = (0, 0, 0, 0)
    three_wheel: int = 0
    imu_accepted: int = 0
    imu_rejected: int = 0
    faults: int = 0
    clamps: int = 0
    # The IMU's decision rule (docs I1-I3).
    imu_override: bool = False
    imu_overrides: int = 0
    imu_disagree: int = 0
    imu_agree: int = 0
    imu_window_start_s: float = 0.0
    last_imu_s: float | None = None
    last_imu_radps: float = 0.0
    last_imu_var: float = 0.0
    wheel_wz: float | None = None
    wheel_wz_var: float = 0.0

    def copy(self) -> _Memory:
        """A copy (every field is immutable): about 6x cheaper than ``dataclasses.replace``,
        and it runs once per step."""
        return _Memory(*_MEMORY_FIELDS(self))


#: All fields of a :class:`_Memory`, in order, as one getter.
_MEMORY_FIELDS = operator.attrgetter(*(f.name for f in dataclasses.fields(_Memory)))

_Saved = tuple[FloatArray, FloatArray, _Memory]


@dataclass(frozen=True, slots=True)
class _WheelEvent:
    omega: tuple[float, float, float, float]
    var: tuple[float, float, float, float]
    missing: int | None
    t_meas: float


@dataclass(frozen=True, slots=True)
class _ImuEvent:
    stamp_s: float
    yaw_rate_radps: float
    variance: float


@dataclass(frozen=True, slots=True)
class _PoseEvent:
    stamp_s: float
    pose: tuple[float, float, float]
    covariance: FloatArray


_Event = _WheelEvent | _ImuEvent | _PoseEvent


@dataclass(frozen=True, slots=True)
class _Entry:
    """One step in the history: when it applies, what it was, the state just before it."""

    stamp_s: float
    event: _Event
    saved: _Saved


class Odometry:
    """The odometry filter of the four-wheel robot (see the module docstring for the API).

    :param kinematics: the wheel model, rows in :data:`WHEEL_ORDER`.
    :param wheels: the wheel boards (encoder resolution and ``direction`` of each).
    :param config: the ``odometry`` section.
    :param feedback_period_s: nominal period of the wheel feedback, s (scales the noise of a
        delta over a longer interval).
    :param backend: which code runs the EKF's twist update
        (:class:`mecanum_drive.odometry.ekf.PlanarEkf`).
    :param imu_present: an IMU is on the bus (``firmware.imu_period_s`` set): the state grows
        the gyro's yaw-rate bias.  Without it the state stays six long and a yaw rate handed to
        :meth:`update_yaw_rate` is taken as unbiased.
    :raises ConfigError: inconsistent gates.
    """

    def __init__(
        self,
        kinematics: MecanumKinematics,
        wheels: WheelsConfig,
        config: OdometryConfig,
        feedback_period_s: float,
        *,
        backend: Backend = "numpy",
        imu_present: bool = False,
    ) -> None:
        if kinematics.names != tuple(w.value for w in WHEEL_ORDER):
            raise ValueError(f"kinematics must be the four-wheel layout, got {kinematics.names}")
        if config.reject_gate_chi2 < config.innovation_gate_chi2:
            raise ConfigError(
                [
                    ConfigIssue(
                        "odometry.reject_gate_chi2",
                        f"got {config.reject_gate_chi2:g}, expected at least "
                        f"odometry.innovation_gate_chi2 ({config.innovation_gate_chi2:g})",
                    )
                ]
            )
        if not (math.isfinite(feedback_period_s) and feedback_period_s > 0.0):
            raise ValueError(f"feedback_period_s must be > 0, got {feedback_period_s!r}")
        self._cfg = config
        self._kin = kinematics
        self._period_s = float(feedback_period_s)
        self._trackers = tuple(
            EncoderTracker(
                wheels[w].counts_per_wheel_rad,
                wheels[w].direction,
                jump_limit_radps=config.encoder_jump_limit_radps,
                max_interval_s=config.max_sample_interval_s,
                min_interval_s=min(self._period_s, config.max_sample_interval_s),
            )
            for w in WHEEL_ORDER
        )
        # Quantization: each reading is off by a uniform error of one count (variance q^2/12);
        # a delta is the difference of two (q^2/6).  Docs, equation M2.
        self._quant_var = tuple(t.resolution_rad**2 / 6.0 for t in self._trackers)
        self._wheel_var = config.wheel_speed_noise_radps**2
        self._stamp_var2 = 2.0 * config.stamp_noise_s**2

        # Forward maps: the four-wheel least squares T+, and for each wheel the exact inverse of
        # the other three (embedded as 3 x 4 with a zero column), docs equation M3.
        jac = kinematics.inverse_jacobian
        self._m_full = _rows(kinematics.forward_matrix)
        excl = []
        for i in range(4):
            keep = [j for j in range(4) if j != i]
            m = np.zeros((3, 4))
            m[:, keep] = np.linalg.inv(jac[keep, :])
            excl.append(_rows(m))
        self._m_excl = tuple(excl)
        # The left null vector n of T (unit): the slip residual is n n^T omega (docs M4).
        proj = np.eye(4) - jac @ kinematics.forward_matrix
        k = int(np.argmax(np.diag(proj)))
        self._null = tuple((proj[:, k] / math.sqrt(proj[k, k])).tolist())
        self._floor = config.twist_variance_floor

        initial: tuple[float, ...] = (_INITIAL_POSE_VARIANCE,) * 3 + (_INITIAL_TWIST_VARIANCE,) * 3
        caps: tuple[float, ...] = _COVARIANCE_CAPS
        if imu_present:
            initial += (config.gyro_bias_initial_radps**2,)
            caps += (_BIAS_CAP,)
        self._ekf = PlanarEkf(
            initial,
            caps,
            backend=backend,
            dim=STATE_DIM_WITH_BIAS if imu_present else STATE_DIM,
        )
        self._mem = _Memory()
        self._pend_has = [False] * 4
        self._pend_delta = [0.0] * 4
        self._pend_dt = [0.0] * 4
        self._pend_start = [0.0] * 4
        self._pend_end = [0.0] * 4
        self._now_s = -math.inf
        self._history: deque[_Entry] = deque()
        self._replaying = False
        # Set when the IMU took over inside _apply_imu (the step is then recorded already).
        self._take_over_pending = False
        self._last_saved: _Saved = self._save()  # the state before the latest step
        self._present: _Saved = self._last_saved  # the state before a pose's roll-back
        # Counters of the inputs (not rolled back by a replay).
        self._future = 0
        self._expired = 0
        self._poses_accepted = 0
        self._pose_rejections = [0] * len(POSE_REJECTIONS)

    @classmethod
    def from_config(cls, config: RobotConfig, *, backend: Backend = "numpy") -> Odometry:
        """The odometry of a robot configuration (nominal radius times each ``radius_scale``)."""
        return cls(
            kinematics_from_config(config),
            config.wheels,
            config.odometry,
            config.firmware.feedback_period_s,
            backend=backend,
            imu_present=config.firmware.imu_period_s is not None,
        )

    # ------------------------------------------------------------------------- properties

    @property
    def initialized(self) -> bool:
        """True once the first wheel samples set the filter's time."""
        return self._mem.time_s is not None

    @property
    def time_s(self) -> float | None:
        """Time the estimate refers to (the latest measurement), s; None before the first."""
        return self._mem.time_s

    @property
    def pose(self) -> Pose2D:
        """The current pose estimate."""
        return self._ekf.pose

    @property
    def twist(self) -> Twist:
        """The current body-twist estimate."""
        return self._ekf.twist

    @property
    def state(self) -> FloatArray:
        """The state (x, y, theta, vx, vy, wz[, gyro bias]), a read-only view."""
        return self._ekf.x

    @property
    def covariance(self) -> FloatArray:
        """The 6 x 6 (7 x 7 with the gyro bias) state covariance, a read-only view."""
        return self._ekf.p

    @property
    def gyro_bias_radps(self) -> float | None:
        """The estimated gyro yaw-rate bias, rad/s; None without an IMU."""
        return self._ekf.gyro_bias_radps

    @property
    def imu_yaw_override(self) -> bool:
        """True while the IMU wins on yaw rate (docs, rule I2)."""
        return self._mem.imu_override

    @property
    def config(self) -> OdometryConfig:
        """The ``odometry`` section the filter was built with."""
        return self._cfg

    @property
    def kinematics(self) -> MecanumKinematics:
        """The wheel model the filter uses."""
        return self._kin

    @property
    def encoders(self) -> tuple[EncoderTracker, ...]:
        """The four encoder trackers, in :data:`WHEEL_ORDER`."""
        return self._trackers

    @property
    def last_slip_d2(self) -> float:
        """Chi-square (1 dof) of the latest four-wheel kinematic slip residual."""
        return self._mem.last_slip_d2

    @property
    def last_slip_residual(self) -> FloatArray:
        """The latest four-wheel slip residual, rad/s per wheel (``n n^T omega``, which is
        :meth:`MecanumKinematics.slip_residual_vector` of the measured wheel rates)."""
        return np.array(self._null) * self._mem.last_slip

    @property
    def last_innovation_d2(self) -> float:
        """Chi-square (3 dof) of the latest fused or refused twist innovation."""
        return self._mem.last_innovation_d2

    @property
    def counters(self) -> OdometryCounters:
        """The lifetime counters."""
        trackers = self._trackers
        mem = self._mem
        return OdometryCounters(
            updates_accepted=mem.accepted,
            updates_downweighted=mem.downweighted,
            updates_rejected=mem.rejected,
            wheel_exclusions=mem.exclusions,
            three_wheel_updates=mem.three_wheel,
            expired_deltas=self._expired,
            encoder_resyncs=sum(t.jump_resyncs for t in trackers),
            encoder_gaps=sum(t.gap_resyncs for t in trackers),
            ignored_samples=self._future + sum(t.ignored_samples for t in trackers),
            imu_accepted=mem.imu_accepted,
            imu_rejected=mem.imu_rejected,
            covariance_clamps=self._ekf.clamps,
            numerical_faults=mem.faults,
            imu_overrides=mem.imu_overrides,
            poses_accepted=self._poses_accepted,
            pose_rejections=tuple(self._pose_rejections),
        )

    @property
    def suspected_slip_wheel(self) -> Wheel | None:
        """The wheel currently excluded as slipping, if any."""
        suspect = self._mem.suspect
        return None if suspect is None else WHEEL_ORDER[suspect]

    # ------------------------------------------------------------------------- API

    def update(self, now_s: float, samples: Mapping[Wheel, SampleInput | None]) -> UpdateOutcome:
        """Feed the cycle's latest wheel feedback; fuse a twist measurement when one is ready.

        :param now_s: the loop's current time, s (same time base as the samples' stamps).
        :param samples: per wheel ``(position_counts, velocity_radps, stamp_s)``, optionally
            with the board's own sample time as a fourth entry (a :class:`WheelSample`), or
            None when that wheel has nothing new.
        """
        self._now_s = max(self._now_s, now_s)
        first_stamps: list[float] = []
        limit_s = now_s + _FUTURE_TOLERANCE_S
        for i, wheel in enumerate(WHEEL_ORDER):
            sample = samples.get(wheel)
            if sample is None:
                continue
            counts = sample[0]
            stamp_s = sample[2]
            board_s = sample[3] if len(sample) > 3 else None
            if not stamp_s <= limit_s:  # also catches NaN
                self._future += 1
                continue
            tracker = self._trackers[i]
            previous_s = tracker.last_stamp_s
            delta_rad = tracker.advance(counts, stamp_s, board_s)
            if delta_rad is None:
                event = tracker.last_event
                if event is EncoderEvent.RESYNC_JUMP or event is EncoderEvent.RESYNC_GAP:
                    self._pend_has[i] = False  # its rotation in the gap is unknown
                elif event is EncoderEvent.PRIMED and self._mem.time_s is None:
                    first_stamps.append(stamp_s)
                continue
            if self._pend_has[i]:
                self._pend_delta[i] += delta_rad
                self._pend_dt[i] += tracker.last_interval_s
            else:
                self._pend_has[i] = True
                self._pend_delta[i] = delta_rad
                self._pend_dt[i] = tracker.last_interval_s
                self._pend_start[i] = previous_s
            self._pend_end[i] = stamp_s
        if self._mem.time_s is None:
            if first_stamps:
                self._mem.time_s = sum(first_stamps) / len(first_stamps)
            return UpdateOutcome.NO_MEASUREMENT
        if not self._measurement_ready():
            return UpdateOutcome.NO_MEASUREMENT
        return self._wheel_measurement()

    def update_yaw_rate(
        self, stamp_s: float, yaw_rate_radps: float, variance_radps2: float | None = None
    ) -> bool:
        """Fuse an IMU yaw rate (rad/s, CCW positive); returns False when it was not fused.

        It measures the twist held since the latest wheel measurement (plus the gyro bias, when
        the state has one).  A rate before the filter started, older than
        ``max_sample_interval_s``, non-finite, or failing the ``imu_gate_chi2`` test is refused
        and counted (after ``max_consecutive_rejections`` refusals in a row one is taken, so a
        diverged twist can recover).  While the IMU wins on yaw rate (docs, rules I1-I3) a
        self-consistent rate is not gated against the wheels' prior.

        :param variance_radps2: the rate's variance, (rad/s)^2; default
            ``imu_yaw_rate_noise_radps^2``.
        """
        cfg = self._cfg
        var = cfg.imu_yaw_rate_noise_radps**2 if variance_radps2 is None else variance_radps2
        mem = self._mem
        if (
            mem.time_s is None
            or not math.isfinite(yaw_rate_radps)
            or not (math.isfinite(var) and var > 0.0)
            or not stamp_s >= mem.time_s - cfg.max_sample_interval_s
        ):
            mem.imu_rejected += 1
            return False
        return self._step(_ImuEvent(stamp_s, yaw_rate_radps, var)) is True

    def add_pose(
        self,
        stamp_s: float,
        pose: Pose2D,
        covariance: Sequence[float] | Sequence[Sequence[float]] | FloatArray,
    ) -> PoseOutcome:
        """Fuse an absolute pose of ``child_frame_id`` in ``frame_id`` at the time it was taken.

        The filter rolls back to ``stamp_s`` in its history (``pose_history_s``), fuses the
        pose there and re-applies the later wheel, IMU and pose measurements (docs, P1-P4).

        :param stamp_s: when the pose was measured, s, on the time base of ``now_s``.
        :param pose: x, y (m) and heading (rad).
        :param covariance: its 3 x 3 covariance over (x, y, theta), nested or 9 floats
            row-major, m^2 and rad^2.
        :returns: :attr:`PoseOutcome.ACCEPTED` or the reason it was refused (counted).
        """
        outcome = self._check_pose(stamp_s, pose, covariance)
        if isinstance(outcome, PoseOutcome):
            return self._count_pose(outcome)
        event, index = outcome
        if index is None:
            result = self._apply_pose(event)
            if result is PoseOutcome.ACCEPTED:
                self._record(event, self._last_saved)
            return self._count_pose(result)
        entries = list(self._history)
        saved = entries[index].saved
        self._restore(saved)
        result = self._apply_pose(event)
        if result is not PoseOutcome.ACCEPTED:
            # Nothing changed but the restore: put the state back as it was.
            self._restore(self._present)
            return self._count_pose(result)
        self._truncate_history(index)
        self._record(event, self._last_saved)
        self._replay(entries[index:])
        return self._count_pose(result)

    def snapshot(self) -> OdometrySnapshot:
        """The current estimate, with both covariances in the nav_msgs/Odometry layout."""
        ekf = self._ekf
        p = ekf.p.tolist()
        unused = self._cfg.unused_axis_variance
        pose_cov = [0.0] * 36
        twist_cov = [0.0] * 36
        for cov, axes in ((pose_cov, _ROS_POSE_AXES), (twist_cov, _ROS_TWIST_AXES)):
            for si, ri in axes:
                row = p[si]
                for sj, rj in axes:
                    cov[6 * ri + rj] = row[sj]
            for k in _ROS_UNUSED_AXES:
                cov[7 * k] = unused
        time_s = self._mem.time_s
        return OdometrySnapshot(
            stamp_s=time_s if time_s is not None else 0.0,
            frame_id=self._cfg.frame_id,
            child_frame_id=self._cfg.child_frame_id,
            pose=ekf.pose,
            twist=ekf.twist,
            pose_covariance=tuple(pose_cov),
            twist_covariance=tuple(twist_cov),
            counters=self.counters,
            suspected_slip_wheel=self.suspected_slip_wheel,
            initialized=time_s is not None,
            gyro_bias_radps=ekf.gyro_bias_radps,
            imu_yaw_override=self._mem.imu_override,
        )

    def reset(self, pose: Pose2D | None = None) -> None:
        """Re-anchor the pose (default: the odom origin) with a tiny variance.

        The twist, its covariance, the encoder references and the counters are kept, so the
        next update continues from the robot's current motion.  The history is dropped: a pose
        taken before the reset refers to the old anchor (it is refused as too old).
        """
        self._ekf.set_pose(pose or Pose2D.origin(), (_INITIAL_POSE_VARIANCE,) * 3)
        self._history.clear()

    # ------------------------------------------------------------------------- internals

    def _measurement_ready(self) -> bool:
        """All four wheels have a pending delta, or three do and the fourth is overdue.

        Waiting for a late wheel costs one cycle; a three-wheel measurement cannot be checked
        for slip (no redundancy), so it is formed only when the fourth wheel has missed more
        than :data:`_LATE_PERIODS` feedback periods.  Pending deltas older than
        ``max_sample_interval_s`` (too few wheels alive) are dropped.
        """
        pending = self._pend_has
        count = pending[0] + pending[1] + pending[2] + pending[3]
        if count == 4:
            return True
        if count == 0:
            return False
        newest = max(self._pend_end[i] for i in range(4) if pending[i])
        oldest = min(self._pend_start[i] for i in range(4) if pending[i])
        if newest - oldest > self._cfg.max_sample_interval_s:
            for i in range(4):
                pending[i] = False
            self._expired += 1
            return False
        if count < 3:
            return False
        missing = pending.index(False)
        return newest - self._trackers[missing].last_stamp_s > _LATE_PERIODS * self._period_s

    def _wheel_measurement(self) -> UpdateOutcome:
        """Form the wheel measurement from the pending displacements and apply it (M1-M2)."""
        omega_l = [0.0] * 4
        var_l = [0.0] * 4
        missing: int | None = None
        end_sum = 0.0
        used = 0
        for i in range(4):
            if not self._pend_has[i]:
                missing = i
                continue
            self._pend_has[i] = False
            # N4/M1: the displacement over the board's own interval (host stamps without one).
            dt_i = self._pend_dt[i]
            rate = self._pend_delta[i] / dt_i
            omega_l[i] = rate
            # Docs M2: contact noise (white over the interval), quantization, stamp noise.
            var_l[i] = self._wheel_var * (self._period_s / dt_i) + (
                self._quant_var[i] + self._stamp_var2 * rate * rate
            ) / (dt_i * dt_i)
            end_sum += self._pend_end[i]
            used += 1
        event = _WheelEvent(
            (omega_l[0], omega_l[1], omega_l[2], omega_l[3]),
            (var_l[0], var_l[1], var_l[2], var_l[3]),
            missing,
            end_sum / used,
        )
        outcome = self._step(event)
        assert isinstance(outcome, UpdateOutcome)
        return outcome

    # ---- one step, its history and the replay

    def _step(self, event: _WheelEvent | _ImuEvent) -> UpdateOutcome | bool:
        """Apply a wheel or IMU measurement and keep it in the history."""
        if isinstance(event, _WheelEvent):
            result: UpdateOutcome | bool = self._apply_wheel(event)
        else:
            result = self._apply_imu(event)
            if self._take_over_pending:
                self._take_over_pending = False
                return True
        self._record(event, self._last_saved)
        return result

    def _record(self, event: _Event, saved: _Saved) -> None:
        """Append a step to the history and drop what is older than ``pose_history_s``."""
        history_s = self._cfg.pose_history_s
        if history_s <= 0.0:
            return
        history = self._history
        history.append(_Entry(_event_stamp(event), event, saved))
        horizon = max(self._now_s, history[-1].stamp_s) - history_s
        # Keep the entry just before the horizon: its successor's saved state is needed.
        while len(history) > 2 and history[1].stamp_s < horizon:
            history.popleft()

    def _truncate_history(self, index: int) -> None:
        """Drop the history from ``index`` on (it is about to be re-applied)."""
        while len(self._history) > index:
            self._history.pop()

    def _replay(self, entries: Sequence[_Entry]) -> None:
        """Re-apply ``entries`` (in order) on the current state, recording them again."""
        self._replaying = True
        try:
            for entry in entries:
                event = entry.event
                if isinstance(event, _PoseEvent):
                    if self._apply_pose(event) is PoseOutcome.ACCEPTED:
                        self._record(event, self._last_saved)
                else:
                    self._step(event)
        finally:
            self._replaying = False

    def _check_pose(
        self,
        stamp_s: float,
        pose: Pose2D,
        covariance: Sequence[float] | Sequence[Sequence[float]] | FloatArray,
    ) -> PoseOutcome | tuple[_PoseEvent, int | None]:
        """Validate an absolute pose (P1) and find where in the history it belongs."""
        if not all(math.isfinite(v) for v in (stamp_s, pose.x, pose.y, pose.theta)):
            return PoseOutcome.NON_FINITE
        try:
            cov = np.array(covariance, dtype=np.float64).reshape(3, 3)
        except (TypeError, ValueError):
            return PoseOutcome.COVARIANCE
        if not np.isfinite(cov).all() or not _is_spd(cov):
            return PoseOutcome.COVARIANCE
        mem = self._mem
        if mem.time_s is None:
            return PoseOutcome.NOT_INITIALIZED
        if stamp_s > self._now_s + _FUTURE_TOLERANCE_S:
            return PoseOutcome.FUTURE
        if stamp_s < self._now_s - self._cfg.pose_history_s:
            return PoseOutcome.TOO_OLD
        event = _PoseEvent(stamp_s, (pose.x, pose.y, pose.theta), cov)
        # The first step after the pose's time: roll back to just before it.
        index: int | None = None
        for k, entry in enumerate(self._history):
            if entry.stamp_s > stamp_s:
                index = k
                break
        if index is None:
            if stamp_s < mem.time_s:
                return PoseOutcome.TOO_OLD  # no history (disabled, or just reset)
            self._present = self._save()
            self._last_saved = self._present
            return event, None
        before = self._history[index].saved
        assert before[2].time_s is not None
        if stamp_s < before[2].time_s:
            return PoseOutcome.TOO_OLD
        self._present = self._save()
        return event, index

    def _apply_pose(self, event: _PoseEvent) -> PoseOutcome:
        """Fuse an absolute pose at its time (P2-P4), or refuse it at the gate."""
        mem = self._mem
        assert mem.time_s is not None
        saved = self._save()
        self._last_saved = saved
        ekf = self._ekf
        x = ekf.x
        n = ekf.dim
        dtau = event.stamp_s - mem.time_s
        # P2: the pose at the measurement's time, predicted from the held twist.
        predicted = transition(x[:STATE_DIM], dtau)
        h = np.zeros((3, n))
        h[:, :STATE_DIM] = transition_jacobian(x[:STATE_DIM], dtau)[:3, :]
        px, py, pth = event.pose
        y = np.array(
            (
                px - float(predicted[0]),
                py - float(predicted[1]),
                wrap_angle(pth - float(predicted[2])),
            )
        )
        # P3: the innovation gate.
        s_cov = h @ ekf.p @ h.T + event.covariance
        try:
            d2 = float(y @ np.linalg.solve(s_cov, y))
        except np.linalg.LinAlgError:
            return PoseOutcome.COVARIANCE
        if not d2 <= self._cfg.pose_gate_chi2:
            return PoseOutcome.INNOVATION
        ekf.update_linear(y, h, event.covariance)
        if not ekf.is_finite():
            self._restore(saved)
            mem.faults += 1
            return PoseOutcome.COVARIANCE
        return PoseOutcome.ACCEPTED

    def _count_pose(self, outcome: PoseOutcome) -> PoseOutcome:
        if outcome is PoseOutcome.ACCEPTED:
            self._poses_accepted += 1
        else:
            self._pose_rejections[POSE_REJECTIONS.index(outcome)] += 1
        return outcome

    # ---- the wheel measurement

    def _apply_wheel(self, event: _WheelEvent) -> UpdateOutcome:
        """Gate the wheel measurement, update the twist, then predict over its interval."""
        mem = self._mem
        assert mem.time_s is not None
        dt_s = event.t_meas - mem.time_s
        saved = self._save()
        self._last_saved = saved
        outcome = self._gate_and_update(event.omega, event.var, event.missing)
        if dt_s > 0.0:
            self._track_acceleration(dt_s)
            self._ekf.predict(dt_s, self._process_noise(dt_s))
            mem.time_s = event.t_meas
        if not self._ekf.is_finite():
            self._restore(saved)
            self._mem.faults += 1
        return outcome

    def _measure(
        self, m: _Rows, omega: _Vec4, var: _Vec4, yaw_extra: float = 0.0
    ) -> TwistInnovation:
        """Twist ``z = M omega`` with ``R = M diag(var) M^T + floor`` against the prior (M1).

        :param yaw_extra: added to R's yaw-rate variance (the IMU winning on it, rule I2).

        Plain floats: for 3 x 4 matrices that is cheaper than a dozen small numpy calls.
        """
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3) = m
        w0, w1, w2, w3 = omega
        v0, v1, v2, v3 = var
        z = (
            a0 * w0 + a1 * w1 + a2 * w2 + a3 * w3,
            b0 * w0 + b1 * w1 + b2 * w2 + b3 * w3,
            c0 * w0 + c1 * w1 + c2 * w2 + c3 * w3,
        )
        av0, av1, av2, av3 = a0 * v0, a1 * v1, a2 * v2, a3 * v3
        bv0, bv1, bv2, bv3 = b0 * v0, b1 * v1, b2 * v2, b3 * v3
        floor = self._floor
        r = (
            av0 * a0 + av1 * a1 + av2 * a2 + av3 * a3 + floor,
            av0 * b0 + av1 * b1 + av2 * b2 + av3 * b3,
            av0 * c0 + av1 * c1 + av2 * c2 + av3 * c3,
            bv0 * b0 + bv1 * b1 + bv2 * b2 + bv3 * b3 + floor,
            bv0 * c0 + bv1 * c1 + bv2 * c2 + bv3 * c3,
            c0 * c0 * v0 + c1 * c1 * v1 + c2 * c2 * v2 + c3 * c3 * v3 + floor + yaw_extra,
        )
        return self._ekf.twist_innovation(z, r)

    def _imu_yaw(self) -> tuple[float, float] | None:
        """The latest IMU yaw rate, bias removed, and its variance, if it is recent."""
        mem = self._mem
        if mem.last_imu_s is None or mem.time_s is None:
            return None
        if mem.time_s - mem.last_imu_s > _LATE_PERIODS * self._period_s:
            return None
        bias = self._ekf.gyro_bias_radps
        if bias is None:
            return mem.last_imu_radps, mem.last_imu_var
        return mem.last_imu_radps - bias, mem.last_imu_var + float(self._ekf.p[IB, IB])

    def _gate_and_update(self, omega: _Vec4, var: _Vec4, missing: int | None) -> UpdateOutcome:
        """The slip and innovation gates (docs, "Gating") and the update they allow."""
        cfg = self._cfg
        mem = self._mem
        slip = False
        if missing is None:
            # The slip residual (I - T T+) omega of MecanumKinematics.slip_residual_vector is
            # n n^T omega for four wheels (rank 1): its chi-square is (n.omega)^2 / (n^T V n).
            n0, n1, n2, n3 = self._null
            w0, w1, w2, w3 = omega
            s = n0 * w0 + n1 * w1 + n2 * w2 + n3 * w3
            mem.last_slip = s
            v0, v1, v2, v3 = var
            s_var = n0 * n0 * v0 + n1 * n1 * v1 + n2 * n2 * v2 + n3 * n3 * v3
            mem.last_slip_d2 = s * s / s_var
            slip = mem.last_slip_d2 > cfg.slip_gate_chi2
            m = self._m_full
        else:
            mem.three_wheel += 1
            m = self._m_excl[missing]

        excluded: int | None = None
        if slip:
            # G2: re-solve with each wheel left out; the three others determine the twist.  The
            # one closest to the prior wins, and with a recent IMU rate the one whose yaw rate
            # agrees with it (rule I3): the wheel whose exclusion makes the rest agree.
            imu = self._imu_yaw()
            best_score = math.inf
            for i in range(4):
                cand = self._measure(self._m_excl[i], omega, var)
                score = cand.d2
                if imu is not None:
                    e = cand.z[2] - imu[0]
                    score += e * e / (cand.r[5] + imu[1])
                if excluded is None or score < best_score:
                    best_score, excluded, m = score, i, self._m_excl[i]
            assert excluded is not None
            exclusions = list(mem.exclusions)
            exclusions[excluded] += 1
            mem.exclusions = (exclusions[0], exclusions[1], exclusions[2], exclusions[3])
            mem.suspect = excluded
            mem.clean_updates = 0
        elif missing is None:
            mem.clean_updates += 1
            if mem.clean_updates >= _SUSPECT_CLEAR_UPDATES:
                mem.suspect = None
        innov = self._measure(m, omega, var)
        # What the wheels say about the yaw rate, for the IMU's decision rule (I2).
        mem.wheel_wz = innov.z[2]
        mem.wheel_wz_var = innov.r[5]
        if mem.imu_override:
            innov = self._measure(m, omega, var, _YAW_DEWEIGHT_VAR)
        mem.last_innovation_d2 = innov.d2

        if innov.d2 <= cfg.innovation_gate_chi2:
            self._ekf.update_twist(innov)
            mem.consecutive_rejections = 0
            mem.accepted += 1
            return UpdateOutcome.ACCEPTED if excluded is None else UpdateOutcome.EXCLUDED_WHEEL
        # A three-wheel measurement through the wheel that was just slipping has nothing left
        # to check it with: refuse it rather than let it pull the twist.
        through_suspect = missing is not None and mem.suspect not in (None, missing)
        moderate = innov.d2 <= cfg.reject_gate_chi2 and not through_suspect
        if (
            moderate or mem.consecutive_rejections >= cfg.max_consecutive_rejections
        ) and math.isfinite(innov.d2):
            # Inflating R by d2/gate brings the innovation back onto the gate (docs G3).
            self._ekf.update_twist(innov, innov.d2 / cfg.innovation_gate_chi2)
            mem.consecutive_rejections = 0
            mem.downweighted += 1
            return UpdateOutcome.DOWNWEIGHTED
        mem.consecutive_rejections += 1
        mem.rejected += 1
        return UpdateOutcome.REJECTED

    # ---- the IMU

    def _apply_imu(self, event: _ImuEvent) -> bool:
        """The IMU's decision rule (I1-I3) and gate (G4), then the yaw-rate update (E7)."""
        cfg = self._cfg
        mem = self._mem
        saved = self._save()
        self._last_saved = saved
        rate = event.yaw_rate_radps
        var = event.variance
        # I1: self-consistency with the previous IMU rate (no jump its noise and the largest
        # yaw acceleration cannot explain, no gap).
        consistent = False
        if mem.last_imu_s is not None:
            gap_s = event.stamp_s - mem.last_imu_s
            consistent = (
                0.0 < gap_s <= cfg.max_sample_interval_s
                and abs(rate - mem.last_imu_radps)
                <= _IMU_JUMP_SIGMA * math.sqrt(2.0 * var) + cfg.imu_max_yaw_accel_radps2 * gap_s
            )
        mem.last_imu_s = event.stamp_s
        mem.last_imu_radps = rate
        mem.last_imu_var = var
        # I2: sensor against sensor, the bias-corrected gyro against the wheels' yaw rate.
        disagree = False
        if mem.wheel_wz is not None:
            bias = self._ekf.gyro_bias_radps
            p_bb = 0.0 if bias is None else float(self._ekf.p[IB, IB])
            e = rate - (bias or 0.0) - mem.wheel_wz
            disagree = e * e > cfg.imu_gate_chi2 * (var + mem.wheel_wz_var + p_bb)
            if disagree and consistent:
                if mem.imu_disagree == 0:
                    mem.imu_window_start_s = event.stamp_s
                mem.imu_disagree += 1
            else:
                mem.imu_disagree = 0
            mem.imu_agree = 0 if disagree else mem.imu_agree + 1
            n = cfg.imu_override_samples
            if not mem.imu_override and mem.imu_disagree >= n:
                self._take_over(event)
                return True
            if mem.imu_override and mem.imu_agree >= n:
                mem.imu_override = False
        if disagree and not mem.imu_override:
            # The wheels say otherwise and the IMU has not won yet: fusing the rate now would
            # put the disagreement into the bias (I2).  Refused, and counted towards the window.
            mem.imu_rejected += 1
            return False
        if not (mem.imu_override and consistent):
            d2 = self._ekf.yaw_rate_d2(rate, var)
            if d2 > cfg.imu_gate_chi2:
                mem.imu_consecutive_rejections += 1
                if mem.imu_consecutive_rejections <= cfg.max_consecutive_rejections:
                    mem.imu_rejected += 1
                    return False
                var *= d2 / cfg.imu_gate_chi2
        # E7: the bias learns only from a rate the wheels confirm (not while the IMU overrides
        # them, nor before the first wheel measurement).
        freeze = mem.imu_override or mem.wheel_wz is None
        self._ekf.update_yaw_rate(rate, var, freeze_bias=freeze)
        if not self._ekf.is_finite():
            self._restore(saved)
            mem = self._mem
            mem.imu_rejected += 1
            return False
        mem.imu_consecutive_rejections = 0
        mem.imu_accepted += 1
        return True

    def _take_over(self, event: _ImuEvent) -> None:
        """I2: the IMU wins on yaw rate from the start of its disagreement window.

        With a history the filter rolls back to the window's first IMU rate and re-applies
        everything since with the wheels' yaw rate de-weighted, so the heading lost while the
        window filled is recovered; without one (or inside a replay) it switches here.
        """
        mem = self._mem
        start_s = mem.imu_window_start_s
        index: int | None = None
        if not self._replaying:
            for k, entry in enumerate(self._history):
                if entry.stamp_s >= start_s:
                    index = k
                    break
        if index is None:
            # From here on: this rate again, on the state before it, with the IMU winning.
            self._restore(self._last_saved)
            self._mem.imu_override = True
            self._mem.imu_overrides += 1
            self._apply_imu(event)
            self._record(event, self._last_saved)
            self._take_over_pending = True
            return
        entries = list(self._history)[index:]
        self._restore(entries[0].saved)
        self._truncate_history(index)
        self._mem.imu_override = True
        self._mem.imu_overrides += 1
        self._replay(entries)
        self._step(event)
        self._take_over_pending = True

    # ---- process noise

    def _track_acceleration(self, dt_s: float) -> None:
        """Estimate the acceleration from a low-passed twist (scales Q, docs Q2).

        Differentiating the low-passed twist instead of the raw one keeps the measurement noise
        (about sigma_R / dt per step) out of the acceleration estimate.
        """
        mem = self._mem
        vx, vy, wz = self._ekf.twist_values()
        alpha = dt_s / (_ACCEL_TIME_CONSTANT_S + dt_s)
        lp0, lp1, lp2 = mem.twist_lp
        change_x = alpha * (vx - lp0)
        change_y = alpha * (vy - lp1)
        change_w = alpha * (wz - lp2)
        mem.twist_lp = (lp0 + change_x, lp1 + change_y, lp2 + change_w)
        mem.accel = (abs(change_x) / dt_s, abs(change_y) / dt_s, abs(change_w) / dt_s)
        mem.twist_last = (vx, vy, wz)

    def _process_noise(self, dt_s: float) -> tuple[float, ...]:
        """The process-noise variances over ``dt_s`` (docs Q1-Q3); never zero."""
        cfg = self._cfg
        vx, vy, wz = self._mem.twist_last
        speed = math.hypot(vx, vy)
        turn = abs(wz)
        q_pos = (cfg.position_noise_floor_m**2 + cfg.position_noise_per_sqrt_m**2 * speed) * dt_s
        q_th = (
            cfg.heading_noise_floor_rad**2
            + cfg.heading_noise_per_sqrt_rad**2 * turn
            + cfg.heading_noise_per_sqrt_m**2 * speed
        ) * dt_s
        # The twist may change by gain * |a| * dt in this interval on top of the random walk.
        g_dt = cfg.accel_noise_gain * dt_s
        acc = self._mem.accel
        q_lin = cfg.linear_accel_noise_mps2**2 * dt_s
        q_vx = q_lin + (g_dt * acc[0]) ** 2
        q_vy = q_lin + (g_dt * acc[1]) ** 2
        q_wz = cfg.angular_accel_noise_radps2**2 * dt_s + (g_dt * acc[2]) ** 2
        if self._ekf.has_bias:
            # Q3: the gyro bias is a random walk.
            return (q_pos, q_pos, q_th, q_vx, q_vy, q_wz, cfg.gyro_bias_noise_radps**2 * dt_s)
        return (q_pos, q_pos, q_th, q_vx, q_vy, q_wz)

    def _save(self) -> _Saved:
        x, p = self._ekf.copy_state()
        self._mem.clamps = self._ekf.clamps
        return (x, p, self._mem.copy())

    def _restore(self, saved: _Saved) -> None:
        self._ekf.set_state(saved[0], saved[1])
        self._mem = saved[2].copy()
        self._ekf.clamps = saved[2].clamps


def _event_stamp(event: _Event) -> float:
    """When a step applies on the filter's time axis."""
    return event.t_meas if isinstance(event, _WheelEvent) else event.stamp_s


def _is_spd(cov: FloatArray) -> bool:
    """Symmetric (to rounding) and positive definite."""
    scale = float(np.abs(cov).max())
    if scale == 0.0 or float(np.abs(cov - cov.T).max()) > 1e-9 * scale:
        return False
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return False
    return True
