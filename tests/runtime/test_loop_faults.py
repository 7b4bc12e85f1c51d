"""The loop's FAULT decisions against the simulated boards, on one explicit clock: every fault
names its cause (board, message, rule), in time, and no other.

:class:`~tests.runtime.sim_port.SimPort` runs the real boards' firmware model, the real receive
path, the supervision and the control loop without threads, so the times below are exact.
"""

from __future__ import annotations

import dataclasses

import pytest

from firmware_proto.codec import Codec
from mecanum_drive.bus.receiver import (
    CAN_ERR_BUSOFF,
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_RX_PASSIVE,
    CAN_ERR_RESTARTED,
)
from mecanum_drive.command import reasons
from mecanum_drive.command.drive_state import DriveState, Request
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import Wheel
from mecanum_drive.runtime.loop import DriveLoop
from mecanum_drive.sim.faults import CorruptFrames, SilenceFrames
from tests.runtime.sim_port import SimPort, cycle

DRIVE = Twist(0.4, 0.0, 0.0)


def driving(cfg: RobotConfig, **port: object) -> tuple[DriveLoop, SimPort]:
    """The drive ACTIVE at 0.4 m/s for 1 s (wheels at 5.2 rad/s)."""
    hw = SimPort(cfg, **port)  # type: ignore[arg-type]
    loop = DriveLoop(cfg, hw, clock=lambda: hw.now, realtime=False)
    for _ in range(20):
        cycle(loop, hw)
    loop.request(Request.ARM)
    for _ in range(100):
        loop.set_twist(DRIVE)
        cycle(loop, hw)
    assert loop.state is DriveState.ACTIVE, loop.health().reason
    assert hw.max_wheel_speed_radps() > 5.0
    return loop, hw


def until_fault(loop: DriveLoop, hw: SimPort, limit_s: float = 2.0) -> float:
    """Cycle (still commanding) until FAULT; return the time it was entered."""
    start = hw.now
    while loop.state is not DriveState.FAULT:
        loop.set_twist(DRIVE)
        cycle(loop, hw)
        assert hw.now - start < limit_s, loop.health().reason
    return hw.now


def until_rest(loop: DriveLoop, hw: SimPort, limit_s: float = 2.0) -> float:
    start = hw.now
    while hw.max_wheel_speed_radps() >= 0.1:
        cycle(loop, hw)
        assert hw.now - start < limit_s
    return hw.now


def test_silent_board_detected_within_three_feedback_periods_plus_budget(
    robot_config: RobotConfig,
) -> None:
    """Issue 14's target: at most (3 + miss_budget) feedback periods; the wheels (simulator
    truth) below 0.1 rad/s soon after.  Before the windowed supervision: 0.208 s and 0.375 s."""
    loop, hw = driving(robot_config)
    hw.robot.inject(SilenceFrames(Wheel.REAR_LEFT, "all"))
    silenced = hw.now
    detected = until_fault(loop, hw)
    rest = until_rest(loop, hw)
    sup = robot_config.supervision.feedback
    period = robot_config.firmware.feedback_period_s
    print(
        f"silent board: FAULT after {detected - silenced:.3f} s, at rest after "
        f"{rest - silenced:.3f} s"
    )
    assert detected - silenced <= (3 + sup.miss_budget) * period + 1e-9
    cause = loop.cause
    assert cause is not None
    assert (cause.source, cause.rule, cause.message) == (
        "rear_left",
        reasons.DEADLINE_MISSED,
        "WheelFeedback",
    )
    assert loop.health().reason == cause.text
    assert rest - silenced < 0.2


def test_status_only_silent_names_the_status(robot_config: RobotConfig) -> None:
    loop, hw = driving(robot_config)
    hw.robot.inject(SilenceFrames(Wheel.FRONT_RIGHT, "status"))
    silenced = hw.now
    detected = until_fault(loop, hw)
    cause = loop.cause
    assert cause is not None
    assert (cause.source, cause.rule, cause.message) == (
        "front_right",
        reasons.DEADLINE_MISSED,
        "WheelStatus",
    )
    period = robot_config.firmware.status_period_s
    assert detected - silenced <= (3 + robot_config.supervision.status.miss_budget) * period


def test_corrupt_frames_name_the_corruption_not_a_silence(robot_config: RobotConfig) -> None:
    loop, hw = driving(robot_config)
    hw.robot.inject(CorruptFrames(Wheel.REAR_RIGHT, "crc", "feedback"))
    until_fault(loop, hw)
    cause = loop.cause
    assert cause is not None
    assert (cause.source, cause.rule) == ("rear_right", reasons.FRAMES_CORRUPT)
    assert "CrcError" in cause.detail


def test_hung_receive_thread_reads_receive_path_dead(robot_config: RobotConfig) -> None:
    """Issue 14 defect 7: with the default timeouts a hung receive thread read "front_left:
    feedback stale" (0.2 s < receiver_timeout_s 0.25 s).  Now the cause wins whatever the
    limits: ages count up to the receiver's last wake-up."""
    loop, hw = driving(robot_config)
    hw.reader_hung = True
    hung = hw.now
    detected = until_fault(loop, hw)
    cause = loop.cause
    assert cause is not None
    assert (cause.source, cause.rule) == ("host", reasons.RECEIVE_PATH_DEAD), cause
    assert detected - hung <= robot_config.health.receiver_timeout_s + 0.02


