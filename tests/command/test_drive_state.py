"""Drive state machine: every transition, with explicit time (no clock, no threads)."""

from __future__ import annotations

import dataclasses

import pytest

from firmware_proto.messages import BoardAction, BoardState, FaultFlags
from mecanum_drive.command.drive_state import (
    ARM_RESEND_S,
    BoardView,
    DriveState,
    DriveStateMachine,
    Request,
)
from mecanum_drive.config import HealthConfig
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel

HEALTH = HealthConfig(status_timeout_s=0.35, feedback_timeout_s=0.1, arming_timeout_s=1.0)


def boards(all_armed: bool = False, **overrides: object) -> list[BoardView]:
    """Four healthy boards; ``overrides`` change the rear-left one."""
    armed = all_armed
    base = [
        BoardView(
            wheel=w,
            status_age_s=0.05,
            feedback_age_s=0.01,
            state=BoardState.ARMED if armed else BoardState.IDLE,
            faults=FaultFlags(0),
            armed=armed,
        )
        for w in WHEEL_ORDER
    ]
    if overrides:
        base[2] = dataclasses.replace(base[2], **overrides)  # type: ignore[arg-type]
    return base


def active_fsm() -> DriveStateMachine:
    fsm = DriveStateMachine(HEALTH)
    fsm.request(Request.ARM)
    assert fsm.step(0.0, boards(), True).state is DriveState.ARMING
    out = fsm.step(0.05, boards(all_armed=True), True)
    assert out.state is DriveState.ACTIVE
    assert out.drive
    assert out.entered
    return fsm


def test_starts_disabled_and_never_drives() -> None:
    fsm = DriveStateMachine(HEALTH)
    out = fsm.step(0.0, boards(), True)
    assert out.state is DriveState.DISABLED
    assert not out.drive
    assert out.actions == ()


def test_arm_broadcasts_arm_then_active_when_all_armed() -> None:
    fsm = DriveStateMachine(HEALTH)
    fsm.request(Request.ARM)
    out = fsm.step(0.0, boards(), True)
    assert out.state is DriveState.ARMING
    assert out.actions == (BoardAction.ARM,)
    assert not out.drive
    # Three of four armed: still ARMING.
    partial = [dataclasses.replace(b, armed=b.wheel is not Wheel.REAR_LEFT) for b in boards()]
    assert fsm.step(0.1, partial, True).state is DriveState.ARMING
    assert fsm.step(0.15, boards(all_armed=True), True).state is DriveState.ACTIVE


def test_arming_resends_arm_and_times_out_naming_the_board() -> None:
    fsm = DriveStateMachine(HEALTH)
    fsm.request(Request.ARM)
    fsm.step(0.0, boards(), True)
    partial = [dataclasses.replace(b, armed=b.wheel is not Wheel.REAR_LEFT) for b in boards()]
    resend = fsm.step(ARM_RESEND_S + 0.01, partial, True)
    assert resend.actions == (BoardAction.ARM,)
    out = fsm.step(1.05, partial, True)
    assert out.state is DriveState.FAULT
    assert "arming timed out" in out.reason
    assert "rear_left (state IDLE)" in out.reason
    assert BoardAction.DISARM in out.actions


def test_arm_refused_when_a_board_has_no_status() -> None:
    fsm = DriveStateMachine(HEALTH)
    fsm.request(Request.ARM)
    views = boards(status_age_s=None, state=None)
    out = fsm.step(0.0, views, True)
    assert out.state is DriveState.DISABLED
    assert out.reason == "arm pending: rear_left: never received (WheelStatus)"
    out = fsm.step(1.0, views, True)
    assert out.state is DriveState.DISABLED
    assert out.reason == "arm refused: rear_left: never received (WheelStatus)"
    assert out.actions == ()
    # The refused request is gone: fresh boards later do not arm by themselves.
    assert fsm.step(1.1, boards(), True).state is DriveState.DISABLED


