"""The drive state machine: DISABLED -> ARMING -> ACTIVE, plus FAULT and ESTOP.

Pure: each :meth:`DriveStateMachine.step` gets the time and what the host knows of each board
(:class:`BoardView`) and returns what this cycle must do (:class:`StateOutput`).  Requests (arm,
disarm, clear faults, e-stop) are applied at the start of the next step, in order.

* ``DISABLED``: wheels commanded to zero (mode HOLD).  ``arm`` needs fresh status from all four
  boards, none faulted; then ARM is broadcast and the state is ``ARMING``.
* ``ARMING``: zero commands keep the boards' own watchdog fed; ``ACTIVE`` once every board reports
  armed, ``FAULT`` if one has not within ``health.arming_timeout_s``.
* ``ACTIVE``: the limited twist reaches the wheels (mode VELOCITY).  Any board stale (no status
  within ``health.status_timeout_s``), without feedback for ``health.feedback_timeout_s``, with a
  fault bit, or no longer armed, or the receive path dead: ``FAULT``.
* ``FAULT``: zero commands and DISARM; the reason names the board and the cause.  Leaves only by
  an explicit ``clear_faults`` (to ``DISABLED``), then ``arm`` again.
* ``ESTOP``: from any state, at once: EStop frames are sent; latched until ``clear_faults``.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

from firmware_proto.messages import BoardAction, BoardState, FaultFlags
from mecanum_drive.config import HealthConfig
from mecanum_drive.core.wheels import Wheel

#: While ARMING, re-send ARM this often (a lost frame must not cost the whole arming timeout).
ARM_RESEND_S = 0.2
#: While FAULT, re-send DISARM this often; while ESTOP, re-send EStop this often.
DISARM_RESEND_S = 0.2
ESTOP_RESEND_S = 0.1


class DriveState(enum.StrEnum):
    """State of the whole drive."""

    DISABLED = "DISABLED"
    ARMING = "ARMING"
    ACTIVE = "ACTIVE"
    FAULT = "FAULT"
    ESTOP = "ESTOP"


class Request(enum.StrEnum):
    """An operator request to the state machine."""

    ARM = "arm"
    DISARM = "disarm"
    CLEAR_FAULTS = "clear_faults"
    ESTOP = "estop"


@dataclass(frozen=True, slots=True)
class BoardView:
    """What the host knows of one board at the current time.

    :param status_age_s: seconds since the last valid WheelStatus (None: never received).
    :param feedback_age_s: seconds since the last valid WheelFeedback (None: never received).
    :param state: the board state in the last status (None: never received).
    :param faults: latched fault bits in the last status.
    :param armed: whether the board is armed according to its newest frame (status or feedback).
    :param feedback_fault: the FAULT bit of the newest feedback frame.
    """

    wheel: Wheel
    status_age_s: float | None
    feedback_age_s: float | None
    state: BoardState | None
    faults: FaultFlags
    armed: bool
    feedback_fault: bool = False


@dataclass(frozen=True, slots=True)
class StateOutput:
    """What one cycle must do.

    :param drive: True: send the limited twist (mode VELOCITY); False: zero, mode HOLD.
    :param actions: BoardControl actions to broadcast this cycle.
    :param send_estop: send an EStop frame this cycle.
    :param entered: True on the cycle the state was entered.
    """

    state: DriveState
    reason: str
    drive: bool
    actions: tuple[BoardAction, ...] = ()
    send_estop: bool = False
    entered: bool = False


class DriveStateMachine:
    """See the module docstring."""

    def __init__(self, health: HealthConfig) -> None:
        self._health = health
        self._state = DriveState.DISABLED
        self._reason = "not armed"
        self._entered_at_s = 0.0
        self._last_resend_s = 0.0
        self._pending: list[Request] = []
        #: An arm request waits (up to the arming timeout) for boards whose status is in flight,
        #: e.g. right after clear_faults, before it is refused.
        self._arm_deadline_s: float | None = None

    @property
    def state(self) -> DriveState:
        """The current state."""
        return self._state

    @property
    def reason(self) -> str:
        """Why the drive is in its state (for FAULT: which board and why)."""
        return self._reason

    def request(self, req: Request) -> None:
        """Queue a request; it takes effect at the next :meth:`step`."""
        self._pending.append(req)

    def fault(self, reason: str, now_s: float) -> None:
        """Enter FAULT at once (an internal error of the host); ESTOP stays ESTOP."""
        if self._state is not DriveState.ESTOP:
            self._arm_deadline_s = None
            self._enter(DriveState.FAULT, reason, now_s)

    # ------------------------------------------------------------------------------------------

    def _enter(self, state: DriveState, reason: str, now_s: float) -> None:
        self._state = state
        self._reason = reason
        self._entered_at_s = now_s
        self._last_resend_s = now_s

    def _board_problem(self, board: BoardView, *, need_armed: bool) -> str | None:
        """Why this board stops the drive, or None."""
        name = board.wheel.value
        if board.status_age_s is None:
            return f"{name}: no status received"
        if board.status_age_s > self._health.status_timeout_s:
            return (
                f"{name}: status stale ({board.status_age_s:.3f} s > "
                f"{self._health.status_timeout_s:g} s)"
            )
        if board.faults:
            return f"{name}: fault {_fault_names(board.faults)}"
        if board.feedback_fault or board.state == BoardState.FAULT:
            return f"{name}: board in FAULT"
        if need_armed:
            if board.feedback_age_s is None:
                return f"{name}: no feedback received"
            if board.feedback_age_s > self._health.feedback_timeout_s:
                return (
                    f"{name}: feedback stale ({board.feedback_age_s:.3f} s > "
                    f"{self._health.feedback_timeout_s:g} s)"
                )
            if not board.armed:
                return f"{name}: no longer armed (board state {_state_name(board.state)})"
        return None

    def _arm_check(self, boards: Sequence[BoardView]) -> str | None:
        for board in boards:
            problem = self._board_problem(board, need_armed=False)
            if problem is not None:
                return problem
        return None

    def _apply(self, req: Request, now_s: float, boards: Sequence[BoardView]) -> list[BoardAction]:
        actions: list[BoardAction] = []
        state = self._state
        if req is not Request.ARM:
            self._arm_deadline_s = None
        if req is Request.ESTOP:
            if state is not DriveState.ESTOP:
                self._enter(
                    DriveState.ESTOP, "e-stop requested (latched until clear_faults)", now_s
                )
        elif req is Request.CLEAR_FAULTS:
            actions.append(BoardAction.CLEAR_FAULTS)
            if state in (DriveState.FAULT, DriveState.ESTOP):
                self._enter(DriveState.DISABLED, f"faults cleared (was {state.value})", now_s)
        elif req is Request.DISARM:
            if state in (DriveState.ARMING, DriveState.ACTIVE):
                actions.append(BoardAction.DISARM)
                self._enter(DriveState.DISABLED, "disarmed on request", now_s)
        elif req is Request.ARM:
            if state is DriveState.DISABLED:
                self._arm_deadline_s = now_s + self._health.arming_timeout_s
            elif state in (DriveState.FAULT, DriveState.ESTOP):
                self._reason = f"arm refused in {state.value}: clear faults first ({self._reason})"
        return actions

    def step(self, now_s: float, boards: Sequence[BoardView], receiver_alive: bool) -> StateOutput:
        """Apply pending requests, check the boards, and say what this cycle must do."""
        before = self._state
        actions: list[BoardAction] = []
        while self._pending:
            actions.extend(self._apply(self._pending.pop(0), now_s, boards))

        if self._state is DriveState.DISABLED and self._arm_deadline_s is not None:
            problem = self._arm_check(boards)
            if problem is None:
                self._arm_deadline_s = None
                actions.append(BoardAction.ARM)
                self._enter(DriveState.ARMING, "arming", now_s)
            elif now_s >= self._arm_deadline_s:
                self._arm_deadline_s = None
                self._reason = f"arm refused: {problem}"
            else:
                self._reason = f"arm pending: {problem}"

        state = self._state
        if state in (DriveState.ARMING, DriveState.ACTIVE):
            problem = None if receiver_alive else "receive path dead (no frames processed)"
            if problem is None:
                for board in boards:
                    problem = self._board_problem(board, need_armed=state is DriveState.ACTIVE)
                    if problem is not None:
                        break
            if problem is not None:
                self._enter(DriveState.FAULT, problem, now_s)
                actions.append(BoardAction.DISARM)
            elif state is DriveState.ARMING:
                if all(b.armed for b in boards):
                    self._enter(DriveState.ACTIVE, "all boards armed", now_s)
                elif now_s - self._entered_at_s > self._health.arming_timeout_s:
                    laggards = ", ".join(
                        f"{b.wheel.value} (state {_state_name(b.state)})"
                        for b in boards
                        if not b.armed
                    )
                    self._enter(DriveState.FAULT, f"arming timed out: not armed: {laggards}", now_s)
                    actions.append(BoardAction.DISARM)
                elif now_s - self._last_resend_s >= ARM_RESEND_S:
                    self._last_resend_s = now_s
                    actions.append(BoardAction.ARM)

        send_estop = False
        if self._state is DriveState.ESTOP:
            if before is not DriveState.ESTOP or now_s - self._last_resend_s >= ESTOP_RESEND_S:
                self._last_resend_s = now_s
                send_estop = True
        elif self._state is DriveState.FAULT and now_s - self._last_resend_s >= DISARM_RESEND_S:
            self._last_resend_s = now_s
            actions.append(BoardAction.DISARM)

        return StateOutput(
            state=self._state,
            reason=self._reason,
            drive=self._state is DriveState.ACTIVE,
            actions=tuple(dict.fromkeys(actions)),
            send_estop=send_estop,
            entered=self._state is not before,
        )


def _fault_names(faults: FaultFlags) -> str:
    names = [f.name for f in FaultFlags if f in faults and f.name]
    return "|".join(names) if names else f"0x{int(faults):02x}"


def _state_name(state: BoardState | None) -> str:
    return "unknown" if state is None else state.name