def test_dead_transmit_path_is_noticed_before_the_boards_watchdog(
    robot_config: RobotConfig,
) -> None:
    """Issue 14 defect 7: sends failing (a link that is down) read "board in FAULT" once the
    boards' own command watchdog (0.1 s) fired; the host now says it cannot transmit."""
    loop, hw = driving(robot_config)
    hw.send_fails = True
    failing = hw.now
    detected = until_fault(loop, hw)
    cause = loop.cause
    assert cause is not None
    assert (cause.source, cause.rule) == ("host", reasons.CANNOT_TRANSMIT), cause
    assert "Network is down" in cause.detail
    assert detected - failing < robot_config.firmware.command_timeout_s
    assert loop.health().link.transmit_failures_in_window > 8


@pytest.mark.parametrize("stop_s", [1.0, 2.5, 5.0])
@pytest.mark.parametrize("reader_first", [False, True])
def test_a_process_stop_gives_one_stated_reason(
    robot_config: RobotConfig, stop_s: float, reader_first: bool
) -> None:
    """Issue 14 defect 7: SIGSTOP / SIGCONT of 1-5 s gave varying reasons (stale boards, a
    dead receive path, board faults).  The boards ran on (their watchdogs stopped the wheels);
    the host did not.  Whichever thread runs first after SIGCONT, the reason is the stall."""
    loop, hw = driving(robot_config)
    hw.run_until(hw.now + stop_s, read=False)  # nothing of the host runs
    if reader_first:
        hw.drain(len(hw.queue) // 2)  # the reader got a part of the backlog in first
    loop.run_cycle(hw.now)
    assert loop.state is DriveState.FAULT
    cause = loop.cause
    assert cause is not None
    assert (cause.source, cause.rule) == ("host", reasons.STALLED), cause
    assert f"{stop_s:.3f} s between two cycles" in cause.detail
    for _ in range(50):  # and it stays the reason while everything else catches up
        cycle(loop, hw)
    assert loop.cause == cause
    assert loop.health().loop.stalls == 1


def test_a_board_of_another_protocol_major_never_arms(robot_config: RobotConfig) -> None:
    """Issue 14 defect 4: boards reporting another FirmwareMajor armed and drove, although
    firmware_proto/README.md says a host rejects a board whose major differs.  Issue 15: a
    board of protocol 1 (the old WheelFeedback layout, whose Position the host would misread)
    is refused by a protocol-2 host, the reason naming the board and both versions."""
    board_codec = Codec.from_dbc()
    assert board_codec.protocol_version == 2
    board_codec.protocol_version = 1
    hw = SimPort(robot_config, board_codec=board_codec)
    loop = DriveLoop(robot_config, hw, clock=lambda: hw.now, realtime=False)
    for _ in range(20):
        cycle(loop, hw)
    loop.request(Request.ARM)
    for _ in range(150):
        loop.set_twist(DRIVE)
        cycle(loop, hw)
        assert loop.state is DriveState.DISABLED
    assert loop.health().reason == (
        "arm refused: front_left: firmware mismatch (WheelStatus: protocol major 1, expected "
        "2 (the DBC's ProtocolVersion))"
    )
    assert hw.max_wheel_speed_radps() == 0.0
    assert loop.health().boards[0].firmware_major == 1


def test_bus_off_faults_and_needs_clear_and_rearm_after_recovery(
    robot_config: RobotConfig,
) -> None:
    loop, hw = driving(robot_config)
    hw.inject_error_frame(CAN_ERR_BUSOFF)
    until_fault(loop, hw)
    cause = loop.cause
    assert cause is not None
    assert (cause.source, cause.rule) == ("bus", reasons.BUS_OFF)
    # Cleared, but the controller has not restarted: an arm waits.
    loop.request(Request.CLEAR_FAULTS)
    loop.request(Request.ARM)
    for _ in range(20):
        cycle(loop, hw)
    assert loop.state is DriveState.DISABLED
    assert loop.health().reason.startswith("arm pending: bus: bus-off (CAN error frame: ")
    hw.inject_error_frame(CAN_ERR_RESTARTED)
    for _ in range(30):
        cycle(loop, hw)
    assert loop.state is DriveState.ACTIVE, loop.health().reason
    assert loop.health().link.bus_off_count == 1


def test_error_passive_is_a_warning_in_the_health(robot_config: RobotConfig) -> None:
    loop, hw = driving(robot_config)
    hw.inject_error_frame(CAN_ERR_CRTL, bytes([0, CAN_ERR_CRTL_RX_PASSIVE, 0, 0, 0, 0, 0, 0]))
    for _ in range(10):
        loop.set_twist(DRIVE)
        cycle(loop, hw)
    health = loop.health()
    assert health.state is DriveState.ACTIVE
    assert health.link.error_state == "passive"
    assert health.link.warnings == (
        "bus: controller error-passive (controller (rx passive)): frames still go out, the "
        "bus has errors",
    )


def test_no_fault_over_a_long_drive_with_jitter(robot_config: RobotConfig) -> None:
    """Ten seconds of driving with the boards' feedback jitter and cycles up to 20 ms late:
    no FAULT, every stream VALID."""
    cfg = robot_config.replace(sim=dataclasses.replace(robot_config.sim, feedback_jitter_s=0.002))
    loop, hw = driving(cfg)
    for i in range(1000):
        loop.set_twist(Twist(0.3, 0.1 * (i % 7 - 3) / 3, 0.2))
        cycle(loop, hw, 0.03 if i % 97 == 0 else 0.01)
    health = loop.health()
    assert health.state is DriveState.ACTIVE, health.reason
    assert all(b.feedback is not None and b.feedback.state == "VALID" for b in health.boards)
    assert all(b.status is not None and b.status.state == "VALID" for b in health.boards)
