"""The odometry filter end to end: encoder feedback in, pose, twist and covariances out.

A small exact wheel model drives it: the true twist through inverse kinematics, integrated into
each wheel's angle, read as floor-quantized int32 counts in the board's sign (starting near
+2^31 so every counter wraps).  The truth is the same twist integrated exactly in SE(2).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mecanum_drive.config import RobotConfig, load_config
from mecanum_drive.core.kinematics import kinematics_from_config
from mecanum_drive.core.se2 import Pose2D, Twist, integrate, wrap_angle
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import ConfigError
from mecanum_drive.odometry.encoders import to_int32
from mecanum_drive.odometry.estimator import Odometry, OdometrySnapshot, UpdateOutcome, WheelSample

DT = 0.01
FL, FR, RL, RR = WHEEL_ORDER

TwistFn = Callable[[float], tuple[float, float, float]]


class FakeWheels:
    """Exact encoder readings of the four wheels, with optional extra spin (slip) per wheel."""

    def __init__(self, config: RobotConfig, odom: Odometry) -> None:
        self.jac = odom.kinematics.inverse_jacobian
        self.cpr = [c.counts_per_wheel_rad for _, c in config.wheels.items()]
        self.sign = [c.direction for _, c in config.wheels.items()]
        self.angle = [0.0] * 4
        self.offset = [(1 << 31) - 50_000 * (i + 1) for i in range(4)]
        self.truth = Pose2D.origin()

    def step(self, twist: tuple[float, float, float], dt: float, spin: Sequence[float]) -> None:
        omega = self.jac @ np.array(twist)
        for i in range(4):
            self.angle[i] += (float(omega[i]) + spin[i]) * dt
        self.truth = integrate(self.truth, Twist(*twist), dt)

    def counts(self, i: int) -> int:
        return to_int32(math.floor(self.sign[i] * self.angle[i] * self.cpr[i]) + self.offset[i])

    def reboot(self, i: int) -> None:
        """The board restarts: its counter reads 0 now."""
        self.offset[i] = -math.floor(self.sign[i] * self.angle[i] * self.cpr[i])


def drive(
    odom: Odometry,
    wheels: FakeWheels,
    twist: TwistFn,
    duration_s: float,
    *,
    t0: float = 0.0,
    spin: Callable[[float], Sequence[float]] = lambda _t: (0.0, 0.0, 0.0, 0.0),
    drop: Callable[[float, Wheel], bool] = lambda _t, _w: False,
    yaw_rate: bool = False,
    before: Callable[[float], None] = lambda _t: None,
) -> list[UpdateOutcome]:
    """Run the loop at 100 Hz from ``t0``: move, then hand the odometry one sample per wheel."""
    outcomes = []
    steps = round(duration_s / DT)
    for k in range(1, steps + 1):
        t = t0 + k * DT
        before(t)
        tw = twist(t)
        wheels.step(tw, DT, spin(t))
        samples: dict[Wheel, tuple[int, float, float] | None] = {
            w: None if drop(t, w) else WheelSample(wheels.counts(i), 0.0, t)
            for i, w in enumerate(WHEEL_ORDER)
        }
        if yaw_rate:
            odom.update_yaw_rate(t, tw[2])
        outcomes.append(odom.update(t, samples))
    return outcomes


def _const(vx: float, vy: float, wz: float) -> TwistFn:
    return lambda _t: (vx, vy, wz)


def _pose_error(odom: Odometry, truth: Pose2D) -> tuple[float, float]:
    pose = odom.pose
    return (
        math.hypot(pose.x - truth.x, pose.y - truth.y),
        abs(wrap_angle(pose.theta - truth.theta)),
    )


@pytest.fixture
def odom(robot_config: RobotConfig) -> Odometry:
    return Odometry.from_config(robot_config)


@pytest.fixture
def wheels(robot_config: RobotConfig, odom: Odometry) -> FakeWheels:
    return FakeWheels(robot_config, odom)


def _prime(odom: Odometry, wheels: FakeWheels) -> None:
    """One sample per wheel at t = 0: the filter starts there."""
    odom.update(0.0, {w: (wheels.counts(i), 0.0, 0.0) for i, w in enumerate(WHEEL_ORDER)})


# ------------------------------------------------------------------ tracking the truth


def test_odometry_follows_an_arc_exactly(odom: Odometry, wheels: FakeWheels) -> None:
    # vx = 0.5 m/s, vy = 0.2 m/s, wz = 0.4 rad/s for 6 s: a holonomic arc through the int32 wrap.
    _prime(odom, wheels)
    outcomes = drive(odom, wheels, _const(0.5, 0.2, 0.4), 6.0)
    assert set(outcomes) == {UpdateOutcome.ACCEPTED}
    pos_err, yaw_err = _pose_error(odom, wheels.truth)
    # Expected: quantization only (1 count = 1.1e-4 rad of wheel = 8 um of travel) -> < 1 mm.
    assert pos_err < 1e-3
    assert yaw_err < 1e-3
    twist = odom.twist
    assert (twist.vx, twist.vy, twist.wz) == pytest.approx((0.5, 0.2, 0.4), abs=0.01)


def test_odometry_late_frames_reaching_the_host_back_to_back_lose_no_motion(
    odom: Odometry, wheels: FakeWheels
) -> None:
    # Every 5th cycle front_left's frame is stamped 9.9 ms late, so it and the next one come
    # 0.1 ms apart (a sender or reader that fell behind).  Their motion is still motion.
    _prime(odom, wheels)
    for k in range(1, 301):
        t = k * DT
        wheels.step((0.1, 0.0, 1.0), DT, (0.0, 0.0, 0.0, 0.0))
        late = 0.0099 if k % 5 == 0 else 0.0
        samples = {
            w: WheelSample(wheels.counts(i), 0.0, t + (late if w is FL else 0.0))
            for i, w in enumerate(WHEEL_ORDER)
        }
        odom.update(t, samples)
    assert odom.counters.encoder_resyncs == 0
    pos_err, yaw_err = _pose_error(odom, wheels.truth)
    assert yaw_err < 0.02  # of 3 rad turned
    assert pos_err < 0.01


def test_odometry_missed_frame_waits_for_the_late_wheel(odom: Odometry, wheels: FakeWheels) -> None:
    _prime(odom, wheels)
    # front_right loses every 7th frame: its next delta spans two periods.
    outcomes = drive(
        odom,
        wheels,
        _const(0.6, -0.3, 0.5),
        4.0,
        drop=lambda t, w: w is FR and round(t / DT) % 7 == 0,
    )
    assert UpdateOutcome.NO_MEASUREMENT in outcomes  # waited one cycle for it
    assert odom.counters.three_wheel_updates == 0
    pos_err, yaw_err = _pose_error(odom, wheels.truth)
    assert pos_err < 2e-3
    assert yaw_err < 2e-3


def test_odometry_silent_wheel_falls_back_to_three_wheels(
    odom: Odometry, wheels: FakeWheels
) -> None:
    _prime(odom, wheels)
    drive(odom, wheels, _const(0.4, 0.3, -0.6), 3.0, drop=lambda t, w: w is RL and t > 1.0)
    assert odom.counters.three_wheel_updates > 150
    pos_err, yaw_err = _pose_error(odom, wheels.truth)
    assert pos_err < 5e-3
    assert yaw_err < 5e-3


def test_odometry_board_reboot_resyncs(odom: Odometry, wheels: FakeWheels) -> None:
    _prime(odom, wheels)
    drive(odom, wheels, _const(0.5, 0.0, 0.3), 1.0)
    wheels.reboot(1)  # front_right's counter restarts at 0 while driving
    drive(odom, wheels, _const(0.5, 0.0, 0.3), 2.0, t0=1.0)
    assert odom.counters.encoder_resyncs == 1
    pos_err, yaw_err = _pose_error(odom, wheels.truth)
    # The reboot costs front_right one interval; the other three carry it: error stays tiny.
    assert pos_err < 3e-3
    assert yaw_err < 3e-3


# ------------------------------------------------------------------ slip


@pytest.mark.parametrize("slipper", list(range(4)))
def test_odometry_slipping_wheel_is_excluded(
    odom: Odometry, wheels: FakeWheels, slipper: int
) -> None:
    # Driving forward at 0.5 m/s (6.6 rad/s per wheel); from 1 s to 2 s one wheel spins 8 rad/s
    # faster than the ground moves under it.  Plain forward kinematics would gain
    # r/4 * 8 rad/s * 1 s = 0.15 m along x (or y) and a heading error.
    _prime(odom, wheels)

    def spin(t: float) -> list[float]:
        extra = [0.0] * 4
        if 1.0 < t <= 2.0:
            extra[slipper] = 8.0
        return extra

    outcomes = drive(odom, wheels, _const(0.5, 0.0, 0.0), 1.0, spin=spin)
    assert set(outcomes) == {UpdateOutcome.ACCEPTED}  # consistent wheels: accepted
    during = drive(odom, wheels, _const(0.5, 0.0, 0.0), 1.0, t0=1.0, spin=spin)
    excluded = [o for o in during if o is UpdateOutcome.EXCLUDED_WHEEL]
    assert len(excluded) >= len(during) - 2  # the onset interval may be refused
    assert odom.suspected_slip_wheel is WHEEL_ORDER[slipper]
    assert odom.counters.exclusions_of(WHEEL_ORDER[slipper]) >= len(during) - 2
    drive(odom, wheels, _const(0.5, 0.0, 0.0), 1.0, t0=2.0, spin=spin)
    pos_err, yaw_err = _pose_error(odom, wheels.truth)
    assert pos_err < 5e-3
    assert yaw_err < 5e-3


def test_slip_statistic_uses_the_kinematic_slip_residual(
    odom: Odometry, wheels: FakeWheels
) -> None:
    # rear_left spins 3 rad/s beyond the rigid-body motion.  The filter's residual must be
    # MecanumKinematics.slip_residual_vector of the wheel rates it measured.
    _prime(odom, wheels)
    twist = (0.5, 0.0, 0.2)
    spin = (0.0, 0.0, 3.0, 0.0)
    drive(odom, wheels, _const(*twist), 0.5, spin=lambda _t: spin)
    rates = odom.kinematics.inverse_array(*twist) + np.array(spin)
    expected = odom.kinematics.slip_residual_vector(rates)
    assert np.allclose(odom.last_slip_residual, expected, atol=0.02)  # quantization
    assert np.linalg.norm(expected) == pytest.approx(1.5)  # 3 rad/s * |n_rl| = 3 * 0.5
    assert odom.last_slip_d2 > 100.0


@pytest.mark.parametrize("slipper", [FR, RL])
def test_odometry_with_imu_identifies_the_slipping_wheel(
    odom: Odometry, wheels: FakeWheels, slipper: Wheel
) -> None:
    # front_right and rear_left share their yaw signature (docs, "Gating"): their exclusions
    # give the same wz.  The IMU pins wz, the twist prior the rest.  Slip starts while turning.
    _prime(odom, wheels)
    i = WHEEL_ORDER.index(slipper)

    def spin(t: float) -> list[float]:
        extra = [0.0] * 4
        if t > 1.0:
            extra[i] = 5.0 * min(1.0, (t - 1.0) / 0.2)  # a 0.2 s onset
        return extra

    drive(odom, wheels, _const(0.3, 0.2, 0.6), 2.5, spin=spin, yaw_rate=True)
    assert odom.suspected_slip_wheel is slipper
    assert odom.counters.imu_accepted > 200
    pos_err, yaw_err = _pose_error(odom, wheels.truth)
    assert pos_err < 5e-3
    assert yaw_err < 3e-3


def test_odometry_abrupt_change_of_all_wheels_recovers(odom: Odometry, wheels: FakeWheels) -> None:
    # All four wheels jump together (a collision): no slip residual, but a huge innovation.
    # The filter may refuse a few, then takes it (down-weighted) and tracks the new twist.
    _prime(odom, wheels)
    drive(odom, wheels, _const(0.0, 0.0, 0.0), 0.5)
    outcomes = drive(odom, wheels, _const(1.0, 0.0, 0.0), 1.0, t0=0.5)
    assert UpdateOutcome.ACCEPTED in outcomes[-50:]
    assert odom.twist.vx == pytest.approx(1.0, abs=0.01)


# ------------------------------------------------------------------ process noise, covariance


def _pose_var(odom: Odometry) -> float:
    return float(odom.covariance[0, 0])


def test_odometry_standstill_covariance_grows_but_stays_bounded(
    odom: Odometry, wheels: FakeWheels
) -> None:
    _prime(odom, wheels)
    variances = []
    for minute in range(2):
        drive(odom, wheels, _const(0.0, 0.0, 0.0), 60.0, t0=60.0 * minute)
        variances.append(
            (_pose_var(odom), float(odom.covariance[2, 2]), float(odom.covariance[3, 3]))
        )
    (x1, th1, v1), (x2, th2, v2) = variances
    # Nonzero process noise at standstill: the pose variance keeps growing ...
    assert x2 > x1 > 0.0
    assert th2 > th1 > 0.0
    # ... slowly (floor 1e-4 m/sqrt(s): sigma = 1e-4 * sqrt(120) = 1.1 mm after two minutes) ...
    assert math.sqrt(x2) < 5e-3
    # ... while the twist variance settles where measurements hold it, above zero.
    assert v2 == pytest.approx(v1, rel=0.05)
    assert 0.0 < v2 < 1e-3
    assert odom.pose == Pose2D(0.0, 0.0, 0.0)


def test_odometry_process_noise_grows_with_speed(
    robot_config: RobotConfig,
) -> None:
    growth = []
    for vx in (0.0, 1.0):
        odom = Odometry.from_config(robot_config)
        wheels = FakeWheels(robot_config, odom)
        _prime(odom, wheels)
        drive(odom, wheels, _const(vx, 0.0, 0.0), 2.0)
        before = float(odom.covariance[1, 1])
        drive(odom, wheels, _const(vx, 0.0, 0.0), 1.0, t0=2.0)
        growth.append(float(odom.covariance[1, 1]) - before)
    assert growth[1] > 2.0 * growth[0] > 0.0


_settings = settings(max_examples=25, deadline=None)
_DEFAULT_CONFIG = load_config()  # hypothesis: no function-scoped fixture
_DEFAULT_CONFIG_IMU = dataclasses.replace(
    _DEFAULT_CONFIG,
    firmware=dataclasses.replace(_DEFAULT_CONFIG.firmware, imu_period_s=0.01),
)


@_settings
@given(
    segments=st.lists(
        st.tuples(
            st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-2, 2)),
            st.floats(0.05, 0.5),  # duration
            st.sampled_from([None, 0, 1, 2, 3]),  # slipping wheel
            st.floats(0.0, 0.5),  # drop probability
        ),
        min_size=3,
        max_size=10,
    ),
    imu=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_odometry_covariance_spd_over_random_runs(
    segments: list[tuple[tuple[float, float, float], float, int | None, float]],
    imu: bool,
    seed: int,
) -> None:
    rng = np.random.default_rng(seed)
    # With the IMU the filter carries the gyro bias (7 states, issue 15).
    robot_config = _DEFAULT_CONFIG_IMU if imu else _DEFAULT_CONFIG
    odom = Odometry.from_config(robot_config)
    wheels = FakeWheels(robot_config, odom)
    _prime(odom, wheels)
    t0 = 0.0
    for twist, duration, slipper, drop_p in segments:
        spin = [0.0] * 4
        if slipper is not None:
            spin[slipper] = 6.0
        drive(
            odom,
            wheels,
            _const(*twist),
            duration,
            t0=t0,
            spin=lambda _t, s=spin: s,  # type: ignore[misc]
            drop=lambda _t, _w, p=drop_p: bool(rng.uniform() < p),  # type: ignore[misc]
            yaw_rate=imu,
        )
        t0 += round(duration / DT) * DT
        p = np.array(odom.covariance)
        assert np.allclose(p, p.T, atol=1e-12)
        np.linalg.cholesky(p)  # raises unless positive definite
        assert -math.pi < odom.pose.theta <= math.pi
    assert odom.counters.numerical_faults == 0


# ------------------------------------------------------------------ snapshot, reset, API


def test_snapshot_layout_is_ros_row_major(
    odom: Odometry, wheels: FakeWheels, robot_config: RobotConfig
) -> None:
    _prime(odom, wheels)
    drive(odom, wheels, _const(0.5, 0.2, 0.7), 2.0)
    snap = odom.snapshot()
    p = np.array(odom.covariance)
    pc, tc = snap.pose_covariance, snap.twist_covariance
    assert len(pc) == 36
    assert len(tc) == 36
    assert all(isinstance(v, float) and math.isfinite(v) for v in pc + tc)
    # Pose: ROS (x, y, z, roll, pitch, yaw) = state (0, 1, -, -, -, 2), row-major.
    assert pc[0] == p[0, 0]
    assert pc[1] == p[0, 1]
    assert pc[5] == p[0, 2]  # row x, column yaw
    assert pc[6 * 5 + 0] == p[2, 0]  # row yaw, column x
    assert pc[6 * 5 + 5] == p[2, 2]
    # Twist: ROS (vx, vy, vz, wx, wy, wz) = state (3, 4, -, -, -, 5).
    assert tc[0] == p[3, 3]
    assert tc[1] == p[3, 4]
    assert tc[5] == p[3, 5]
    assert tc[35] == p[5, 5]
    unused = robot_config.odometry.unused_axis_variance
    for cov in (pc, tc):
        m = np.array(cov).reshape(6, 6)
        assert np.array_equal(m, m.T)
        for k in (2, 3, 4):
            assert m[k, k] == unused
            assert np.count_nonzero(m[k]) == 1
        assert m.max() < 1e300
        np.linalg.cholesky(m)
    assert snap.frame_id == "odom"
    assert snap.child_frame_id == "base_link"
    assert snap.stamp_s == pytest.approx(2.0)
    assert snap.initialized
    qx, qy, qz, qw = snap.orientation_quaternion
    assert (qx, qy) == (0.0, 0.0)
    assert 2.0 * math.atan2(qz, qw) == pytest.approx(snap.pose.theta)


def test_snapshot_is_frozen(odom: Odometry) -> None:
    snap = odom.snapshot()
    assert isinstance(snap, OdometrySnapshot)
    with pytest.raises(dataclasses.FrozenInstanceError):
        snap.stamp_s = 1.0  # type: ignore[misc]
    assert not snap.initialized


def test_reset_reanchors_pose_and_keeps_motion(odom: Odometry, wheels: FakeWheels) -> None:
    _prime(odom, wheels)
    drive(odom, wheels, _const(0.5, 0.0, 0.0), 1.0)
    odom.reset(Pose2D(1.0, 2.0, math.pi / 2))
    snap = odom.snapshot()
    assert snap.pose == Pose2D(1.0, 2.0, math.pi / 2)
    assert snap.pose_covariance[0] < 1e-6
    assert snap.twist.vx == pytest.approx(0.5, abs=0.01)
    # Driving on: 1 s more forward at 0.5 m/s, now heading +y from (1, 2).
    drive(odom, wheels, _const(0.5, 0.0, 0.0), 1.0, t0=1.0)
    assert odom.pose.x == pytest.approx(1.0, abs=2e-3)
    assert odom.pose.y == pytest.approx(2.5, abs=2e-3)
    odom.reset()
    assert odom.pose == Pose2D.origin()


def test_update_ignores_future_stamps_and_missing_keys(odom: Odometry, wheels: FakeWheels) -> None:
    assert odom.update(0.0, {}) is UpdateOutcome.NO_MEASUREMENT
    assert not odom.initialized
    assert odom.update(0.0, {FL: (0, 0.0, 5.0)}) is UpdateOutcome.NO_MEASUREMENT
    assert odom.counters.ignored_samples == 1
    assert not odom.initialized


def test_yaw_rate_fused_gated_and_refused_before_start(odom: Odometry, wheels: FakeWheels) -> None:
    assert not odom.update_yaw_rate(0.0, 0.0)  # filter not started
    _prime(odom, wheels)
    drive(odom, wheels, _const(0.0, 0.0, 0.5), 1.0)
    assert odom.update_yaw_rate(1.0, 0.5)
    assert not odom.update_yaw_rate(1.0, 5.0)  # 4.5 rad/s off: refused
    assert not odom.update_yaw_rate(1.0, math.nan)
    c = odom.counters
    assert c.imu_accepted == 1
    assert c.imu_rejected == 3


def test_from_config_rejects_inconsistent_gates(robot_config: RobotConfig) -> None:
    bad = robot_config.replace(
        odometry=dataclasses.replace(robot_config.odometry, reject_gate_chi2=5.0)
    )
    with pytest.raises(ConfigError, match="reject_gate_chi2"):
        Odometry.from_config(bad)


def test_from_config_uses_the_configured_kinematics(robot_config: RobotConfig) -> None:
    # One model of the robot: the odometry's is the command path's (kinematics_from_config),
    # per-wheel radius scales included.
    wheels = robot_config.wheels
    scaled = dataclasses.replace(wheels.rear_left, radius_scale=1.02)
    cfg = robot_config.replace(wheels=dataclasses.replace(wheels, rear_left=scaled))
    odom = Odometry.from_config(cfg)
    expected = kinematics_from_config(cfg)
    assert np.array_equal(odom.kinematics.inverse_jacobian, expected.inverse_jacobian)
    assert not np.array_equal(
        expected.inverse_jacobian, kinematics_from_config(robot_config).inverse_jacobian
    )


def test_filterpy_backend_gives_the_same_estimate(robot_config: RobotConfig) -> None:
    results = []
    for backend in ("numpy", "filterpy"):
        odom = Odometry.from_config(robot_config, backend=backend)
        wheels = FakeWheels(robot_config, odom)
        _prime(odom, wheels)
        drive(odom, wheels, _const(0.3, -0.4, 0.8), 2.0)
        results.append((np.array(odom.state), np.array(odom.covariance)))
    assert np.allclose(results[0][0], results[1][0], atol=1e-12)
    assert np.allclose(results[0][1], results[1][1], rtol=1e-8, atol=1e-18)
