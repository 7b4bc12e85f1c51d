"""The filter on board-timed displacements, the gyro bias, the IMU winning on yaw rate, and
absolute poses fused at their time (issue 15, docs/odometry.md N4, E7-E8, I1-I3, P1-P4)."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest

from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Pose2D, Twist, integrate, wrap_angle
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.odometry.estimator import Odometry, PoseOutcome, WheelSample
from tests.odometry.test_odometry import DT, FakeWheels, _const, _pose_error, _prime, drive

FL, FR, RL, RR = WHEEL_ORDER
ONE_DEG = math.radians(1.0)


def _with_imu(config: RobotConfig) -> RobotConfig:
    return dataclasses.replace(
        config, firmware=dataclasses.replace(config.firmware, imu_period_s=0.01)
    )


# ------------------------------------------------------------------ N4: the board's interval


def _late_frames_run(config: RobotConfig, *, board_times: bool) -> Odometry:
    """Straight at 0.5 m/s; every 7th frame of rear_left reaches the host 6 ms late (its host
    stamp is late, its board time on schedule).  Each board's clock has its own origin."""
    odom = Odometry.from_config(config)
    wheels = FakeWheels(config, odom)
    origin = (100.0, 2.5, -7.0, 0.001)  # board clocks: one time base per board
    for k in range(0, 301):
        t = k * DT
        if k:
            wheels.step((0.5, 0.0, 0.0), DT, (0.0, 0.0, 0.0, 0.0))
        samples: dict[Wheel, WheelSample | None] = {}
        for i, w in enumerate(WHEEL_ORDER):
            late = 0.006 if (w is RL and k % 7 == 3) else 0.0
            board = origin[i] + t if board_times else None
            samples[w] = WheelSample(wheels.counts(i), 0.0, t + late, board)
        odom.update(t + 0.008, samples)
    return odom


def test_odometry_late_frame_is_not_slip_with_board_times(robot_config: RobotConfig) -> None:
    # With host stamps the late frame's interval is 16 ms for 10 ms of rotation (the wheel looks
    # 37 % slow, then 2.5x fast on the next one): the slip gate fires on every late frame.
    host = _late_frames_run(robot_config, board_times=False)
    assert host.counters.exclusions_of(RL) > 20
    # With the board's own sample times the intervals are the true 10 ms: no slip, and the
    # pose is the straight line (3 m in x).
    board = _late_frames_run(robot_config, board_times=True)
    assert board.counters.wheel_exclusions == (0, 0, 0, 0)
    assert board.counters.updates_downweighted == 0
    assert board.pose.x == pytest.approx(1.5, abs=2e-3)
    assert abs(board.pose.y) < 1e-3
    assert abs(board.pose.theta) < 1e-3


def test_encoder_tracker_uses_the_board_interval(odom: Odometry) -> None:
    tracker = odom.encoders[0]
    tracker.advance(0, 1.000, 50.0)
    assert tracker.advance(100, 1.004, 50.010) is not None  # host 4 ms, board 10 ms
    assert tracker.last_interval_s == pytest.approx(0.010)
    # A board clock that steps back (its board rebooted) says nothing about the interval.
    assert tracker.advance(200, 1.014, 0.005) is None
    assert tracker.gap_resyncs == 1
    # Without board times the host stamps give the interval, as before.
    tracker.advance(300, 1.024)
    assert tracker.advance(400, 1.031) is not None
    assert tracker.last_interval_s == pytest.approx(0.007)


# ------------------------------------------------------------------ E7: the gyro bias


