"""The simulated robot: exact ground truth, quantized encoders, determinism (explicit times)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from test_sim_frames import (
    ARM,
    IMU_YAW_RATE_ID,
    board_control,
    codec_with,
    is_feedback,
    parse_feedback,
    parse_imu,
    wheel_command,
)

from mecanum_drive.config import RobotConfig
from mecanum_drive.core.kinematics import MecanumKinematics
from mecanum_drive.core.se2 import wrap_angle
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.sim.faults import Slip
from mecanum_drive.sim.robot import SimulatedRobot

TAU_S = 0.03


@pytest.fixture
def cfg(robot_config: RobotConfig) -> RobotConfig:
    """The default robot, with an acceleration limit that never binds below 30 rad/s of
    speed error (so every wheel follows the same first-order response) and no noise."""
    sim = dataclasses.replace(
        robot_config.sim,
        motor_time_constant_s=TAU_S,
        max_wheel_accel_radps2=1000.0,
        velocity_noise_radps=0.0,
    )
    return robot_config.replace(sim=sim)


class Host:
    """Drives the robot with hand-written frames at 1 kHz steps, like a control loop would."""

    def __init__(self, robot: SimulatedRobot, cfg: RobotConfig) -> None:
        self.robot = robot
        self.cfg = cfg
        self.now = 0.0
        self.counter = 0
        self.frames: list[tuple[float, int, bytes]] = []
        self.board_speeds: dict[Wheel, float] = dict.fromkeys(WHEEL_ORDER, 0.0)
        self.send_period_s = 0.01
        self.next_send_s: float | None = None
        self._step = 0
        robot.start(0.0)

    def arm_all(self, at_s: float) -> None:
        self.run(at_s)
        self.robot.receive(at_s, *board_control(ARM, 0, None))

    def command(self, at_s: float, board_speeds: dict[Wheel, float]) -> None:
        """From ``at_s`` on, send these board-sign speeds every 10 ms."""
        self.run(at_s)
        self.board_speeds = dict(board_speeds)
        self.next_send_s = at_s
        self._send(at_s)

    def _send(self, t: float) -> None:
        for wheel in WHEEL_ORDER:
            node = self.cfg.wheels[wheel].node_id
            self.robot.receive(t, *wheel_command(node, self.board_speeds[wheel], self.counter))
        self.counter = (self.counter + 1) % 16
        assert self.next_send_s is not None
        self.next_send_s = t + self.send_period_s

    def run(self, until_s: float) -> None:
        while self.now < until_s:
            t = min(round((self._step + 1) * 0.001, 9), until_s)
            if self.next_send_s is not None and self.next_send_s <= t:
                self._send(self.next_send_s)
            for arbitration_id, data in self.robot.step(t):
                self.frames.append((t, arbitration_id, data))
            self.now = t
            if t == round((self._step + 1) * 0.001, 9):
                self._step += 1


def progress(u: float, tau: float = TAU_S) -> float:
    """S(u) = integral of the unit first-order step response: u - tau (1 - e^(-u/tau))."""
    return u - tau * (1.0 - math.exp(-u / tau))


def arc_pose(vx: float, vy: float, wz: float, s: float) -> tuple[float, float, float]:
    """Closed-form pose after moving along the body twist (vx, vy, wz) for 'time' s from the
    origin: theta = wz s, x = (vx sin th - vy (1 - cos th)) / wz, y = (vx (1 - cos th) +
    vy sin th) / wz."""
    th = wz * s
    return (
        (vx * math.sin(th) - vy * (1.0 - math.cos(th))) / wz,
        (vx * (1.0 - math.cos(th)) + vy * math.sin(th)) / wz,
        th,
    )


def board_speeds_for(
    kin: MecanumKinematics, cfg: RobotConfig, vx: float, vy: float, wz: float
) -> dict[Wheel, float]:
    """Board-sign wire speeds for a twist, on the 0.002 rad/s grid (so halving stays exact)."""
    wheel = kin.inverse_array(vx, vy, wz)
    return {
        w: round(cfg.wheels[w].direction * wheel[i] / 0.002) * 0.002
        for i, w in enumerate(WHEEL_ORDER)
    }


def test_robot_truth_matches_the_analytic_arc_for_a_first_order_profile(
    cfg: RobotConfig,
) -> None:
    # Every wheel starts from rest at t_c towards its target q_i: omega_i(t) = q_i s(t) with the
    # same s(t) = 1 - e^(-(t - t_c)/tau).  The body twist is then T s(t) with T = forward(q):
    # the robot moves along one arc, and the pose is the arc of T after the "time" S(t - t_c).
    robot = SimulatedRobot(cfg)
    host = Host(robot, cfg)
    kin = robot.kinematics
    speeds = board_speeds_for(kin, cfg, 0.3, 0.2, 0.8)
    t_c = 0.0105
    host.arm_all(0.002)
    host.command(t_c, speeds)
    wheel_q = np.array([cfg.wheels[w].direction * speeds[w] for w in WHEEL_ORDER])
    vx, vy, wz = kin.forward_array(wheel_q)
    for t in (0.05, 0.4, 1.0, 2.5):
        host.run(t)
        x, y, th = arc_pose(vx, vy, wz, progress(t - t_c))
        pose = robot.truth().pose
        assert pose.x == pytest.approx(x, abs=1e-9)
        assert pose.y == pytest.approx(y, abs=1e-9)
        assert pose.theta == pytest.approx(wrap_angle(th), abs=1e-9)
    truth = robot.truth()
    assert truth.time_s == 2.5
    s_now = 1.0 - math.exp(-(2.5 - t_c) / TAU_S)
    assert truth.twist.vx == pytest.approx(vx * s_now, abs=1e-9)
    assert truth.twist.wz == pytest.approx(wz * s_now, abs=1e-9)


def test_robot_truth_follows_a_reversal_exactly(cfg: RobotConfig) -> None:
    # Targets q until t1, then -q/2: s(t) = 1 - e^(-u/tau) until u1 = t1 - t_c, then
    # s = -1/2 + (s1 + 1/2) e^(-v/tau); S = S(u1) - v/2 + (s1 + 1/2) tau (1 - e^(-v/tau)).
    robot = SimulatedRobot(cfg)
    host = Host(robot, cfg)
    kin = robot.kinematics
    speeds = board_speeds_for(kin, cfg, -0.4, 0.3, -1.2)
    t_c, t1, t_end = 0.02, 0.6, 1.3
    host.arm_all(0.001)
    host.command(t_c, speeds)
    host.run(t1)
    host.command(t1, {w: -0.5 * v for w, v in speeds.items()})
    host.run(t_end)
    u1, v = t1 - t_c, t_end - t1
    s1 = 1.0 - math.exp(-u1 / TAU_S)
    s_total = progress(u1) - 0.5 * v + (s1 + 0.5) * TAU_S * (1.0 - math.exp(-v / TAU_S))
    wheel_q = np.array([cfg.wheels[w].direction * speeds[w] for w in WHEEL_ORDER])
    vx, vy, wz = kin.forward_array(wheel_q)
    x, y, th = arc_pose(vx, vy, wz, s_total)
    pose = robot.truth().pose
    assert (pose.x, pose.y) == pytest.approx((x, y), abs=1e-9)
    assert pose.theta == pytest.approx(wrap_angle(th), abs=1e-9)


def test_robot_encoders_are_the_quantized_integral_of_the_wheel_speeds(cfg: RobotConfig) -> None:
    robot = SimulatedRobot(cfg)
    host = Host(robot, cfg)
    speeds = board_speeds_for(robot.kinematics, cfg, 0.5, -0.2, 0.6)
    t_c = 0.0107
    host.arm_all(0.002)
    host.command(t_c, speeds)
    host.run(1.5)
    checked = 0
    for t, arbitration_id, data in host.frames:
        if not is_feedback(arbitration_id) or t < 0.2:
            continue
        fb = parse_feedback(arbitration_id, data)
        wheel = next(w for w, c in cfg.wheels.items() if c.node_id == fb.node)
        # Sampled at its jittered slot time, which lies in (t - 1 ms, t] for a frame returned
        # by step(t) at 1 ms steps; the count is monotonic, so it lies between both ends' counts.
        cpr = cfg.wheels[wheel].counts_per_wheel_rad
        q = speeds[wheel]
        lo = math.floor(q * progress(t - 0.001 - t_c) * cpr)
        hi = math.floor(q * progress(t - t_c) * cpr)
        assert min(lo, hi) <= fb.position_counts <= max(lo, hi)
        checked += 1
    assert checked > 4 * 100
    # And exactly, at the robot's own time, for every wheel:
    for wheel in WHEEL_ORDER:
        board = robot.board(wheel)
        cpr = cfg.wheels[wheel].counts_per_wheel_rad
        exact = speeds[wheel] * progress(1.5 - t_c)
        assert board.motor.angle_rad == pytest.approx(exact, abs=1e-9)
        assert board.motor.encoder_counts() == math.floor(exact * cpr)


def test_robot_feedback_carries_the_exact_sample_time_without_jitter(cfg: RobotConfig) -> None:
    cfg = cfg.replace(sim=dataclasses.replace(cfg.sim, feedback_jitter_s=0.0))
    robot = SimulatedRobot(cfg)
    host = Host(robot, cfg)
    speeds = board_speeds_for(robot.kinematics, cfg, 0.5, 0.0, 0.0)
    t_c = 0.0023
    host.arm_all(0.001)
    host.command(t_c, speeds)
    host.run(1.0)
    for t, arbitration_id, data in host.frames:
        if is_feedback(arbitration_id) and t > 0.1:
            fb = parse_feedback(arbitration_id, data)
            wheel = next(w for w, c in cfg.wheels.items() if c.node_id == fb.node)
            cpr = cfg.wheels[wheel].counts_per_wheel_rad
            assert fb.position_counts == math.floor(speeds[wheel] * progress(t - t_c) * cpr)


def test_robot_slip_on_all_wheels_alike_moves_as_the_wheels_roll(cfg: RobotConfig) -> None:
    # Issue 15: the same traction on every wheel weighs every roller constraint alike, so the
    # body moves as the (consistent) wheel speeds say, as on a uniformly slippery floor under
    # velocity-controlled wheels (the old model scaled the motion by the fraction instead).
    def drive(fraction: float | None) -> tuple[float, float, float, list[bytes]]:
        robot = SimulatedRobot(cfg)
        host = Host(robot, cfg)
        if fraction is not None:
            for wheel in WHEEL_ORDER:
                robot.schedule(Slip(wheel, ground_fraction=fraction), 0.0)
        host.arm_all(0.001)
        host.command(0.01, board_speeds_for(robot.kinematics, cfg, 0.4, 0.1, 0.0))
        host.run(1.0)
        feedback = [d for _, i, d in host.frames if is_feedback(i)]
        pose = robot.truth().pose
        return pose.x, pose.y, pose.theta, feedback

    x1, y1, _, fb1 = drive(None)
    x2, y2, th2, fb2 = drive(0.25)
    assert x1 > 0.2
    assert (x2, y2) == pytest.approx((x1, y1), abs=1e-9)
    assert th2 == pytest.approx(0.0, abs=1e-12)
    assert fb1 == fb2  # the encoders see the wheels turn exactly as without slip


def test_robot_one_slipping_wheel_leaves_the_motion_to_the_three_gripping(
    cfg: RobotConfig,
) -> None:
    # Issue 15: a wheel without traction no longer brakes its corner: the three gripping
    # wheels (rank 3) set the twist, exactly; it goes straight, as they all say.
    robot = SimulatedRobot(cfg)
    host = Host(robot, cfg)
    robot.schedule(Slip(Wheel.FRONT_LEFT, ground_fraction=0.0), 0.0)
    host.arm_all(0.001)
    host.command(0.01, board_speeds_for(robot.kinematics, cfg, 0.4, 0.0, 0.0))
    host.run(0.5)
    truth = robot.truth()
    rolling = np.array([w.speed_radps for w in truth.wheels])
    jac = robot.kinematics.inverse_jacobian
    expected = np.linalg.solve(jac[1:], rolling[1:])
    assert truth.twist.as_tuple() == pytest.approx(tuple(expected), abs=1e-12)
    assert truth.twist.wz == pytest.approx(0.0, abs=1e-12)
    assert truth.wheels[0].ground_fraction == 0.0


def test_robot_is_deterministic_for_a_seed(cfg: RobotConfig) -> None:
    noisy = cfg.replace(sim=dataclasses.replace(cfg.sim, velocity_noise_radps=0.01))

    def frames(seed: int) -> list[tuple[float, int, bytes]]:
        robot = SimulatedRobot(noisy, seed=seed)
        host = Host(robot, noisy)
        host.arm_all(0.001)
        host.command(0.01, board_speeds_for(robot.kinematics, noisy, 0.3, 0.0, 0.2))
        host.run(0.5)
        return host.frames

    assert frames(3) == frames(3)
    assert frames(3) != frames(4)


def test_robot_step_size_does_not_change_the_frames(cfg: RobotConfig) -> None:
    # The boards fire every timer at its own time: 1 ms steps and one 0.5 s step agree.
    fine = SimulatedRobot(cfg)
    coarse = SimulatedRobot(cfg)
    fine.start(0.0)
    coarse.start(0.0)
    out_fine = []
    for k in range(1, 501):
        out_fine.extend(fine.step(k * 0.001))
    out_coarse = coarse.step(0.5)
    assert [f.arbitration_id for f in out_fine] == [f.arbitration_id for f in out_coarse]
    assert out_fine == out_coarse


def test_robot_coalesce_keeps_only_the_newest_frame_per_id(cfg: RobotConfig) -> None:
    robot = SimulatedRobot(cfg)
    robot.start(0.0)
    frames = robot.step(0.0505, coalesce=True)  # fell 50 ms behind: 6 feedback slots per board
    ids = [f.arbitration_id for f in frames]
    assert len(ids) == len(set(ids)) == 8  # newest feedback + status of each of 4 boards
    assert robot.superseded_frames == 4 * 5


def test_robot_truth_sample_as_dict_is_plain_data(cfg: RobotConfig) -> None:
    robot = SimulatedRobot(cfg)
    robot.step(0.25)
    data = robot.truth().as_dict()
    assert data["t"] == 0.25
    assert set(data["wheels"]) == {w.value for w in WHEEL_ORDER}
    assert data["wheels"]["front_left"]["state"] == "IDLE"


def test_robot_before_start_has_no_time(cfg: RobotConfig) -> None:
    robot = SimulatedRobot(cfg)
    assert math.isnan(robot.start_s)
    with pytest.raises(RuntimeError, match="not started"):
        _ = robot.now_s
    robot.step(5.0)
    assert robot.started
    assert robot.start_s == 5.0


def test_robot_imu_measures_the_true_yaw_rate_plus_bias(cfg: RobotConfig) -> None:
    fw = dataclasses.replace(cfg.firmware, imu_period_s=0.005)
    sim = dataclasses.replace(cfg.sim, imu_noise_radps=0.0, imu_bias_radps=0.05)
    cfg = cfg.replace(firmware=fw, sim=sim)
    robot = SimulatedRobot(cfg)
    host = Host(robot, cfg)
    host.arm_all(0.001)
    host.command(0.01, board_speeds_for(robot.kinematics, cfg, 0.0, 0.0, 1.0))
    host.run(0.6)
    imu = [(t, parse_imu(i, d)) for t, i, d in host.frames if i == IMU_YAW_RATE_ID]
    assert len(imu) == 121  # 0, 5, ..., 600 ms
    assert [c for _, (c, _, _) in imu[:18]] == [k % 16 for k in range(18)]
    assert all(valid for _, (_, valid, _) in imu)
    assert imu[-1][1][2] == pytest.approx(robot.truth().twist.wz + 0.05, abs=0.00025)
    assert imu[0][1][2] == pytest.approx(0.05, abs=0.00025)  # at rest: the bias alone


def test_robot_imu_saturates_to_the_range_of_its_dbc(cfg: RobotConfig, tmp_path: Path) -> None:
    # The range comes from the DBC: narrowed there to +-0.5 rad/s, a 1 rad/s turn reads 0.5.
    codec = codec_with(tmp_path, {"[-16.3835|16.3835]": "[-0.5|0.5]"})
    fw = dataclasses.replace(cfg.firmware, imu_period_s=0.005)
    sim = dataclasses.replace(cfg.sim, imu_noise_radps=0.0)
    cfg = cfg.replace(firmware=fw, sim=sim)
    for sign in (1.0, -1.0):
        robot = SimulatedRobot(cfg, codec=codec)
        host = Host(robot, cfg)
        host.arm_all(0.001)
        host.command(0.01, board_speeds_for(robot.kinematics, cfg, 0.0, 0.0, sign * 1.0))
        host.run(0.6)
        assert robot.truth().twist.wz == pytest.approx(sign * 1.0, abs=1e-3)
        imu = [parse_imu(i, d) for _, i, d in host.frames if i == IMU_YAW_RATE_ID]
        assert imu[-1][2] == sign * 0.5


def test_robot_has_no_imu_unless_configured(cfg: RobotConfig) -> None:
    robot = SimulatedRobot(cfg)
    frames = robot.step(0.5)
    assert cfg.firmware.imu_period_s is None
    assert not [f for f in frames if f.arbitration_id == IMU_YAW_RATE_ID]


def test_robot_step_at_a_due_time_sends_what_is_due(cfg: RobotConfig) -> None:
    robot = SimulatedRobot(cfg)
    robot.start(0.0)
    first = robot.step(0.0)  # the first status of every board is due at power-up
    assert sorted(f.arbitration_id for f in first) == [0x30, 0x31, 0x32, 0x33]
    due = robot.next_event_s()
    assert 0.0 < due < cfg.sim.feedback_jitter_s  # the first (jittered) feedback
    assert robot.step(due)


def test_robot_frames_that_fell_due_while_catching_up_are_due_now(cfg: RobotConfig) -> None:
    # receive() and advance() bring the boards up to a later time; the frames that fell due
    # meanwhile wait for the next step() and must count as due.  (They did not: SimRunner, which
    # steps only when next_event_s() has come, sent nothing while the host's frames kept
    # arriving just after each board's event, and the boards looked dead to the host: "status
    # stale (0.358 s > 0.35 s)".)
    robot = SimulatedRobot(cfg)
    robot.start(0.0)
    robot.step(0.0)
    due = robot.next_event_s()
    robot.receive(due + 0.0002, *wheel_command(0, 0.0, 0))
    assert robot.next_event_s() <= robot.now_s
    frames = robot.step(robot.now_s)
    assert [f.arbitration_id for f in frames if is_feedback(f.arbitration_id)]
    assert robot.next_event_s() > robot.now_s  # nothing left once sent
    robot.advance(robot.next_event_s() + 0.0002)
    assert robot.next_event_s() <= robot.now_s
    assert robot.step(robot.now_s)


def test_robot_stepped_only_at_its_events_sends_the_same_frames(cfg: RobotConfig) -> None:
    # What SimRunner does when nothing is due: nothing.  The frames must not depend on it.
    commands = [(0.001, board_control(ARM, 0, None))] + [
        (0.01 * k, wheel_command(node, 3.0 + 0.5 * node, k % 16))
        for k in range(1, 60)
        for node in range(4)
    ]

    def run(at_events: bool) -> list[tuple[int, bytes]]:
        robot = SimulatedRobot(cfg)
        robot.start(0.0)
        out: list[tuple[int, bytes]] = []
        pending = list(commands)
        t = 0.0
        while t < 0.8:
            t_cmd = pending[0][0] if pending else math.inf
            t_next = robot.next_event_s() if at_events else t + 0.0005
            t = max(min(t_next, t_cmd, 0.8), robot.now_s)
            out.extend((f.arbitration_id, f.data) for f in robot.step(t))
            while pending and pending[0][0] <= t:
                robot.receive(t, *pending.pop(0)[1])
        out.extend((f.arbitration_id, f.data) for f in robot.step(0.8))
        return out

    fine, lazy = run(at_events=False), run(at_events=True)
    assert len(fine) > 4 * 80
    assert lazy == fine


def _accelerate_and_turn(cfg: RobotConfig, truth_step_s: float) -> tuple[float, float, float]:
    """Pose after 0.9 s of a turning drive whose wheels are acceleration-limited for different
    times (their speed ratios change: the truth then depends on its step), the robot advanced
    in one call per command (every 0.09 s, inside the boards' 0.1 s command timeout)."""
    cfg = cfg.replace(
        sim=dataclasses.replace(cfg.sim, max_wheel_accel_radps2=15.0, truth_step_s=truth_step_s),
        firmware=dataclasses.replace(cfg.firmware, feedback_period_s=0.1, status_period_s=0.5),
    )
    robot = SimulatedRobot(cfg)
    robot.start(0.0)
    robot.receive(0.001, *board_control(ARM, 0, None))
    speeds = board_speeds_for(robot.kinematics, cfg, 0.4, 0.0, 1.5)
    for k in range(10):
        t = 0.002 + 0.09 * k
        for wheel in WHEEL_ORDER:
            node = cfg.wheels[wheel].node_id
            robot.receive(t, *wheel_command(node, speeds[wheel], k % 16))
        robot.advance(t + 0.09)
    pose = robot.truth().pose
    return pose.x, pose.y, pose.theta


def test_robot_truth_step_sets_the_path_approximation(cfg: RobotConfig) -> None:
    reference = np.array(_accelerate_and_turn(cfg, 0.0001))
    fine = np.array(_accelerate_and_turn(cfg, 0.001))  # the default
    coarse = np.array(_accelerate_and_turn(cfg, 0.05))
    assert reference[0] > 0.1  # it really drove
    fine_error = float(np.max(np.abs(fine - reference)))
    coarse_error = float(np.max(np.abs(coarse - reference)))
    # The setting takes effect (a coarser step is a coarser path) and stays an approximation
    # of the same path: 3e-5 at 50 ms, 2e-8 at the 1 ms default (measured; deterministic).
    assert coarse_error > 1e-5
    assert fine_error < coarse_error / 10
    assert coarse_error < 0.01