def test_arm_waits_for_status_after_clear_faults() -> None:
    fsm = DriveStateMachine(HEALTH)
    fsm.request(Request.CLEAR_FAULTS)
    fsm.request(Request.ARM)
    out = fsm.step(0.0, boards(faults=FaultFlags.COMMAND_TIMEOUT), True)
    assert out.actions == (BoardAction.CLEAR_FAULTS,)
    assert out.state is DriveState.DISABLED
    # The next status shows the fault cleared: the pending arm goes through.
    out = fsm.step(0.1, boards(), True)
    assert out.state is DriveState.ARMING
    assert out.actions == (BoardAction.ARM,)


@pytest.mark.parametrize(
    ("override", "reason"),
    [
        (
            {"status_age_s": 0.4},
            "rear_left: stale (WheelStatus: 0.400 s > health.status_timeout_s 0.35 s)",
        ),
        (
            {"feedback_age_s": 0.2},
            "rear_left: stale (WheelFeedback: 0.200 s > health.feedback_timeout_s 0.1 s)",
        ),
        (
            {"faults": FaultFlags.OVER_CURRENT},
            "rear_left: fault OVER_CURRENT (WheelStatus: latched)",
        ),
        ({"feedback_fault": True}, "rear_left: in FAULT (WheelFeedback: FAULT flag set)"),
        (
            {"armed": False, "state": BoardState.IDLE},
            "rear_left: not armed (WheelStatus: state IDLE)",
        ),
    ],
)
def test_active_faults_name_the_board_and_why(override: dict[str, object], reason: str) -> None:
    fsm = active_fsm()
    out = fsm.step(0.1, boards(all_armed=True, **override), True)
    assert out.state is DriveState.FAULT
    assert out.reason == reason
    assert not out.drive
    assert BoardAction.DISARM in out.actions


def test_dead_receiver_faults() -> None:
    fsm = active_fsm()
    out = fsm.step(0.1, boards(all_armed=True), receiver_alive=False)
    assert out.state is DriveState.FAULT
    assert "receive path dead" in out.reason


def test_fault_is_sticky_until_clear_then_rearm() -> None:
    fsm = active_fsm()
    fsm.step(0.1, boards(all_armed=True, status_age_s=1.0), True)
    # The board recovers by itself: the drive stays in FAULT (recovery is explicit).
    assert fsm.step(0.2, boards(all_armed=True), True).state is DriveState.FAULT
    fsm.request(Request.ARM)
    out = fsm.step(0.3, boards(), True)
    assert out.state is DriveState.FAULT
    assert out.reason.startswith("arm refused in FAULT: clear faults first")
    fsm.request(Request.CLEAR_FAULTS)
    out = fsm.step(0.4, boards(), True)
    assert out.state is DriveState.DISABLED
    assert out.actions == (BoardAction.CLEAR_FAULTS,)
    fsm.request(Request.ARM)
    assert fsm.step(0.5, boards(), True).state is DriveState.ARMING


def test_fault_resends_disarm() -> None:
    fsm = active_fsm()
    fsm.step(0.1, boards(all_armed=True, status_age_s=1.0), True)
    assert fsm.step(0.15, boards(), True).actions == ()
    assert fsm.step(0.35, boards(), True).actions == (BoardAction.DISARM,)


@pytest.mark.parametrize("start", ["disabled", "arming", "active", "fault"])
def test_estop_from_every_state_is_immediate_and_latched(start: str) -> None:
    fsm = active_fsm() if start in ("active", "fault") else DriveStateMachine(HEALTH)
    if start == "arming":
        fsm.request(Request.ARM)
        fsm.step(0.0, boards(), True)
    if start == "fault":
        fsm.step(0.06, boards(all_armed=True, faults=FaultFlags.ENCODER_FAULT), True)
    fsm.request(Request.ESTOP)
    out = fsm.step(0.1, boards(all_armed=True), True)
    assert out.state is DriveState.ESTOP
    assert out.send_estop
    assert not out.drive
    # Repeated while latched, not every cycle.
    assert not fsm.step(0.15, boards(), True).send_estop
    assert fsm.step(0.21, boards(), True).send_estop
    fsm.request(Request.ARM)
    assert fsm.step(0.3, boards(), True).state is DriveState.ESTOP
    fsm.request(Request.DISARM)
    assert fsm.step(0.31, boards(), True).state is DriveState.ESTOP
    fsm.request(Request.CLEAR_FAULTS)
    out = fsm.step(0.4, boards(), True)
    assert out.state is DriveState.DISABLED
    assert out.actions == (BoardAction.CLEAR_FAULTS,)


