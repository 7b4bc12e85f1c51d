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
    assert out.reason == "arm pending: rear_left: no status received"
    out = fsm.step(1.0, views, True)
    assert out.state is DriveState.DISABLED
    assert out.reason == "arm refused: rear_left: no status received"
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
        ({"status_age_s": 0.4}, "rear_left: status stale (0.400 s > 0.35 s)"),
        ({"feedback_age_s": 0.2}, "rear_left: feedback stale (0.200 s > 0.1 s)"),
        ({"faults": FaultFlags.OVER_CURRENT}, "rear_left: fault OVER_CURRENT"),
        ({"feedback_fault": True}, "rear_left: board in FAULT"),
        (
            {"armed": False, "state": BoardState.IDLE},
            "rear_left: no longer armed (board state IDLE)",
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
