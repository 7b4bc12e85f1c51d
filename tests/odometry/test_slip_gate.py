"""The host's slip gate against the simulator's physical traction (issue 15): a wheel that spins
on a slippery patch while the three others grip is named and left out, and the estimate follows
the truth the gripping wheels set."""

from __future__ import annotations

from firmware_proto.codec import default_codec
from firmware_proto.messages import (
    BoardAction,
    BoardControl,
    CommandMode,
    WheelCommand,
    WheelFeedback,
)
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.kinematics import kinematics_from_config
from mecanum_drive.core.se2 import wrap_angle
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.odometry.estimator import Odometry
from mecanum_drive.sim.faults import Slip
from mecanum_drive.sim.robot import SimulatedRobot

LOOP_S = 0.01
SLIP_FROM_S, SLIP_FOR_S = 1.0, 2.0


def drive_straight(
    cfg: RobotConfig, slip: Slip | None
) -> tuple[SimulatedRobot, Odometry, int, int]:
    """0.5 m/s straight for 3.5 s, the odometry fed the boards' feedback each 10 ms cycle as
    the daemon's feed does.  Returns the robot, the odometry, and of the cycles in the slip
    (after 0.2 s to settle) how many there were and how many named the rear-left wheel."""
    codec = default_codec()
    robot = SimulatedRobot(cfg)
    if slip is not None:
        robot.schedule(slip, SLIP_FROM_S)
    odom = Odometry.from_config(cfg)
    node_of = {cfg.wheels[w].node_id: w for w in WHEEL_ORDER}
    speeds = kinematics_from_config(cfg).inverse_array(0.5, 0.0, 0.0)
    robot.start(0.0)
    robot.receive(0.0, *codec.encode(BoardControl(None, BoardAction.ARM, 0)))
    counter = 0
    slip_cycles = named = 0
    for k in range(1, 351):
        t = round(k * LOOP_S, 9)
        latest: dict[Wheel, tuple[int, float, float] | None] = dict.fromkeys(WHEEL_ORDER)
        for j in range(1, 11):
            t_sub = round((k - 1) * LOOP_S + j * LOOP_S / 10, 9) if j < 10 else t
            for arbitration_id, data in robot.step(t_sub):
                msg = codec.decode(arbitration_id, data)
                if isinstance(msg, WheelFeedback):
                    wheel = node_of[msg.node_id]
                    latest[wheel] = (msg.position_counts, msg.velocity_radps, t_sub)
        odom.update(t, latest)
        for i, wheel in enumerate(WHEEL_ORDER):
            board_speed = cfg.wheels[wheel].direction * float(speeds[i])
            command = WheelCommand(
                cfg.wheels[wheel].node_id, board_speed, CommandMode.VELOCITY, counter
            )
            robot.receive(t, *codec.encode(command))
        counter = (counter + 1) % 16
        if SLIP_FROM_S + 0.2 <= t < SLIP_FROM_S + SLIP_FOR_S:
            slip_cycles += 1
            named += odom.suspected_slip_wheel is Wheel.REAR_LEFT
    return robot, odom, slip_cycles, named


def test_slip_gate_names_the_spinning_wheel_and_follows_the_gripping_three(
    robot_config: RobotConfig,
) -> None:
    # Rear-left at traction 0.25, spinning 30 % past its command for 2 s (the shipped
    # wheel_slip scenario's slip): the truth goes straight with the three others.  All four
    # wheels through forward kinematics would read 2 s x 0.5 m/s x ~7 % more and a turn; the
    # gate must name the wheel and the estimate stay on the truth.
    robot, odom, slip_cycles, named = drive_straight(
        robot_config,
        Slip(Wheel.REAR_LEFT, ground_fraction=0.25, duration_s=SLIP_FOR_S, spin=0.3),
    )
    truth = robot.truth().pose
    assert abs(truth.y) < 0.01
    assert abs(truth.theta) < 0.01
    assert named >= 0.9 * slip_cycles
    assert odom.counters.exclusions_of(Wheel.REAR_LEFT) > 100
    pose = odom.pose
    assert abs(pose.x - truth.x) < 0.02
    assert abs(pose.y - truth.y) < 0.02
    assert abs(wrap_angle(pose.theta - truth.theta)) < 0.01


def test_slip_gate_is_quiet_when_the_slipping_wheel_keeps_its_speed(
    robot_config: RobotConfig,
) -> None:
    # The old "undetectable" case: the slipping wheel held at its command does not slide, the
    # encoders and the truth agree, and there is nothing to name.
    robot, odom, _, named = drive_straight(
        robot_config, Slip(Wheel.REAR_LEFT, ground_fraction=0.25, duration_s=SLIP_FOR_S)
    )
    assert named == 0
    truth = robot.truth().pose
    assert abs(odom.pose.x - truth.x) < 0.01
    assert abs(wrap_angle(odom.pose.theta - truth.theta)) < 0.005
