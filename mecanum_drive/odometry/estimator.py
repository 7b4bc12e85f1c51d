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

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mecanum_drive.config import OdometryConfig, RobotConfig, WheelsConfig
from mecanum_drive.core.kinematics import MecanumKinematics, kinematics_from_config
from mecanum_drive.core.se2 import Pose2D, Twist
from mecanum_drive.core.wheels import WHEEL_ORDER, FloatArray, Wheel
from mecanum_drive.errors import ConfigError, ConfigIssue
from mecanum_drive.odometry.ekf import Backend, PlanarEkf, TwistInnovation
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
    :param stamp_s: the sample's timestamp, s.
    """

    position_counts: int
    velocity_radps: float
    stamp_s: float


class UpdateOutcome(enum.Enum):
    """What :meth:`Odometry.update` did with the cycle's wheel feedback."""

    NO_MEASUREMENT = "no_measurement"  # fewer than three wheels with a new delta
    ACCEPTED = "accepted"  # fused with full weight
    EXCLUDED_WHEEL = "excluded_wheel"  # fused from three wheels, the slipping one left out
    DOWNWEIGHTED = "downweighted"  # fused with an inflated covariance
    REJECTED = "rejected"  # not fused; the pose was predicted with the held twist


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

    @property
    def orientation_quaternion(self) -> tuple[float, float, float, float]:
        """The heading as a quaternion ``(x, y, z, w)`` (rotation about z)."""
        half = 0.5 * self.pose.theta
        return (0.0, 0.0, math.sin(half), math.cos(half))