def test_odometry_learns_a_constant_gyro_bias_while_the_wheels_agree(
    robot_config: RobotConfig,
) -> None:
    # The gyro reads the true yaw rate + 0.02 rad/s (2 sigma of gyro_bias_initial_radps), the
    # wheels are exact; 20 s of arcs, turning both ways.  Without the bias state the filter
    # averages the offset into wz (the wheels' yaw rate weighs about 10x the IMU's): the heading
    # drifts by about 0.013 rad every 4 s.  With it the bias is learned within the first
    # seconds and the heading error stays where that transient left it.
    def run(config: RobotConfig) -> tuple[Odometry, list[float]]:
        odom = Odometry.from_config(config)
        wheels = FakeWheels(config, odom)
        _prime(odom, wheels)

        def twist(t: float) -> tuple[float, float, float]:
            return (0.4, 0.0, 0.5 if (t % 4.0) < 2.0 else -0.3)

        def imu(t: float) -> None:
            if t > DT:
                odom.update_yaw_rate(t - DT, twist(t - DT)[2] + 0.02)

        errors = []
        for seg in range(5):
            drive(odom, wheels, twist, 4.0, t0=4.0 * seg, before=imu)
            errors.append(_pose_error(odom, wheels.truth)[1])
        return odom, errors

    with_bias, errors = run(_with_imu(robot_config))
    bias = with_bias.gyro_bias_radps
    assert bias is not None
    assert bias == pytest.approx(0.02, abs=1e-3)
    assert with_bias.snapshot().gyro_bias_radps == bias
    assert with_bias.counters.imu_overrides == 0
    assert with_bias.counters.imu_accepted > 1900
    assert errors[0] < 0.01
    assert abs(errors[-1] - errors[0]) < 5e-4  # no drift once learned
    without, errors_without = run(robot_config)  # no IMU configured: six states, no bias
    assert without.gyro_bias_radps is None
    assert errors_without[-1] - errors_without[0] > 0.04


# ------------------------------------------------------------------ I1-I3: the IMU wins


@pytest.mark.parametrize("history_s", [1.0, 0.0])
def test_odometry_imu_wins_when_the_wheels_cannot_see_the_slip(
    robot_config: RobotConfig, history_s: float
) -> None:
    # The case: straight at 0.5 m/s, all four encoders agree with a straight drive (the
    # residual stays at noise), but the robot turns: 0.2 rad/s, 0.399 rad in 2 s.  A persistent,
    # self-consistent IMU reports it.  Before, the gate refused the IMU (in the closed
    # loop 184 samples, heading 0.006 rad; here on main the heading ends 0.079 rad off).  With
    # the history the window's rates are replayed (0.0008 rad off); without it the 5 rates of
    # the window are lost (0.2 rad/s * 0.05 s = 0.01 rad).
    config = _with_imu(robot_config)
    config = dataclasses.replace(
        config, odometry=dataclasses.replace(config.odometry, pose_history_s=history_s)
    )
    odom = Odometry.from_config(config)
    wheels = FakeWheels(config, odom)
    rng = random.Random(1)
    _prime(odom, wheels)
    truth = Pose2D.origin()
    for k in range(1, 201):
        t = k * DT
        wheels.step((0.5, 0.0, 0.0), DT, (0.0, 0.0, 0.0, 0.0))
        truth = integrate(truth, Twist(0.5, 0.0, 0.2), DT)
        odom.update_yaw_rate(t - 0.005, 0.2 + rng.gauss(0.0, 0.002))
        odom.update(t, {w: (wheels.counts(i), 0.0, t) for i, w in enumerate(WHEEL_ORDER)})
    assert truth.theta == pytest.approx(0.4, abs=2e-3)
    assert abs(wrap_angle(odom.pose.theta - truth.theta)) < ONE_DEG
    assert odom.imu_yaw_override
    assert odom.counters.imu_overrides == 1
    assert odom.counters.imu_rejected <= config.odometry.imu_override_samples


def test_odometry_slipping_wheel_named_by_the_imu_heading_below_one_degree(
    robot_config: RobotConfig,
) -> None:
    # The physics of issue 15: three gripping wheels set the motion (straight, 0.5 m/s), the
    # slipping rear_left wheel's ground contact follows only 25 % of its motor, so its encoder
    # turns 4x what the body's motion asks of it.  The four-wheel fit would turn the robot.
    config = _with_imu(robot_config)
    odom = Odometry.from_config(config)
    wheels = FakeWheels(config, odom)
    _prime(odom, wheels)
    i = WHEEL_ORDER.index(RL)
    omega_rl = float((odom.kinematics.inverse_jacobian @ np.array((0.5, 0.0, 0.0)))[i])

    def spin(t: float) -> list[float]:
        extra = [0.0] * 4
        if t > 0.5:
            extra[i] = 3.0 * omega_rl  # 4x in all
        return extra

    def imu(t: float) -> None:
        odom.update_yaw_rate(t - 0.005, 0.0)

    drive(odom, wheels, _const(0.5, 0.0, 0.0), 2.5, spin=spin, before=imu)
    pos_err, yaw_err = _pose_error(odom, wheels.truth)
    assert yaw_err < ONE_DEG
    assert pos_err < 0.01
    assert odom.suspected_slip_wheel is RL
    assert odom.counters.exclusions_of(RL) > 150