def test_disarm_from_active() -> None:
    fsm = active_fsm()
    fsm.request(Request.DISARM)
    out = fsm.step(0.1, boards(all_armed=True), True)
    assert out.state is DriveState.DISABLED
    assert out.actions == (BoardAction.DISARM,)


def test_internal_fault() -> None:
    fsm = active_fsm()
    fsm.fault("internal error", 0.1)
    assert fsm.state is DriveState.FAULT
    fsm.request(Request.ESTOP)
    fsm.step(0.2, boards(), True)
    fsm.fault("another", 0.3)
    assert fsm.state is DriveState.ESTOP


def test_a_board_of_another_protocol_major_never_arms() -> None:
    """Issue 14 defect 4: the reason names the board and both versions."""
    fsm = DriveStateMachine(HEALTH, protocol_major=1)
    fsm.request(Request.ARM)
    views = boards(firmware_major=2)
    assert fsm.step(0.0, views, True).state is DriveState.DISABLED
    out = fsm.step(1.0, views, True)
    assert out.state is DriveState.DISABLED
    assert out.actions == ()
    assert out.reason == (
        "arm refused: rear_left: firmware mismatch (WheelStatus: protocol major 2, expected 1 "
        "(the DBC's ProtocolVersion))"
    )
    # And an armed drive faults on it (a board swapped while running).
    fsm = DriveStateMachine(HEALTH, protocol_major=1)
    fsm.request(Request.ARM)
    fsm.step(0.0, boards(), True)
    fsm.step(0.05, boards(all_armed=True), True)
    out = fsm.step(0.1, boards(all_armed=True, firmware_major=2), True)
    assert out.state is DriveState.FAULT
    assert fsm.cause is not None
    assert fsm.cause.rule == "firmware mismatch"


def test_not_armed_names_the_frame_that_says_so() -> None:
    """Issue 14 defect 7: "no longer armed (board state ARMED)": the newest feedback had its
    ARMED flag clear while the older status still said ARMED.  The reason names the frame."""
    fsm = active_fsm()
    out = fsm.step(
        0.1,
        boards(all_armed=True, armed=False, armed_from="WheelFeedback", state=BoardState.ARMED),
        True,
    )
    assert out.state is DriveState.FAULT
    assert out.reason == "rear_left: not armed (WheelFeedback: ARMED flag clear)"
    assert "board state ARMED" not in out.reason


def test_host_problems_come_before_the_boards() -> None:
    from mecanum_drive.command.reasons import Reason

    fsm = active_fsm()
    stall = Reason("host", "stalled", "control cycle", "1.000 s between two cycles")
    out = fsm.step(0.1, boards(all_armed=True, status_age_s=9.0), True, (stall,))
    assert out.state is DriveState.FAULT
    assert out.reason == stall.text
    assert fsm.cause == stall


def test_every_board_silent_is_the_bus() -> None:
    fsm = active_fsm()
    silent = [dataclasses.replace(b, feedback_age_s=0.15) for b in boards(all_armed=True)]
    out = fsm.step(0.1, silent, True)
    assert out.state is DriveState.FAULT
    assert out.reason.startswith("bus: silent (WheelFeedback: no frame from any board for 0.150 s")


def test_a_stream_in_init_holds_an_arm_back_but_faults_nothing() -> None:
    from mecanum_drive.command.reasons import Reason

    starting = Reason("rear_left", "starting", "WheelStatus", "INIT: 1 of 2 frames in sequence")
    fsm = DriveStateMachine(HEALTH)
    fsm.request(Request.ARM)
    out = fsm.step(0.0, boards(status_problem=starting), True)
    assert out.state is DriveState.DISABLED
    assert out.reason == f"arm pending: {starting.text}"
    assert fsm.step(0.1, boards(), True).state is DriveState.ARMING
    out = fsm.step(0.15, boards(all_armed=True, status_problem=starting), True)
    assert out.state is DriveState.ACTIVE


