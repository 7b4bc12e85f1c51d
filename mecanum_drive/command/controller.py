"""One control cycle, pure: setpoint -> watchdog -> limiter -> inverse kinematics -> desaturation
-> four WheelCommand messages (plus BoardControl / EStop as the state machine says).

No clock, no bus, no threads: :meth:`DriveController.step` gets ``now_s``, the measured ``dt_s``
and what the host knows of the boards; it returns the messages to send.  The thin shell that owns
the clock, the bus and the thread is :mod:`mecanum_drive.runtime.loop`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from firmware_proto.codec import default_codec
from firmware_proto.counter import AliveCounter
from firmware_proto.messages import (
    BoardAction,
    BoardControl,
    CommandMode,
    EStop,
    Message,
    WheelCommand,
)
from mecanum_drive.command.drive_state import (
    BoardView,
    DriveState,
    DriveStateMachine,
    Request,
    StateOutput,
)
from mecanum_drive.command.limiter import TwistLimiter
from mecanum_drive.command.reasons import Reason
from mecanum_drive.command.setpoint import CommandWatchdog, SetpointValidator
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.kinematics import desaturate_values, kinematics_from_config
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WHEEL_ORDER, WheelSpeeds
from mecanum_drive.errors import SetpointError


@dataclass(frozen=True, slots=True)
class CycleResult:
    """The outcome of one cycle.

    :param messages: to send, in order (WheelCommand x 4 first).
    :param target: the twist the watchdog let through (zero after a timeout).
    :param commanded: the twist actually commanded (limited, desaturated; zero unless ACTIVE).
    :param wheel_speeds: the commanded wheel speeds, rad/s, positive rolls forward.
    :param timed_out: the setpoint was older than ``control.cmd_timeout_s``.
    :param desaturation: the common wheel-speed factor applied (1.0: none).
    """

    messages: tuple[Message, ...]
    state: StateOutput
    target: Twist
    commanded: Twist
    wheel_speeds: WheelSpeeds
    timed_out: bool
    desaturation: float


class DriveController:
    """The control core of one drive (see the module docstring).  Not thread-safe by itself."""

    def __init__(self, cfg: RobotConfig, *, protocol_major: int | None = None) -> None:
        """:param protocol_major: the protocol major every board must report (default: the
        packaged DBC's ProtocolVersion)."""
        self._cfg = cfg
        self._kin = kinematics_from_config(cfg)
        self._validator = SetpointValidator.from_config(cfg.limits, cfg.control)
        self._watchdog = CommandWatchdog(cfg.control.cmd_timeout_s)
        self._limiter = TwistLimiter.from_config(cfg.limits)
        major = default_codec().protocol_version if protocol_major is None else protocol_major
        self._fsm = DriveStateMachine(cfg.health, protocol_major=major)
        self._node_ids = tuple(cfg.wheels[w].node_id for w in WHEEL_ORDER)
        self._directions = tuple(float(cfg.wheels[w].direction) for w in WHEEL_ORDER)
        self._counters = tuple(AliveCounter() for _ in WHEEL_ORDER)
        self._control_counter = AliveCounter()
        self._estop_counter = AliveCounter()
        self._hard_stop = cfg.control.timeout_stop == "hard"
        self._was_timed_out = False
        #: Setpoints rejected (NaN/inf/out of range) and clamped, since start.
        self.rejected_setpoints = 0
        self.clamped_setpoints = 0
        self.last_rejection: str | None = None
        self.timeouts = 0

    @property
    def config(self) -> RobotConfig:
        """The robot configuration."""
        return self._cfg

    @property
    def state(self) -> DriveState:
        """The drive state."""
        return self._fsm.state

    @property
    def reason(self) -> str:
        """Why the drive is in its state."""
        return self._fsm.reason

    @property
    def cause(self) -> Reason | None:
        """The FAULT's reason as a value (None unless in FAULT)."""
        return self._fsm.cause

    def board_problem(self, board: BoardView) -> Reason | None:
        """What the state machine holds against one board now (None: nothing)."""
        return self._fsm.board_problem(board, need_armed=self._fsm.state is DriveState.ACTIVE)

    def setpoint_age_s(self, now_s: float) -> float | None:
        """Seconds since the last accepted setpoint (None: none yet)."""
        return self._watchdog.age_s(now_s)

    def set_twist(self, twist: Twist, now_s: float) -> Twist:
        """Accept a new setpoint at ``now_s``; return the twist used (clamped if configured).

        :raises SetpointError: NaN/inf, or beyond a limit under the reject policy.  The rejected
            setpoint never reaches the wheels; the previous one keeps ageing.
        """
        try:
            used, clamped = self._validator.validate(twist)
        except SetpointError as exc:
            self.rejected_setpoints += 1
            self.last_rejection = str(exc)
            raise
        self.clamped_setpoints += int(clamped)
        self._watchdog.feed(used, now_s)
        return used

    def request(self, req: Request) -> None:
        """Queue an operator request (arm, disarm, clear faults, e-stop) for the next cycle."""
        self._fsm.request(req)

    def fault(self, reason: Reason, now_s: float) -> None:
        """Force FAULT (host-side internal error): zero at once."""
        self._fsm.fault(reason, now_s)
        self._limiter.reset()
        self._watchdog.clear()

    def step(
        self,
        now_s: float,
        dt_s: float,
        boards: Sequence[BoardView],
        receiver_alive: bool,
        host_problems: Sequence[Reason] = (),
    ) -> CycleResult:
        """Run one cycle (``host_problems``: the host's problems, cause first)."""
        out = self._fsm.step(now_s, boards, receiver_alive, host_problems)
        target, timed_out = self._watchdog.target(now_s)
        if timed_out and not self._was_timed_out:
            self.timeouts += 1
            if self._hard_stop:
                self._limiter.reset()
        self._was_timed_out = timed_out
        if out.drive:
            limited = self._limiter.step(target, dt_s)
            wheels, factor = desaturate_values(
                self._kin.inverse_values(limited.vx, limited.vy, limited.wz),
                self._cfg.control.max_wheel_speed_radps,
            )
            commanded = Twist(limited.vx * factor, limited.vy * factor, limited.wz * factor)
            mode = CommandMode.VELOCITY
        else:
            # Not ACTIVE: zero at once, forget the setpoint so re-arming never resumes an old one.
            self._limiter.reset()
            if out.entered:
                self._watchdog.clear()
            wheels, factor = [0.0] * len(WHEEL_ORDER), 1.0
            commanded = Twist.zero()
            mode = CommandMode.HOLD
        messages: list[Message] = self._wheel_commands(wheels, mode)
        if out.send_estop:
            messages.insert(0, EStop(counter=self._estop_counter.next()))
        messages.extend(
            BoardControl(node_id=None, action=action, counter=self._control_counter.next())
            for action in out.actions
        )
        return CycleResult(
            messages=tuple(messages),
            state=out,
            target=target,
            commanded=commanded,
            wheel_speeds=WheelSpeeds(*wheels),
            timed_out=timed_out,
            desaturation=factor,
        )

    def _wheel_commands(self, wheels: list[float], mode: CommandMode) -> list[Message]:
        return [
            WheelCommand(
                node_id=node,
                velocity_radps=direction * speed + 0.0,  # + 0.0: no negative zero on the wire
                mode=mode,
                counter=counter.next(),
            )
            for node, direction, speed, counter in zip(
                self._node_ids, self._directions, wheels, self._counters, strict=True
            )
        ]

    def zero_commands(self) -> list[Message]:
        """Four zero-speed HOLD commands with fresh counters (used on shutdown)."""
        self._limiter.reset()
        self._watchdog.clear()
        return self._wheel_commands([0.0] * len(WHEEL_ORDER), CommandMode.HOLD)

    def disarm_message(self) -> BoardControl:
        """A broadcast DISARM with a fresh counter (used on shutdown)."""
        return BoardControl(
            node_id=None, action=BoardAction.DISARM, counter=self._control_counter.next()
        )