# ------------------------------------------------------------------ P1-P4: absolute poses


def _pose_run(config: RobotConfig, pose_at_s: float | None, until_s: float) -> Odometry:
    """A holonomic arc with an IMU; ``pose_at_s``: add the pose once the loop reached it."""
    odom = Odometry.from_config(config)
    wheels = FakeWheels(config, odom)
    rng = random.Random(3)
    _prime(odom, wheels)

    def spin(_t: float) -> list[float]:
        return [rng.gauss(0.0, 0.3) for _ in range(4)]  # contact noise

    def imu(t: float) -> None:
        odom.update_yaw_rate(t - 0.004, 0.3 + rng.gauss(0.0, 0.005))
        if pose_at_s is not None and abs(t - DT - pose_at_s) < 1e-9:
            _add(odom, pose_at_s)

    drive(odom, wheels, _const(0.4, 0.1, 0.3), until_s, spin=spin, before=imu)
    return odom


def _add(odom: Odometry, stamp_s: float) -> PoseOutcome:
    """Run B's pose: the one run A fused."""
    return odom.add_pose(stamp_s, _POSE_OF_RUN_A[0], _TAG_COVARIANCE)


#: A motion-capture pose: 2 mm and 2 mrad sigma.
_TAG_COVARIANCE = np.diag((4e-6, 4e-6, 4e-6)).tolist()


_POSE_OF_RUN_A: list[Pose2D] = []


