"""Traction: the gripping wheels set the motion, a slipping wheel's encoder shows it, the body
coasts where no wheel holds it, and the rollers' lateral skid (issue 15, docs/sim.md)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from test_sim_frames import is_feedback
from test_sim_robot import Host, board_speeds_for

from mecanum_drive.config import RobotConfig, parse_config
from mecanum_drive.config.loader import default_config_path, load_yaml_file
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import ConfigError
from mecanum_drive.sim.faults import Slip
from mecanum_drive.sim.robot import SimulatedRobot
from mecanum_drive.sim.scenario import load_scenario, parse_scenario
from mecanum_drive.sim.traction import traction_map

REPO = Path(__file__).resolve().parents[2]
RL = WHEEL_ORDER.index(Wheel.REAR_LEFT)


@pytest.fixture
def cfg(robot_config: RobotConfig) -> RobotConfig:
    """The default robot without measurement noise (the truth is what is tested)."""
    return robot_config.replace(sim=dataclasses.replace(robot_config.sim, velocity_noise_radps=0.0))


def skid(cfg: RobotConfig, fraction: float) -> RobotConfig:
    return cfg.replace(sim=dataclasses.replace(cfg.sim, lateral_skid=fraction))


# ------------------------------------------------------------------ the map itself


@pytest.mark.parametrize(
    "traction",
    [(1, 1, 1, 1), (1, 1, 0.25, 1), (0, 1, 1, 1), (1, 1, 0.5, 0.1), (0.5, 0.2, 1, 0.7), (0.3,) * 4],
)
def test_traction_map_follows_wheels_that_agree_whatever_the_traction(
    robot_config: RobotConfig, traction: tuple[float, ...]
) -> None:
    # Rolling speeds of one rigid twist satisfy every constraint: each level reproduces it.
    jac = SimulatedRobot(robot_config).kinematics.inverse_jacobian
    tmap = traction_map(jac, np.array(traction, dtype=float), 0.2)
    twist = np.array([0.3, -0.2, 0.7])
    assert tmap.rolling_gain @ (jac @ twist) == pytest.approx(twist, abs=1e-12)
    assert not tmap.coasts


def test_traction_map_is_exactly_the_three_gripping_wheels(robot_config: RobotConfig) -> None:
    jac = SimulatedRobot(robot_config).kinematics.inverse_jacobian
    rolling = np.array([10.0, -3.0, 25.0, 4.0])  # the rear-left wheel disagrees wildly
    for fraction in (0.0, 0.25, 0.999):
        tmap = traction_map(jac, np.array([1.0, 1.0, fraction, 1.0]), 0.2)
        grip = [0, 1, 3]
        expected = np.linalg.solve(jac[grip], rolling[grip])
        assert tmap.rolling_gain @ rolling == pytest.approx(expected, abs=1e-12)
        assert tmap.rolling_gain[:, RL] == pytest.approx(np.zeros(3), abs=1e-12)


def test_traction_map_without_any_traction_coasts(robot_config: RobotConfig) -> None:
    jac = SimulatedRobot(robot_config).kinematics.inverse_jacobian
    tmap = traction_map(jac, np.zeros(4), 0.2)
    assert np.array_equal(tmap.rolling_gain, np.zeros((3, 4)))
    assert np.array_equal(tmap.coast_gain, np.eye(3))
    # Two gripping wheels leave one direction free: it keeps the last twist's part there.
    two = traction_map(jac, np.array([1.0, 1.0, 0.0, 0.0]), 0.2)
    assert two.coasts
    assert np.all(np.isfinite(two.rolling_gain))
    assert np.all(np.isfinite(two.coast_gain))


def test_traction_map_refuses_a_fraction_outside_zero_to_one(robot_config: RobotConfig) -> None:
    jac = SimulatedRobot(robot_config).kinematics.inverse_jacobian
    with pytest.raises(ValueError, match="traction"):
        traction_map(jac, np.array([1.0, 1.0, 1.5, 1.0]), 0.2)
    with pytest.raises(ValueError, match="traction"):
        traction_map(jac, np.array([1.0, math.nan, 1.0, 1.0]), 0.2)


# ------------------------------------------------------------------ the robot


def straight_drive(
    cfg: RobotConfig, slip: Slip | None = None, *, scenario: bool = False, until_s: float = 3.5
) -> Host:
    """0.5 m/s straight; ``slip`` from 1 s on, or the shipped wheel_slip scenario (rear_left
    at traction 0.25 spinning 30 % fast, from 1 s for 2 s)."""
    robot = SimulatedRobot(cfg)
    if slip is not None:
        robot.schedule(slip, 1.0)
    if scenario:
        robot.load_scenario(load_scenario(REPO / "config" / "scenarios" / "wheel_slip.yaml"))
    host = Host(robot, cfg)
    host.arm_all(0.001)
    host.command(0.01, board_speeds_for(robot.kinematics, cfg, 0.5, 0.0, 0.0))
    host.run(until_s)
    return host


def feedback_of(host: Host, node_id: int) -> list[bytes]:
    return [d for _, i, d in host.frames if is_feedback(i) and i & 0xF == node_id]


def test_robot_old_undetectable_slip_now_leaves_the_truth_with_the_gripping_wheels(
    cfg: RobotConfig,
) -> None:
    # Issue 15: driving straight at 0.5 m/s with Slip(rear_left, 0.25) for 2 s the old truth
    # (least squares over the ground speeds, the slipping corner braked) ended at (2.253 m,
    # 0.178 m, 22.9 deg) while all four encoders said straight.  Now the three gripping wheels
    # set the motion: straight, exactly as without slip, and what the encoders say (a stiff
    # speed loop holds the slipping wheel at its command: nothing slides).
    clean = straight_drive(cfg)
    slipped = straight_drive(cfg, Slip(Wheel.REAR_LEFT, ground_fraction=0.25, duration_s=2.0))
    truth = slipped.robot.truth()
    x_clean = clean.robot.truth().pose.x
    assert x_clean > 1.5
    assert truth.pose.x == pytest.approx(x_clean, abs=1e-9)
    assert truth.pose.y == pytest.approx(0.0, abs=1e-9)
    assert truth.pose.theta == pytest.approx(0.0, abs=1e-12)
    for wheel in WHEEL_ORDER:
        node = cfg.wheels[wheel].node_id
        assert feedback_of(slipped, node) == feedback_of(clean, node)


def test_robot_shipped_wheel_slip_scenario_spins_only_the_slipping_encoder(
    cfg: RobotConfig,
) -> None:
    # config/scenarios/wheel_slip.yaml: the rear-left wheel spins 30 % fast on its patch.  The
    # truth still follows the three gripping wheels (straight, as without slip); the rear-left
    # encoder alone shows the disagreement, the host's to find.  (Checked before the slip
    # ends: when the wheel grips again it still turns fast for a few time constants, and the
    # four gripping wheels then disagree: a small jolt, least squares over all four.)
    clean = straight_drive(cfg, until_s=2.9)
    spun = straight_drive(cfg, scenario=True, until_s=2.9)
    truth = spun.robot.truth()
    pose, clean_pose = truth.pose, clean.robot.truth().pose
    assert (pose.x, pose.y, pose.theta) == pytest.approx(
        (clean_pose.x, clean_pose.y, clean_pose.theta), abs=1e-9
    )
    for wheel in WHEEL_ORDER:
        node = cfg.wheels[wheel].node_id
        same = feedback_of(spun, node) == feedback_of(clean, node)
        assert same is (wheel is not Wheel.REAR_LEFT)
    rl_clean = clean.robot.truth().wheels[RL].angle_rad
    # 1.9 s at 30 % over 0.5 m/s / 0.0762 m = 6.56 rad/s: about 3.74 rad more.
    assert truth.wheels[RL].angle_rad - rl_clean == pytest.approx(0.3 * 1.9 * 6.562, rel=0.02)


def test_robot_spinning_wheel_shows_its_slip_in_its_encoder(cfg: RobotConfig) -> None:
    # The rear-left wheel spins 30 % faster than the others on its slippery patch: the body
    # follows the three gripping wheels, the rear-left encoder turns with its motor and its
    # ground speed (the roll that would follow the body) is what the others imply.
    robot = SimulatedRobot(cfg)
    robot.schedule(Slip(Wheel.REAR_LEFT, ground_fraction=0.25, spin=0.3), 0.0)
    host = Host(robot, cfg)
    host.arm_all(0.001)
    host.command(0.01, board_speeds_for(robot.kinematics, cfg, 0.5, 0.0, 0.0))
    host.run(1.0)
    truth = robot.truth()
    assert truth.twist.as_tuple() == pytest.approx((0.5, 0.0, 0.0), abs=1e-3)
    rl = truth.wheels[RL]
    assert rl.speed_radps == pytest.approx(1.3 * rl.ground_speed_radps, rel=1e-3)
    assert rl.target_radps == pytest.approx(rl.ground_speed_radps, rel=1e-3)
    assert rl.angle_rad > 1.25 * truth.wheels[0].angle_rad


def test_robot_without_any_traction_coasts_and_never_goes_nan(cfg: RobotConfig) -> None:
    robot = SimulatedRobot(cfg)
    host = Host(robot, cfg)
    host.arm_all(0.001)
    host.command(0.01, board_speeds_for(robot.kinematics, cfg, 0.4, 0.2, 0.5))
    host.run(0.5)
    before = robot.truth().twist
    for wheel in WHEEL_ORDER:
        robot.inject(Slip(wheel, ground_fraction=0.0, duration_s=0.5))
    host.command(0.5, dict.fromkeys(WHEEL_ORDER, 0.0))  # the wheels stop: the body slides on
    host.run(0.9)
    during = robot.truth()
    assert during.twist.as_tuple() == pytest.approx(before.as_tuple(), abs=1e-9)
    assert all(math.isfinite(v) for v in (during.pose.x, during.pose.y, during.pose.theta))
    host.run(1.5)  # traction back: the stopped wheels hold the body
    assert robot.truth().twist.as_tuple() == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_robot_lateral_skid_shortens_only_the_strafe(cfg: RobotConfig) -> None:
    def drive(c: RobotConfig, vx: float, vy: float) -> tuple[float, float, float]:
        robot = SimulatedRobot(c)
        host = Host(robot, c)
        host.arm_all(0.001)
        host.command(0.01, board_speeds_for(robot.kinematics, c, vx, vy, 0.0))
        host.run(2.0)
        pose = robot.truth().pose
        return pose.x, pose.y, pose.theta

    x0, y0, _ = drive(cfg, 0.0, 0.5)
    x1, y1, th1 = drive(skid(cfg, 0.12), 0.0, 0.5)
    assert y1 == pytest.approx(0.88 * y0, abs=1e-9)  # strafing 12 % short
    assert (x1, th1) == pytest.approx((x0, 0.0), abs=1e-9)
    forward = drive(cfg, 0.5, 0.0)
    assert drive(skid(cfg, 0.12), 0.5, 0.0) == pytest.approx(forward, abs=1e-12)


def test_config_lateral_skid_is_bounded_and_named() -> None:
    data = load_yaml_file(default_config_path())
    assert isinstance(data, dict)
    assert parse_config(data).sim.lateral_skid == 0.0
    data["sim"]["lateral_skid"] = 0.6
    with pytest.raises(ConfigError, match=r"sim\.lateral_skid"):
        parse_config(data)


def test_scenario_slip_spin_is_validated_with_its_key() -> None:
    event = {"at_s": 1, "fault": "slip", "wheel": "rear_left", "ground_fraction": 0.25}
    ok = parse_scenario({"events": [{**event, "spin": 0.3}]})
    assert ok.events[0].fault == Slip(Wheel.REAR_LEFT, ground_fraction=0.25, spin=0.3)
    with pytest.raises(ConfigError, match=r"events\[0\]\.spin"):
        parse_scenario({"events": [{**event, "spin": -0.1}]})