def test_a_rearm_waits_until_the_boards_show_the_disarm() -> None:
    """Found by the calibration (issue 15): re-arming right after a disarm went ARMING on the
    boards' ARMED reports from before the DISARM took effect, ACTIVE on them, and FAULT ("not
    armed (WheelFeedback: ARMED flag clear)") on the next frame.  Within DISARM_SETTLE_S of the
    DISARM the arm now waits for the boards to show it, and says why."""
    fsm = active_fsm()
    fsm.request(Request.DISARM)
    assert fsm.step(0.1, boards(all_armed=True), True).state is DriveState.DISABLED
    fsm.request(Request.ARM)
    # The boards' next frames still say ARMED (sent before they read the DISARM).
    out = fsm.step(0.11, boards(all_armed=True), True)
    assert out.state is DriveState.DISABLED
    assert out.actions == ()
    assert out.reason == (
        "arm pending: front_left: still armed (WheelStatus: 0.010 s after the DISARM, "
        "waiting up to 0.5 s for it to take)"
    )
    assert fsm.step(0.2, boards(all_armed=True), True).state is DriveState.DISABLED
    # Disarmed now: the arm goes ahead and ACTIVE follows the boards' answer to it.
    out = fsm.step(0.25, boards(), True)
    assert out.state is DriveState.ARMING
    assert out.actions == (BoardAction.ARM,)
    assert fsm.step(0.3, boards(all_armed=True), True).state is DriveState.ACTIVE


def test_boards_still_armed_after_the_settle_time_are_taken_as_armed() -> None:
    """A board that keeps reporting ARMED DISARM_SETTLE_S after the DISARM is not a stale
    report: the arm goes ahead as before the rule (so a board that ignores DISARM, or a
    replayed session, does not block arming for ever)."""
    fsm = active_fsm()
    fsm.request(Request.DISARM)
    assert fsm.step(0.1, boards(all_armed=True), True).state is DriveState.DISABLED
    fsm.request(Request.ARM)
    assert fsm.step(0.5, boards(all_armed=True), True).state is DriveState.DISABLED
    out = fsm.step(0.6, boards(all_armed=True), True)
    assert out.actions == (BoardAction.ARM,)
    assert out.state is DriveState.ACTIVE  # ARMING and, on the same reports, ACTIVE


NO_FAULTS = FaultFlags(0)


def stamped(
    on_bus_s: float, all_armed: bool = False, faults: FaultFlags = NO_FAULTS
) -> list[BoardView]:
    """Four boards whose last status and feedback were on the bus at ``on_bus_s``."""
    return [
        dataclasses.replace(
            b,
            status_on_bus_s=on_bus_s,
            feedback_on_bus_s=on_bus_s,
            faults=faults,
            state=BoardState.FAULT if faults else b.state,
        )
        for b in boards(all_armed=all_armed)
    ]


def faulted_fsm() -> DriveStateMachine:
    """ACTIVE, then FAULT on a latched COMMAND_TIMEOUT (as after the daemon was stopped)."""
    fsm = active_fsm()
    out = fsm.step(0.5, stamped(0.45, all_armed=True, faults=FaultFlags.COMMAND_TIMEOUT), True)
    assert out.state is DriveState.FAULT
    return fsm