def test_add_pose_100_ms_old_equals_fusing_it_on_time(robot_config: RobotConfig) -> None:
    config = _with_imu(robot_config)
    # Run A: the pose is fused when the loop is at its time (t = 1.0 s), then 100 ms more.
    a = _pose_run_capturing(config)
    # Run B: the same stream, the pose handed over 100 ms later with its stamp.
    b = _pose_run(config, None, 1.1)
    assert _add(b, 1.0) is PoseOutcome.ACCEPTED
    assert a.counters.poses_accepted == b.counters.poses_accepted == 1
    np.testing.assert_allclose(b.state, a.state, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(b.covariance, a.covariance, rtol=0.0, atol=1e-12)
    assert b.time_s == a.time_s
    # And the pose did pull the estimate (against the run without it).
    c = _pose_run(config, None, 1.1)
    assert math.hypot(a.pose.x - c.pose.x, a.pose.y - c.pose.y) > 5e-4


def _pose_run_capturing(config: RobotConfig) -> Odometry:
    """Run A, remembering the pose it fused so run B hands over the same one."""
    _POSE_OF_RUN_A.clear()
    odom = Odometry.from_config(config)
    wheels = FakeWheels(config, odom)
    rng = random.Random(3)
    _prime(odom, wheels)

    def spin(_t: float) -> list[float]:
        return [rng.gauss(0.0, 0.3) for _ in range(4)]

    def imu(t: float) -> None:
        odom.update_yaw_rate(t - 0.004, 0.3 + rng.gauss(0.0, 0.005))
        if abs(t - DT - 1.0) < 1e-9:
            assert odom.time_s == pytest.approx(1.0)
            # 3 mm, -2 mm and 3 mrad off the estimate.
            pose = Pose2D(odom.pose.x + 0.003, odom.pose.y - 0.002, odom.pose.theta + 0.003)
            _POSE_OF_RUN_A.append(pose)
            outcome = odom.add_pose(1.0, pose, _TAG_COVARIANCE)
            assert outcome is PoseOutcome.ACCEPTED

    drive(odom, wheels, _const(0.4, 0.1, 0.3), 1.1, spin=spin, before=imu)
    return odom


def test_add_pose_refusals_are_named_and_counted(odom: Odometry, wheels: FakeWheels) -> None:
    cov = np.diag((1e-4, 1e-4, 1e-4))
    assert odom.add_pose(0.0, Pose2D(0, 0, 0), cov) is PoseOutcome.NOT_INITIALIZED
    _prime(odom, wheels)
    drive(odom, wheels, _const(0.3, 0.0, 0.0), 2.0)
    now = 2.0
    here = odom.pose
    assert odom.add_pose(now, Pose2D(math.nan, 0, 0), cov) is PoseOutcome.NON_FINITE
    assert odom.add_pose(math.inf, here, cov) is PoseOutcome.NON_FINITE
    assert odom.add_pose(now, here, np.diag((1e-4, -1e-4, 1e-4))) is PoseOutcome.COVARIANCE
    assert odom.add_pose(now, here, [[1e-4, 1e-3, 0], [0, 1e-4, 0], [0, 0, 1e-4]]) is (
        PoseOutcome.COVARIANCE  # not symmetric
    )
    assert odom.add_pose(now, here, [1e-4, 0.0]) is PoseOutcome.COVARIANCE  # not 3 x 3
    assert odom.add_pose(now + 0.2, here, cov) is PoseOutcome.FUTURE
    assert odom.add_pose(now - 1.5, here, cov) is PoseOutcome.TOO_OLD
    far = Pose2D(here.x + 2.0, here.y, here.theta)
    assert odom.add_pose(now, far, cov) is PoseOutcome.INNOVATION
    before = odom.pose
    # Where the robot was 0.3 s ago (x = 0.3 m/s * 1.7 s), 2 mm to its left, 1 mm sigma.
    fix = np.diag((1e-6, 1e-6, 1e-6))
    assert odom.add_pose(now - 0.3, Pose2D(0.51, 0.002, 0.0), fix) is PoseOutcome.ACCEPTED
    c = odom.counters
    assert c.poses_accepted == 1
    for reason, count in (
        (PoseOutcome.NOT_INITIALIZED, 1),
        (PoseOutcome.NON_FINITE, 2),
        (PoseOutcome.COVARIANCE, 3),
        (PoseOutcome.FUTURE, 1),
        (PoseOutcome.TOO_OLD, 1),
        (PoseOutcome.INNOVATION, 1),
    ):
        assert c.rejections_of(reason) == count, reason
    # A refusal left the estimate alone; the accepted pose moved it towards +y.
    assert odom.pose.y > before.y + 5e-4


def test_reset_drops_the_pose_history(odom: Odometry, wheels: FakeWheels) -> None:
    _prime(odom, wheels)
    drive(odom, wheels, _const(0.3, 0.0, 0.0), 1.0)
    odom.reset()
    cov = np.diag((1e-4, 1e-4, 1e-4))
    assert odom.add_pose(0.9, Pose2D(0.0, 0.0, 0.0), cov) is PoseOutcome.TOO_OLD
    assert odom.add_pose(1.0, Pose2D(0.001, 0.0, 0.0), cov) is PoseOutcome.ACCEPTED


@pytest.fixture
def odom(robot_config: RobotConfig) -> Odometry:
    return Odometry.from_config(robot_config)


@pytest.fixture
def wheels(robot_config: RobotConfig, odom: Odometry) -> FakeWheels:
    return FakeWheels(robot_config, odom)


def test_feed_add_pose_answers_and_publishes_the_estimate(robot_config: RobotConfig) -> None:
    # The daemon's path (docs/api.md, add_pose): any thread, under the feed's filter lock; the
    # snapshot the server reads is refreshed when the pose was fused.
    from mecanum_drive.odometry.feed import OdometryFeed, odometry_to_dict

    odom = Odometry.from_config(robot_config)
    wheels = FakeWheels(robot_config, odom)
    feed = OdometryFeed(odom)
    cov = np.diag((1e-6, 1e-6, 1e-6)).tolist()
    assert feed.add_pose(0.0, Pose2D(0.0, 0.0, 0.0), cov) is PoseOutcome.NOT_INITIALIZED
    _prime(odom, wheels)
    drive(odom, wheels, _const(0.2, 0.0, 0.0), 0.5)
    assert feed.add_pose(0.5, Pose2D(0.1, 0.001, 0.0), cov) is PoseOutcome.ACCEPTED
    payload = odometry_to_dict(feed.snapshot())
    assert payload["counters"]["poses_accepted"] == 1
    assert payload["counters"]["pose_rejections"]["not_initialized"] == 1
    assert payload["pose"]["y"] > 2e-4
    assert payload["gyro_bias_radps"] is None
    assert payload["imu_yaw_override"] is False