class Odometry:
    """The odometry filter of the four-wheel robot (see the module docstring for the API).

    :param kinematics: the wheel model, rows in :data:`WHEEL_ORDER`.
    :param wheels: the wheel boards (encoder resolution and ``direction`` of each).
    :param config: the ``odometry`` section.
    :param feedback_period_s: nominal period of the wheel feedback, s (scales the noise of a
        delta over a longer interval).
    :param backend: which code runs the EKF's twist update
        (:class:`mecanum_drive.odometry.ekf.PlanarEkf`).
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

        self._ekf = PlanarEkf(
            (_INITIAL_POSE_VARIANCE,) * 3 + (_INITIAL_TWIST_VARIANCE,) * 3,
            _COVARIANCE_CAPS,
            backend=backend,
        )
        self._time_s: float | None = None
        self._pend_has = [False] * 4
        self._pend_delta = [0.0] * 4
        self._pend_start = [0.0] * 4
        self._pend_end = [0.0] * 4
        self._accel = [0.0, 0.0, 0.0]
        self._twist_lp = [0.0, 0.0, 0.0]
        self._twist_last = (0.0, 0.0, 0.0)
        self._consecutive_rejections = 0
        self._imu_consecutive_rejections = 0
        self._suspect: int | None = None
        self._clean_updates = 0
        self._last_slip_d2 = 0.0
        self._last_slip = 0.0
        self._last_innovation_d2 = 0.0
        # Counters.
        self._accepted = 0
        self._downweighted = 0
        self._rejected = 0
        self._exclusions = [0, 0, 0, 0]
        self._three_wheel = 0
        self._future = 0
        self._imu_accepted = 0
        self._imu_rejected = 0
        self._faults = 0
        self._expired = 0

    @classmethod
    def from_config(cls, config: RobotConfig, *, backend: Backend = "numpy") -> Odometry:
        """The odometry of a robot configuration (nominal radius times each ``radius_scale``)."""
        return cls(
            kinematics_from_config(config),
            config.wheels,
            config.odometry,
            config.firmware.feedback_period_s,
            backend=backend,
        )

    # ------------------------------------------------------------------------- properties

    @property
    def initialized(self) -> bool:
        """True once the first wheel samples set the filter's time."""
        return self._time_s is not None

    @property
    def time_s(self) -> float | None:
        """Time the estimate refers to (the latest measurement), s; None before the first."""
        return self._time_s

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
        """The state (x, y, theta, vx, vy, wz), a read-only view."""
        return self._ekf.x

    @property
    def covariance(self) -> FloatArray:
        """The 6 x 6 state covariance, a read-only view."""
        return self._ekf.p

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
        return self._last_slip_d2

    @property
    def last_slip_residual(self) -> FloatArray:
        """The latest four-wheel slip residual, rad/s per wheel (``n n^T omega``, which is
        :meth:`MecanumKinematics.slip_residual_vector` of the measured wheel rates)."""
        return np.array(self._null) * self._last_slip

    @property
    def last_innovation_d2(self) -> float:
        """Chi-square (3 dof) of the latest fused or refused twist innovation."""
        return self._last_innovation_d2

    @property
    def counters(self) -> OdometryCounters:
        """The lifetime counters."""
        trackers = self._trackers
        return OdometryCounters(
            updates_accepted=self._accepted,
            updates_downweighted=self._downweighted,
            updates_rejected=self._rejected,
            wheel_exclusions=(
                self._exclusions[0],
                self._exclusions[1],
                self._exclusions[2],
                self._exclusions[3],
            ),
            three_wheel_updates=self._three_wheel,
            expired_deltas=self._expired,
            encoder_resyncs=sum(t.jump_resyncs for t in trackers),
            encoder_gaps=sum(t.gap_resyncs for t in trackers),
            ignored_samples=self._future + sum(t.ignored_samples for t in trackers),
            imu_accepted=self._imu_accepted,
            imu_rejected=self._imu_rejected,
            covariance_clamps=self._ekf.clamps,
            numerical_faults=self._faults,
        )

    @property
    def suspected_slip_wheel(self) -> Wheel | None:
        """The wheel currently excluded as slipping, if any."""
        return None if self._suspect is None else WHEEL_ORDER[self._suspect]

    # ------------------------------------------------------------------------- API

    def update(
        self, now_s: float, samples: Mapping[Wheel, tuple[int, float, float] | None]
    ) -> UpdateOutcome:
        """Feed the cycle's latest wheel feedback; fuse a twist measurement when one is ready.

        :param now_s: the loop's current time, s (same time base as the samples' stamps).
        :param samples: per wheel ``(position_counts, velocity_radps, stamp_s)`` (for example a
            :class:`WheelSample`), or None when that wheel has nothing new.
        """
        first_stamps: list[float] = []
        limit_s = now_s + _FUTURE_TOLERANCE_S
        for i, wheel in enumerate(WHEEL_ORDER):
            sample = samples.get(wheel)
            if sample is None:
                continue
            counts, _velocity, stamp_s = sample
            if not stamp_s <= limit_s:  # also catches NaN
                self._future += 1
                continue
            tracker = self._trackers[i]
            previous_s = tracker.last_stamp_s
            delta_rad = tracker.advance(counts, stamp_s)
            if delta_rad is None:
                event = tracker.last_event
                if event is EncoderEvent.RESYNC_JUMP or event is EncoderEvent.RESYNC_GAP:
                    self._pend_has[i] = False  # its rotation in the gap is unknown
                elif event is EncoderEvent.PRIMED and self._time_s is None:
                    first_stamps.append(stamp_s)
                continue
            if self._pend_has[i]:
                self._pend_delta[i] += delta_rad
            else:
                self._pend_has[i] = True
                self._pend_delta[i] = delta_rad
                self._pend_start[i] = previous_s
            self._pend_end[i] = stamp_s
        if self._time_s is None:
            if first_stamps:
                self._time_s = sum(first_stamps) / len(first_stamps)
            return UpdateOutcome.NO_MEASUREMENT
        if not self._measurement_ready():
            return UpdateOutcome.NO_MEASUREMENT
        return self._wheel_measurement()

    def update_yaw_rate(
        self, stamp_s: float, yaw_rate_radps: float, variance_radps2: float | None = None
    ) -> bool:
        """Fuse an IMU yaw rate (rad/s, CCW positive); returns False when it was not fused.

        It measures the twist held since the latest wheel measurement.  A rate before the
        filter started, older than ``max_sample_interval_s``, non-finite, or failing the
        ``imu_gate_chi2`` test is refused and counted (after ``max_consecutive_rejections``
        refusals in a row one is taken, so a diverged twist can recover).

        :param variance_radps2: the rate's variance, (rad/s)^2; default
            ``imu_yaw_rate_noise_radps^2``.
        """
        cfg = self._cfg
        var = cfg.imu_yaw_rate_noise_radps**2 if variance_radps2 is None else variance_radps2
        if (
            self._time_s is None
            or not math.isfinite(yaw_rate_radps)
            or not (math.isfinite(var) and var > 0.0)
            or not stamp_s >= self._time_s - cfg.max_sample_interval_s
        ):
            self._imu_rejected += 1
            return False
        d2 = self._ekf.yaw_rate_d2(yaw_rate_radps, var)
        if d2 > cfg.imu_gate_chi2:
            self._imu_consecutive_rejections += 1
            if self._imu_consecutive_rejections <= cfg.max_consecutive_rejections:
                self._imu_rejected += 1
                return False
            var *= d2 / cfg.imu_gate_chi2
        saved = self._save()
        self._ekf.update_yaw_rate(yaw_rate_radps, var)
        if not self._ekf.is_finite():
            self._restore(saved)
            self._imu_rejected += 1
            return False
        self._imu_consecutive_rejections = 0
        self._imu_accepted += 1
        return True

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
        return OdometrySnapshot(
            stamp_s=self._time_s if self._time_s is not None else 0.0,
            frame_id=self._cfg.frame_id,
            child_frame_id=self._cfg.child_frame_id,
            pose=ekf.pose,
            twist=ekf.twist,
            pose_covariance=tuple(pose_cov),
            twist_covariance=tuple(twist_cov),
            counters=self.counters,
            suspected_slip_wheel=self.suspected_slip_wheel,
            initialized=self._time_s is not None,
        )

    def reset(self, pose: Pose2D | None = None) -> None:
        """Re-anchor the pose (default: the odom origin) with a tiny variance.

        The twist, its covariance, the encoder references and the counters are kept, so the
        next update continues from the robot's current motion.
        """
        self._ekf.set_pose(pose or Pose2D.origin(), (_INITIAL_POSE_VARIANCE,) * 3)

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
        """Form the twist measurement from the pending deltas, gate it, update, then predict."""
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
            dt_i = self._pend_end[i] - self._pend_start[i]
            rate = self._pend_delta[i] / dt_i
            omega_l[i] = rate
            # Docs M2: contact noise (white over the interval), quantization, stamp noise.
            var_l[i] = self._wheel_var * (self._period_s / dt_i) + (
                self._quant_var[i] + self._stamp_var2 * rate * rate
            ) / (dt_i * dt_i)
            end_sum += self._pend_end[i]
            used += 1
        assert self._time_s is not None
        t_meas = end_sum / used
        dt_s = t_meas - self._time_s

        saved = self._save()
        omega: _Vec4 = (omega_l[0], omega_l[1], omega_l[2], omega_l[3])
        var: _Vec4 = (var_l[0], var_l[1], var_l[2], var_l[3])
        outcome = self._gate_and_update(omega, var, missing)
        if dt_s > 0.0:
            self._track_acceleration(dt_s)
            self._ekf.predict(dt_s, self._process_noise(dt_s))
            self._time_s = t_meas
        if not self._ekf.is_finite():
            self._restore(saved)
            self._faults += 1
        return outcome

    def _measure(self, m: _Rows, omega: _Vec4, var: _Vec4) -> TwistInnovation:
        """Twist ``z = M omega`` with ``R = M diag(var) M^T + floor`` against the prior (M1).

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
            c0 * c0 * v0 + c1 * c1 * v1 + c2 * c2 * v2 + c3 * c3 * v3 + floor,
        )
        return self._ekf.twist_innovation(z, r)

    def _gate_and_update(self, omega: _Vec4, var: _Vec4, missing: int | None) -> UpdateOutcome:
        """The slip and innovation gates (docs, "Gating") and the update they allow."""
        cfg = self._cfg
        slip = False
        if missing is None:
            # The slip residual (I - T T+) omega of MecanumKinematics.slip_residual_vector is
            # n n^T omega for four wheels (rank 1): its chi-square is (n.omega)^2 / (n^T V n).
            n0, n1, n2, n3 = self._null
            w0, w1, w2, w3 = omega
            s = n0 * w0 + n1 * w1 + n2 * w2 + n3 * w3
            self._last_slip = s
            v0, v1, v2, v3 = var
            s_var = n0 * n0 * v0 + n1 * n1 * v1 + n2 * n2 * v2 + n3 * n3 * v3
            self._last_slip_d2 = s * s / s_var
            slip = self._last_slip_d2 > cfg.slip_gate_chi2
            innov = self._measure(self._m_full, omega, var)
        else:
            self._three_wheel += 1
            innov = self._measure(self._m_excl[missing], omega, var)

        excluded: int | None = None
        if slip:
            # Re-solve with each wheel left out; the three others determine the twist.  The one
            # closest to the prior (which holds the IMU's yaw rate, when fused) is the slipper.
            best = innov
            for i in range(4):
                cand = self._measure(self._m_excl[i], omega, var)
                if excluded is None or cand.d2 < best.d2:
                    best, excluded = cand, i
            innov = best
            assert excluded is not None
            self._exclusions[excluded] += 1
            self._suspect = excluded
            self._clean_updates = 0
        elif missing is None:
            self._clean_updates += 1
            if self._clean_updates >= _SUSPECT_CLEAR_UPDATES:
                self._suspect = None
        self._last_innovation_d2 = innov.d2

        if innov.d2 <= cfg.innovation_gate_chi2:
            self._ekf.update_twist(innov)
            self._consecutive_rejections = 0
            self._accepted += 1
            return UpdateOutcome.ACCEPTED if excluded is None else UpdateOutcome.EXCLUDED_WHEEL
        # A three-wheel measurement through the wheel that was just slipping has nothing left
        # to check it with: refuse it rather than let it pull the twist.
        through_suspect = missing is not None and self._suspect not in (None, missing)
        moderate = innov.d2 <= cfg.reject_gate_chi2 and not through_suspect
        if (
            moderate or self._consecutive_rejections >= cfg.max_consecutive_rejections
        ) and math.isfinite(innov.d2):
            # Inflating R by d2/gate brings the innovation back onto the gate (docs G3).
            self._ekf.update_twist(innov, innov.d2 / cfg.innovation_gate_chi2)
            self._consecutive_rejections = 0
            self._downweighted += 1
            return UpdateOutcome.DOWNWEIGHTED
        self._consecutive_rejections += 1
        self._rejected += 1
        return UpdateOutcome.REJECTED

    def _track_acceleration(self, dt_s: float) -> None:
        """Estimate the acceleration from a low-passed twist (scales Q, docs Q2).

        Differentiating the low-passed twist instead of the raw one keeps the measurement noise
        (about sigma_R / dt per step) out of the acceleration estimate.
        """
        vx, vy, wz = self._ekf.twist_values()
        alpha = dt_s / (_ACCEL_TIME_CONSTANT_S + dt_s)
        lp = self._twist_lp
        acc = self._accel
        change_x = alpha * (vx - lp[0])
        change_y = alpha * (vy - lp[1])
        change_w = alpha * (wz - lp[2])
        lp[0] += change_x
        lp[1] += change_y
        lp[2] += change_w
        acc[0] = abs(change_x) / dt_s
        acc[1] = abs(change_y) / dt_s
        acc[2] = abs(change_w) / dt_s
        self._twist_last = (vx, vy, wz)

    def _process_noise(self, dt_s: float) -> tuple[float, float, float, float, float, float]:
        """The six process-noise variances over ``dt_s`` (docs Q1-Q2); never zero."""
        cfg = self._cfg
        vx, vy, wz = self._twist_last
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
        acc = self._accel
        q_lin = cfg.linear_accel_noise_mps2**2 * dt_s
        q_vx = q_lin + (g_dt * acc[0]) ** 2
        q_vy = q_lin + (g_dt * acc[1]) ** 2
        q_wz = cfg.angular_accel_noise_radps2**2 * dt_s + (g_dt * acc[2]) ** 2
        return (q_pos, q_pos, q_th, q_vx, q_vy, q_wz)

    def _save(self) -> tuple[FloatArray, FloatArray]:
        return self._ekf.copy_state()

    def _restore(self, saved: tuple[FloatArray, FloatArray]) -> None:
        self._ekf.set_state(saved[0], saved[1])