def test_arming_counts_only_armed_reports_sent_after_the_arm() -> None:
    """Found in the HIL campaign (SIGKILL row after SIGSTOP, 2026-12-17): a daemon working
    through a backlog read the boards' ARMED reports from before it was stopped and went ACTIVE
    on them (then FAULT on the fault latched meanwhile, read next).  ARMED frames that were on
    the bus before the ARM are not its answer; before, the drive went ACTIVE on the same step."""
    fsm = active_fsm()
    fsm.request(Request.DISARM)
    assert fsm.step(0.1, stamped(0.05, all_armed=False), True).state is DriveState.DISABLED
    fsm.request(Request.ARM)
    # Read at 1.0, but on the bus at 0.4, before the ARM: armed (an echo of the past).
    out = fsm.step(1.0, stamped(0.4, all_armed=True), True)
    assert out.state is DriveState.ARMING
    assert out.actions == (BoardAction.ARM,)
    assert fsm.step(1.1, stamped(0.4, all_armed=True), True).state is DriveState.ARMING
    assert fsm.step(1.15, stamped(0.99, all_armed=True), True).state is DriveState.ARMING
    # The answer: armed, on the bus after the ARM.
    assert fsm.step(1.2, stamped(1.05, all_armed=True), True).state is DriveState.ACTIVE


def test_an_arm_after_clear_faults_waits_for_the_boards_answer_to_the_clear() -> None:
    """The backlog after a stop: frames from before the clear, ARMED without faults (before the
    stop), then the fault latched during it.  The arm waits for frames from after the clear;
    before, it armed at once on the first and faulted on the second."""
    fsm = faulted_fsm()
    fsm.request(Request.CLEAR_FAULTS)
    fsm.request(Request.ARM)
    out = fsm.step(1.0, stamped(0.4, all_armed=True), True)
    assert out.state is DriveState.DISABLED
    assert out.actions == (BoardAction.CLEAR_FAULTS,)
    assert out.reason == (
        "arm pending: front_left: no answer yet (WheelStatus: the last one was on the bus "
        "0.600 s before the clear_faults, 0.000 s ago)"
    )
    out = fsm.step(1.1, stamped(0.9, faults=FaultFlags.COMMAND_TIMEOUT), True)
    assert out.state is DriveState.DISABLED
    assert "COMMAND_TIMEOUT" in out.reason
    # The boards' answer: cleared (IDLE), on the bus after the clear.
    out = fsm.step(1.2, stamped(1.05), True)
    assert out.state is DriveState.ARMING
    assert out.actions == (BoardAction.ARM,)
    assert fsm.step(1.3, stamped(1.25, all_armed=True), True).state is DriveState.ACTIVE


def test_a_fault_reported_after_clear_faults_still_holds_the_arm_back() -> None:
    """A board whose clear did not take says so in a frame after the clear: that counts, and
    the arm is refused after the arming timeout, naming the fault."""
    fsm = faulted_fsm()
    fsm.request(Request.CLEAR_FAULTS)
    fsm.request(Request.ARM)
    out = fsm.step(1.0, stamped(0.9, faults=FaultFlags.COMMAND_TIMEOUT), True)
    assert out.state is DriveState.DISABLED
    out = fsm.step(1.1, stamped(1.05, faults=FaultFlags.COMMAND_TIMEOUT), True)
    assert out.state is DriveState.DISABLED
    assert out.actions == ()
    out = fsm.step(2.1, stamped(2.05, faults=FaultFlags.COMMAND_TIMEOUT), True)
    assert out.state is DriveState.DISABLED
    assert out.reason.startswith("arm refused: front_left: fault COMMAND_TIMEOUT")


def test_a_board_that_never_answers_the_clear_refuses_the_arm_in_time() -> None:
    fsm = faulted_fsm()
    fsm.request(Request.CLEAR_FAULTS)
    fsm.request(Request.ARM)
    assert fsm.step(1.0, stamped(0.95), True).state is DriveState.DISABLED
    out = fsm.step(2.01, stamped(0.95), True)
    assert out.state is DriveState.DISABLED
    assert out.reason.startswith("arm refused: front_left: no answer yet")
    assert out.actions == ()


def test_a_fault_reported_after_the_arm_faults_the_arming() -> None:
    fsm = DriveStateMachine(HEALTH)
    fsm.request(Request.ARM)
    assert fsm.step(1.0, stamped(0.95), True).state is DriveState.ARMING
    out = fsm.step(1.1, stamped(1.05, faults=FaultFlags.OVER_TEMPERATURE), True)
    assert out.state is DriveState.FAULT
    assert "OVER_TEMPERATURE" in out.reason
