"""One control cycle with explicit time: setpoints, watchdog, limiter, frames."""

from __future__ import annotations

import dataclasses
import math

import pytest

from firmware_proto.messages import (
    BoardAction,
    BoardControl,
    BoardState,
    CommandMode,
    EStop,
    FaultFlags,
    WheelCommand,
)
from mecanum_drive.command.controller import DriveController
from mecanum_drive.command.drive_state import BoardView, DriveState, Request
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.errors import SetpointError

DT = 0.01


def views(armed: bool) -> list[BoardView]:
    return [
        BoardView(
            w, 0.05, 0.01, BoardState.ARMED if armed else BoardState.IDLE, FaultFlags(0), armed
        )
        for w in WHEEL_ORDER
    ]


def active(cfg: RobotConfig) -> DriveController:
    ctl = DriveController(cfg)
    ctl.request(Request.ARM)
    ctl.step(0.0, DT, views(False), True)
    ctl.step(DT, DT, views(True), True)
    assert ctl.state is DriveState.ACTIVE
    return ctl


def commands(result: object) -> list[WheelCommand]:
    return [m for m in result.messages if isinstance(m, WheelCommand)]  # type: ignore[attr-defined]


def test_four_commands_per_cycle_with_fresh_counters_and_node_ids(
    robot_config: RobotConfig,
) -> None:
    ctl = DriveController(robot_config)
    seen = []
    for i in range(20):
        cmds = commands(ctl.step(i * DT, DT, views(False), True))
        assert [c.node_id for c in cmds] == [0, 1, 2, 3]
        assert all(c.mode is CommandMode.HOLD and c.velocity_radps == 0.0 for c in cmds)
        seen.append(cmds[0].counter)
    assert seen == [i % 16 for i in range(20)]


def test_twist_reaches_wheels_through_limiter_with_direction_signs(
    robot_config: RobotConfig,
) -> None:
    ctl = active(robot_config)
    result = None
    for i in range(3, 200):
        ctl.set_twist(Twist(0.5, 0.0, 0.0), i * DT)  # a client re-sends its setpoint
        result = ctl.step(i * DT, DT, views(True), True)
    assert result is not None
    assert result.commanded.vx == pytest.approx(0.5)
    cmds = commands(result)
    wheel = 0.5 / robot_config.geometry.wheel_radius_m
    # direction: front_left -1, front_right +1, rear_left -1, rear_right +1 (config/robot.yaml)
    assert [c.velocity_radps for c in cmds] == pytest.approx([-wheel, wheel, -wheel, wheel])
    assert all(c.mode is CommandMode.VELOCITY for c in cmds)


def test_acceleration_limit_on_the_way(robot_config: RobotConfig) -> None:
    ctl = active(robot_config)
    ctl.set_twist(Twist(1.0, 0.0, 0.0), 0.02)
    result = ctl.step(0.03, DT, views(True), True)
    # 1 m/s^2 for one 10 ms cycle: 0.01 m/s.
    assert result.commanded.vx == pytest.approx(0.01)


