"""The drive state machine: DISABLED -> ARMING -> ACTIVE, plus FAULT and ESTOP.

Pure: each :meth:`DriveStateMachine.step` gets the time and what the host knows of each board
(:class:`BoardView`) and returns what this cycle must do (:class:`StateOutput`).  Requests (arm,
disarm, clear faults, e-stop) are applied at the start of the next step, in order.

* ``DISABLED``: wheels commanded to zero (mode HOLD).  ``arm`` needs fresh status from all four
  boards, none faulted; then ARM is broadcast and the state is ``ARMING``.
* ``ARMING``: zero commands keep the boards' own watchdog fed; ``ACTIVE`` once every board reports
  armed, ``FAULT`` if one has not within ``health.arming_timeout_s``.
* ``ACTIVE``: the limited twist reaches the wheels (mode VELOCITY).  A problem of the host
  (:mod:`~mecanum_drive.command.host_monitor`: stalled, receive path dead, cannot transmit,
  bus-off), every board silent, or a board with a problem: ``FAULT``.
* ``FAULT``: zero commands and DISARM; the reason (:class:`~mecanum_drive.command.reasons.
  Reason`) names where, the rule and the message.  Leaves only by an explicit ``clear_faults``
  (to ``DISABLED``), then ``arm`` again.
* ``ESTOP``: from any state, at once: EStop frames are sent; latched until ``clear_faults``.

A board's problems are checked cause first: no status ever; a firmware protocol major other
than the DBC's ProtocolVersion; its WheelStatus stream INVALID (windowed supervision) or older
than ``health.status_timeout_s``; latched fault bits; its state FAULT (status, or the FAULT flag
of its feedback); its WheelFeedback stream INVALID; and, while the drive needs the board armed,
feedback never received or older than ``health.feedback_timeout_s``, and the board not armed
(naming the frame that says so).  A stream still in INIT only holds an arm request back.
Ages count up to the receive thread's last wake-up, so a hung receive thread shows as such
(:mod:`~mecanum_drive.command.host_monitor`), never as stale boards.

Answers, not echoes: frames that were on the bus before the drive's last ``CLEAR_FAULTS``, or
before the ``ARM`` that began ``ARMING`` (:attr:`BoardView.status_on_bus_s`,
:attr:`BoardView.feedback_on_bus_s`), are the board's past, not its answer.  An arm request
after a clear waits until each board's status and feedback are from after the clear (rule ``no
answer yet``); ``ARMING`` counts a board armed only on a frame from after the ARM.  Such frames
reach the drive late when its receive thread works through a backlog: after the process was
stopped or starved, ARMED reports from before the stop took the drive ACTIVE, and the fault the
boards latched during the stop, read next, took it to FAULT (the HIL campaign's SIGKILL row after
its SIGSTOP row, 2026-12-17).  Frames without a bus stamp (None) count as before.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from firmware_proto.messages import BoardAction, BoardState, FaultFlags
from mecanum_drive.command import reasons
from mecanum_drive.command.reasons import Reason
from mecanum_drive.config import HealthConfig
from mecanum_drive.core.wheels import Wheel

_STATUS = "WheelStatus"
_FEEDBACK = "WheelFeedback"

#: While ARMING, re-send ARM this often (a lost frame must not cost the whole arming timeout).
ARM_RESEND_S = 0.2
#: While FAULT, re-send DISARM this often; while ESTOP, re-send EStop this often.
DISARM_RESEND_S = 0.2
#: How long after a DISARM an arm request waits for the boards to show it, s: their ARMED
#: reports meanwhile may predate it (a status every 0.1 s, a feedback every 10 ms by default).
DISARM_SETTLE_S = 0.5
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
    :param firmware_major: the protocol major of the last status (None: never received).
    :param armed_from: the message whose frame ``armed`` comes from (``WheelFeedback`` or
        ``WheelStatus``; None: unknown).
    :param status_problem: the windowed supervision's verdict on the board's WheelStatus
        stream, when it is not VALID (rule ``starting`` in INIT).
    :param feedback_problem: the same for its WheelFeedback stream.
    :param status_on_bus_s: when the last valid WheelStatus was on the bus (the kernel's
        receive stamp where there is one, else when the host read it), on the clock of
        :meth:`DriveStateMachine.step`'s ``now_s``; None: unknown.
    :param feedback_on_bus_s: the same for the last valid WheelFeedback.
    """

    wheel: Wheel
    status_age_s: float | None
    feedback_age_s: float | None
    state: BoardState | None
    faults: FaultFlags
    armed: bool
    feedback_fault: bool = False
    firmware_major: int | None = None
    armed_from: str | None = None
    status_problem: Reason | None = None
    feedback_problem: Reason | None = None
    status_on_bus_s: float | None = None
    feedback_on_bus_s: float | None = None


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

    def __init__(self, health: HealthConfig, *, protocol_major: int | None = None) -> None:
        """:param protocol_major: the protocol major a board must report (the DBC's
        ProtocolVersion); None: not checked."""
        self._health = health
        self._protocol_major = protocol_major
        self._state = DriveState.DISABLED
        self._reason = "not armed"
        self._cause: Reason | None = None
        self._entered_at_s = 0.0
        self._last_resend_s = 0.0
        self._last_disarm_s = -math.inf
        #: The last CLEAR_FAULTS: frames on the bus before it are not the boards' answer (see
        #: the module docstring).
        self._cleared_at_s = -math.inf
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
        """Why the drive is in its state (for FAULT: :attr:`Reason.text` of the cause)."""
        return self._reason

    @property
    def cause(self) -> Reason | None:
        """The FAULT's reason as a value (None in any other state)."""
        return self._cause if self._state is DriveState.FAULT else None

    def request(self, req: Request) -> None:
        """Queue a request; it takes effect at the next :meth:`step`."""
        self._pending.append(req)

    def fault(self, reason: Reason | str, now_s: float) -> None:
        """Enter FAULT at once (an internal error of the host); ESTOP stays ESTOP."""
        if self._state is not DriveState.ESTOP:
            self._arm_deadline_s = None
            if isinstance(reason, Reason):
                self._enter(DriveState.FAULT, reason.text, now_s, reason)
            else:
                self._enter(DriveState.FAULT, reason, now_s)

    # ------------------------------------------------------------------------------------------

    def _enter(
        self, state: DriveState, reason: str, now_s: float, cause: Reason | None = None
    ) -> None:
        self._state = state
        self._reason = reason
        self._cause = cause
        self._entered_at_s = now_s
        self._last_resend_s = now_s

    def board_problem(
        self, board: BoardView, *, need_armed: bool, to_arm: bool = False
    ) -> Reason | None:
        """Why this board stops the drive (or, ``to_arm``, holds an arm request back), or
        None; cause first (see the module docstring)."""
        name = board.wheel.value
        health = self._health
        if board.status_age_s is None:
            return Reason(name, reasons.NEVER_RECEIVED, _STATUS)
        major = self._protocol_major
        if major is not None and board.firmware_major not in (None, major):
            return Reason(
                name,
                reasons.FIRMWARE_MISMATCH,
                _STATUS,
                f"protocol major {board.firmware_major}, expected {major} (the DBC's "
                "ProtocolVersion)",
            )
        if _invalid(board.status_problem):
            return board.status_problem
        if board.status_age_s > health.status_timeout_s:
            return Reason(
                name,
                reasons.STALE,
                _STATUS,
                f"{board.status_age_s:.3f} s > health.status_timeout_s "
                f"{health.status_timeout_s:g} s",
            )
        if board.faults:
            return Reason(name, f"{reasons.FAULT} {_fault_names(board.faults)}", _STATUS, "latched")
        if board.state == BoardState.FAULT:
            return Reason(name, reasons.IN_FAULT, _STATUS, "state FAULT")
        if board.feedback_fault:
            return Reason(name, reasons.IN_FAULT, _FEEDBACK, "FAULT flag set")
        if _invalid(board.feedback_problem):
            return board.feedback_problem
        if need_armed:
            if board.feedback_age_s is None:
                return Reason(name, reasons.NEVER_RECEIVED, _FEEDBACK)
            if board.feedback_age_s > health.feedback_timeout_s:
                return Reason(
                    name,
                    reasons.STALE,
                    _FEEDBACK,
                    f"{board.feedback_age_s:.3f} s > health.feedback_timeout_s "
                    f"{health.feedback_timeout_s:g} s",
                )
            if not board.armed:
                # Named by the frame that says so: the newer of status and feedback.
                if board.armed_from == _FEEDBACK:
                    return Reason(name, reasons.NOT_ARMED, _FEEDBACK, "ARMED flag clear")
                return Reason(name, reasons.NOT_ARMED, _STATUS, f"state {_state_name(board.state)}")
        if to_arm:
            for problem in (board.status_problem, board.feedback_problem):
                if problem is not None:
                    return problem
        return None

    def _unanswered(self, boards: Sequence[BoardView], now_s: float) -> Reason | None:
        """The first board whose last status or last feedback was on the bus before the
        drive's last CLEAR_FAULTS (the module docstring: answers, not echoes)."""
        after_s = self._cleared_at_s
        for board in boards:
            stamps = [s for s in (board.status_on_bus_s, board.feedback_on_bus_s) if s is not None]
            if stamps and min(stamps) < after_s:
                older = min(stamps)
                message = _STATUS if older == board.status_on_bus_s else _FEEDBACK
                return Reason(
                    board.wheel.value,
                    reasons.NOT_ANSWERED,
                    message,
                    f"the last one was on the bus {after_s - older:.3f} s before the "
                    f"clear_faults, {now_s - after_s:.3f} s ago",
                )
        return None

    def _armed_after_arm(self, boards: Sequence[BoardView]) -> list[BoardView]:
        """The boards, not armed where the frame that says armed was on the bus before the ARM
        that began ARMING (the module docstring: answers, not echoes)."""
        after_s = self._entered_at_s
        out = []
        for board in boards:
            stamp = (
                board.feedback_on_bus_s if board.armed_from == _FEEDBACK else board.status_on_bus_s
            )
            echo = board.armed and stamp is not None and stamp < after_s
            out.append(replace(board, armed=False) if echo else board)
        return out

    def _still_armed(self, boards: Sequence[BoardView], now_s: float) -> Reason | None:
        """Within :data:`DISARM_SETTLE_S` of a DISARM, the first board still reporting ARMED.

        Such a report is from before the DISARM took effect (a re-arm right after a disarm):
        ARMING would take it for the answer to its ARM, go ACTIVE, and fault on the board's
        next frame, which says disarmed.  Later than that, an ARMED board is taken as armed
        (a board that ignores DISARM arms as it did before this rule)."""
        waited_s = now_s - self._last_disarm_s
        if waited_s >= DISARM_SETTLE_S:
            return None
        for board in boards:
            if board.armed:
                message = _FEEDBACK if board.armed_from == _FEEDBACK else _STATUS
                return Reason(
                    board.wheel.value,
                    reasons.STILL_ARMED,
                    message,
                    f"{waited_s:.3f} s after the DISARM, waiting up to {DISARM_SETTLE_S:g} s "
                    "for it to take",
                )
        return None

    def _silent(self, boards: Sequence[BoardView]) -> Reason | None:
        """Every board heard from before and none within ``health.feedback_timeout_s``: the
        bus (or this host's side of it) is silent, not one board."""
        limit = self._health.feedback_timeout_s
        ages = [b.feedback_age_s for b in boards]
        if not ages or any(age is None or age <= limit for age in ages):
            return None
        youngest = min(age for age in ages if age is not None)
        return Reason(
            reasons.BUS,
            reasons.SILENT,
            _FEEDBACK,
            f"no frame from any board for {youngest:.3f} s > health.feedback_timeout_s "
            f"{limit:g} s, the receive path alive",
        )

    def _first_problem(
        self,
        boards: Sequence[BoardView],
        receiver_alive: bool,
        host_problems: Sequence[Reason],
        *,
        need_armed: bool,
        to_arm: bool = False,
    ) -> Reason | None:
        if host_problems:
            return host_problems[0]
        if not receiver_alive:
            return Reason(
                reasons.HOST, reasons.RECEIVE_PATH_DEAD, "receive thread", "no frames processed"
            )
        silent = self._silent(boards)
        if silent is not None:
            return silent
        for board in boards:
            problem = self.board_problem(board, need_armed=need_armed, to_arm=to_arm)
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
            self._cleared_at_s = now_s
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

    def step(
        self,
        now_s: float,
        boards: Sequence[BoardView],
        receiver_alive: bool = True,
        host_problems: Sequence[Reason] = (),
    ) -> StateOutput:
        """Apply pending requests, check the host and the boards, and say what this cycle must
        do.

        :param receiver_alive: False: the receive path is dead (when ``host_problems`` does
            not say so itself).
        :param host_problems: the host's problems now, cause first
            (:meth:`~mecanum_drive.command.host_monitor.HostMonitor.check`); they come before
            any board's.
        """
        before = self._state
        actions: list[BoardAction] = []
        while self._pending:
            actions.extend(self._apply(self._pending.pop(0), now_s, boards))

        if self._state is DriveState.DISABLED and self._arm_deadline_s is not None:
            problem = (
                self._first_problem(
                    boards, receiver_alive, host_problems, need_armed=False, to_arm=True
                )
                or self._unanswered(boards, now_s)
                or self._still_armed(boards, now_s)
            )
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
        if state is DriveState.ARMING:
            boards = self._armed_after_arm(boards)
        if state in (DriveState.ARMING, DriveState.ACTIVE):
            problem = self._first_problem(
                boards, receiver_alive, host_problems, need_armed=state is DriveState.ACTIVE
            )
            if problem is not None:
                self._enter(DriveState.FAULT, problem.text, now_s, problem)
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
                    timed_out = Reason(
                        reasons.DRIVE,
                        reasons.ARMING_TIMED_OUT,
                        _STATUS,
                        f"not armed within health.arming_timeout_s "
                        f"{self._health.arming_timeout_s:g} s: {laggards}",
                    )
                    self._enter(DriveState.FAULT, timed_out.text, now_s, timed_out)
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

        if BoardAction.DISARM in actions:
            self._last_disarm_s = now_s
        return StateOutput(
            state=self._state,
            reason=self._reason,
            drive=self._state is DriveState.ACTIVE,
            actions=tuple(dict.fromkeys(actions)),
            send_estop=send_estop,
            entered=self._state is not before,
        )


def _invalid(problem: Reason | None) -> bool:
    """A stream verdict that faults the drive (INIT's ``starting`` only holds an arm back)."""
    return problem is not None and problem.rule != reasons.STARTING


def _fault_names(faults: FaultFlags) -> str:
    names = [f.name for f in FaultFlags if f in faults and f.name]
    return "|".join(names) if names else f"0x{int(faults):02x}"


def _state_name(state: BoardState | None) -> str:
    return "unknown" if state is None else state.name