@pytest.mark.parametrize("field", ["vx", "vy", "wz"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_setpoints_never_reach_the_wheels(
    robot_config: RobotConfig, field: str, bad: float
) -> None:
    ctl = active(robot_config)
    ctl.set_twist(Twist(0.2, 0.0, 0.0), 0.02)
    twist = dataclasses.replace(Twist(0.1, 0.1, 0.1), **{field: bad})
    with pytest.raises(SetpointError, match=f"{field}=.*finite"):
        ctl.set_twist(twist, 0.03)
    assert ctl.rejected_setpoints == 1
    for i in range(4, 100):
        for cmd in commands(ctl.step(i * DT, DT, views(True), True)):
            assert math.isfinite(cmd.velocity_radps)
            assert abs(cmd.velocity_radps) <= 0.2 / robot_config.geometry.wheel_radius_m + 1e-9


def test_out_of_range_rejected_or_clamped(robot_config: RobotConfig) -> None:
    ctl = DriveController(robot_config)
    with pytest.raises(SetpointError, match=r"vx=1\.5: beyond the velocity limit of 1 m/s"):
        ctl.set_twist(Twist(1.5, 0.0, 0.0), 0.0)
    clamp_cfg = robot_config.replace(
        control=dataclasses.replace(robot_config.control, out_of_range_setpoint="clamp")
    )
    clamping = DriveController(clamp_cfg)
    assert clamping.set_twist(Twist(1.5, -3.0, 9.0), 0.0) == Twist(1.0, -1.0, 2.0)
    assert clamping.clamped_setpoints == 1


def test_watchdog_timeout_ramps_to_zero(robot_config: RobotConfig) -> None:
    ctl = active(robot_config)
    ctl.set_twist(Twist(0.5, 0.0, 0.0), 0.02)
    t = 0.02
    while t < 0.7:  # reach 0.5 m/s (0.5 s at 1 m/s^2) -- setpoint re-sent every cycle
        t += DT
        ctl.set_twist(Twist(0.5, 0.0, 0.0), t)
        result = ctl.step(t, DT, views(True), True)
    last_feed = t
    speeds = []
    while t < last_feed + 1.2:
        t += DT
        result = ctl.step(t, DT, views(True), True)
        speeds.append((t - last_feed, result.commanded.vx, result.timed_out))
    # Full speed until cmd_timeout_s (0.5 s), then decelerate at 2 m/s^2: zero 0.25 s later.
    assert all(v == pytest.approx(0.5) for age, v, _ in speeds if age <= 0.5)
    assert all(timed_out for age, _, timed_out in speeds if age > 0.51)
    assert all(v == 0.0 for age, v, _ in speeds if age > 0.5 + 0.25 + 2 * DT)
    assert ctl.timeouts == 1


def test_watchdog_hard_stop(robot_config: RobotConfig) -> None:
    cfg = robot_config.replace(
        control=dataclasses.replace(robot_config.control, timeout_stop="hard")
    )
    ctl = active(cfg)
    t = 0.02
    while t < 0.6:
        t += DT
        ctl.set_twist(Twist(0.5, 0.0, 0.0), t)
        ctl.step(t, DT, views(True), True)
    result = ctl.step(t + 0.51, DT, views(True), True)
    assert result.timed_out
    assert result.commanded == Twist.zero()


def test_fault_zeroes_and_forgets_setpoint(robot_config: RobotConfig) -> None:
    ctl = active(robot_config)
    ctl.set_twist(Twist(0.3, 0.0, 0.0), 0.02)
    for i in range(3, 30):
        ctl.step(i * DT, DT, views(True), True)
    stale = [dataclasses.replace(v, status_age_s=1.0) for v in views(True)]
    result = ctl.step(0.3, DT, stale, True)
    assert result.state.state is DriveState.FAULT
    assert all(c.velocity_radps == 0.0 and c.mode is CommandMode.HOLD for c in commands(result))
    assert any(
        isinstance(m, BoardControl) and m.action is BoardAction.DISARM for m in result.messages
    )
    # Recover: clear and re-arm; the old setpoint does not come back.
    ctl.request(Request.CLEAR_FAULTS)
    ctl.request(Request.ARM)
    ctl.step(0.31, DT, views(False), True)
    result = ctl.step(0.32, DT, views(True), True)
    assert result.state.state is DriveState.ACTIVE
    assert result.commanded == Twist.zero()


def test_estop_frame_first(robot_config: RobotConfig) -> None:
    ctl = active(robot_config)
    ctl.request(Request.ESTOP)
    result = ctl.step(0.1, DT, views(True), True)
    assert isinstance(result.messages[0], EStop)
    assert len(commands(result)) == 4


def test_desaturation_keeps_direction(robot_config: RobotConfig) -> None:
    cfg = robot_config.replace(
        control=dataclasses.replace(robot_config.control, max_wheel_speed_radps=5.0)
    )
    ctl = active(cfg)
    t = 0.02
    for _ in range(300):
        t += DT
        ctl.set_twist(Twist(0.6, 0.3, 0.0), t)
        result = ctl.step(t, DT, views(True), True)
    assert max(abs(c.velocity_radps) for c in commands(result)) == pytest.approx(5.0)
    assert result.desaturation < 1.0
    assert result.commanded.vy / result.commanded.vx == pytest.approx(0.5)
