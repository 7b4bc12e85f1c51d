"""The firmware of one wheel board, as ``firmware_proto/README.md`` ("Board semantics") specifies.

A reference model for the firmware: what a real board's firmware does, and nothing else.  It is
told the time on every call (``now_s``, non-decreasing), sees frames in
(:meth:`WheelFirmware.receive`), reads its board through :class:`BoardHardware` (encoder,
current, supply and temperature sensors, fault detectors) and produces frames out
(:meth:`WheelFirmware.service`) and the speed target of the motor's power stage
(:attr:`WheelFirmware.target_radps`).  No clock, no thread, no bus, no random draw.  What
happens around it (the motor's physics, the link to the bus, the faults a test injects) is the
environment: :mod:`mecanum_drive.sim.board` runs this model against it.

Every rule below names the README section it implements in brackets.  Where the README is
silent, the model does this (docs/sim.md lists the same, the tests hold it to it):

* a ``BoardControl`` frame is checked for length, CRC, defined values and a new counter (one
  counter sequence seen by every board, whichever board it addresses, as the DBC says); a bad
  one is ignored and counted in ``rejected_frames``;
* bad ``BoardControl`` and ``EStop`` frames do not count towards the three-in-a-row of
  ``BAD_COMMAND_FRAMES``, which the README defines for ``WheelCommand``;
* ``Arm`` while ``ARMED``, ``Disarm`` while not ``ARMED`` and ``ClearFaults`` while ``ARMED``
  change no state (the host repeats ``BoardControl`` until the status confirms it, so a late
  repeat must be harmless);
* the e-stop and ``BoardControl`` counter checkers restart only at a reset, not at
  ``ClearFaults``;
* readings and the measured speed are clamped to their DBC signal's range before encoding
  (the signals saturate; :meth:`firmware_proto.codec.Codec.field_range`);
* the board's own clock (``SampleTime``, README "Clock rules for boards") reads
  ``clock_offset_s`` at boot and runs ``clock_drift_ppm`` fast against the simulator's time, so
  a host that stamps with its own clock cannot match it by accident.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from firmware_proto.codec import Codec
from firmware_proto.counter import AliveCounter, AliveCounterChecker, CounterStatus
from firmware_proto.errors import ProtocolError
from firmware_proto.messages import (
    BoardAction,
    BoardControl,
    BoardState,
    CommandMode,
    EStop,
    FaultFlags,
    FeedbackFlags,
    WheelCommand,
    WheelFeedback,
    WheelStatus,
    wrap_signed,
)
from mecanum_drive.config import FirmwareConfig

log = logging.getLogger(__name__)

#: Timers due within this much of ``now_s`` fire (absorbs float rounding of slot times), s.
TIME_EPS_S = 1e-9
#: Period of the firmware's speed loop, which steps the stop ramp down, s.
SPEED_LOOP_PERIOD_S = 0.001
#: Largest drift of the board's clock the model takes, ppm (a crystal is within +-100 ppm).
MAX_CLOCK_DRIFT_PPM = 1000.0
#: Rejected WheelCommand frames in a row that latch BAD_COMMAND_FRAMES [Frame checks].
BAD_FRAMES_IN_A_ROW = 3
#: Faults that stop the motor at once instead of by the stop ramp [Faults].
_IMMEDIATE_STOP = FaultFlags.ESTOP | FaultFlags.OVER_CURRENT


class Frame(NamedTuple):
    """A raw CAN frame: 11-bit ``arbitration_id`` and payload."""

    arbitration_id: int
    data: bytes


class BoardHardware(Protocol):
    """What the firmware reads from its board (board sign, wheel side of the gearbox)."""

    def encoder_counts(self) -> int:
        """The encoder count since the last :meth:`reset_encoder` (unbounded; the wire wraps)."""
        ...

    def measured_velocity_radps(self) -> float:
        """The wheel speed measured from the encoder, rad/s."""
        ...

    def motor_current_a(self) -> float:
        """The motor current sensor, A (positive when driving forwards)."""
        ...

    def bus_voltage_v(self) -> float:
        """The supply voltage sensor, V."""
        ...

    def temperature_c(self) -> float:
        """The hottest of the board and motor temperature sensors, degrees Celsius."""
        ...

    def fault_causes(self) -> FaultFlags:
        """The faults the board's detectors see present now (over-current, encoder, ...)."""
        ...

    def reset_encoder(self) -> None:
        """Make the present encoder position count 0."""
        ...

    def feedback_delay_s(self) -> float:
        """How late the feedback task runs after its slot this time (interrupt latency), s."""
        ...


@dataclass(slots=True)
class BoardStats:
    """The firmware's counters since its last reset (counted in place; :attr:`WheelFirmware.
    stats` hands out a copy).

    :param accepted_commands: valid WheelCommand frames (any state).
    :param rejected_frames: frames ignored for length, CRC, an undefined value or a repeated
        counter (what the status reports, modulo 256).
    :param skipped_commands: WheelCommand frames missing from counter gaps.
    :param feedback_sent: WheelFeedback frames produced.
    :param status_sent: WheelStatus frames produced.
    """

    accepted_commands: int = 0
    rejected_frames: int = 0
    skipped_commands: int = 0
    feedback_sent: int = 0
    status_sent: int = 0


class WheelFirmware:
    """One wheel board's firmware.  :meth:`boot` it, then call :meth:`receive` for each frame,
    :meth:`service` at (or after) :meth:`next_timer_s`, and :meth:`speed_tick` at every tick of
    the speed loop while :attr:`ramping`, all with non-decreasing times.

    :param node_id: CAN node id (0..15).
    :param config: the ``firmware`` configuration section (periods, timeout, stop ramp).
    :param codec: the firmware_proto codec (frame ids, layouts and signal ranges from the DBC).
    :param hardware: the board the firmware runs on.
    :param max_speed_radps: the board's own clamp on commanded speeds, rad/s.
    :param firmware_version: ``(major, minor)`` reported in the status.
    """

    def __init__(
        self,
        node_id: int,
        config: FirmwareConfig,
        codec: Codec,
        hardware: BoardHardware,
        *,
        max_speed_radps: float = math.inf,
        firmware_version: tuple[int, int] = (1, 0),
        clock_offset_s: float = 0.0,
        clock_drift_ppm: float = 0.0,
    ) -> None:
        if not abs(clock_drift_ppm) <= MAX_CLOCK_DRIFT_PPM:
            raise ValueError(
                f"clock_drift_ppm must be within +-{MAX_CLOCK_DRIFT_PPM:g}, got {clock_drift_ppm!r}"
            )
        self.node_id = node_id
        self._clock_offset_s = clock_offset_s
        self._clock_rate = 1.0 + clock_drift_ppm * 1e-6
        self._config = config
        self._codec = codec
        self._hardware = hardware
        self._max_speed_radps = max_speed_radps
        self._version = firmware_version
        # [Frame checks] the board's acceptance filters: EStop, BoardControl, its WheelCommand.
        self._estop_id = codec.frame_id(EStop, None)
        self._command_id = codec.frame_id(WheelCommand, node_id)
        self._control_ids = {
            codec.frame_id(BoardControl, node_id),
            codec.frame_id(BoardControl, None),
        }
        # What the DBC's signals can carry: readings saturate to it [Resolution and range].
        self._velocity_range = codec.field_range(WheelFeedback, "velocity_radps")
        self._voltage_range = codec.field_range(WheelStatus, "bus_voltage_v")
        self._current_range = codec.field_range(WheelStatus, "motor_current_a")
        self._temperature_range = codec.field_range(WheelStatus, "temperature_c")
        # The wrapping fields' widths and the sample clock's tick, from the DBC.
        signals = codec.signal_layouts(WheelFeedback)
        self._position_bits = signals["Position"].length
        self._sample_tick_s = signals["SampleTime"].scale
        self._sample_wrap = signals["SampleTime"].raw_max + 1
        # The clock reads a few ticks at boot, never a wrap (README "Clock rules for boards").
        wrap_s = self._sample_wrap * self._sample_tick_s
        if not 0.0 <= clock_offset_s < wrap_s:
            raise ValueError(f"clock_offset_s must be in [0, {wrap_s:g}) s, got {clock_offset_s!r}")
        self._reset_state()
        # Until the first boot sets the schedules: both frames due at time 0.
        self._origin_s = 0.0
        self._feedback_slot = 0
        self._feedback_due_s = 0.0
        self._status_slot = 0
        self._status_due_s = 0.0

    # ----------------------------------------------------------------------------------------
    # Observation
    # ----------------------------------------------------------------------------------------

    @property
    def state(self) -> BoardState:
        return self._state

    @property
    def faults(self) -> FaultFlags:
        """The latched faults."""
        return self._faults

    @property
    def target_radps(self) -> float:
        """The speed the power stage drives the motor towards now, rad/s (board sign)."""
        return self._target_radps

    @property
    def stats(self) -> BoardStats:
        """A copy of the counters."""
        return dataclasses.replace(self._stats)

    # ----------------------------------------------------------------------------------------
    # Power-up, reset [Reboot]
    # ----------------------------------------------------------------------------------------

    def boot(self, now_s: float) -> None:
        """Start at ``now_s``, at power-up or after a reset [Reboot]: ``IDLE``, nothing latched,
        alive counters, statistics and encoder at 0, the feedback and status schedules from
        ``now_s``; a fault whose cause persists across the reset is detected again."""
        self._reset_state()
        self._origin_s = now_s
        self._feedback_slot = 0
        self._feedback_due_s = now_s + self._hardware.feedback_delay_s()
        self._status_slot = 0
        self._status_due_s = now_s
        self._hardware.reset_encoder()
        self._latch_persisting_causes()

    def halt(self) -> None:
        """The processor stops (held in reset, or without power) until the next :meth:`boot`:
        the power stage is off, so the motor coasts (target zero), and the board reads as
        ``IDLE`` with nothing latched."""
        self._state = BoardState.IDLE
        self._faults = FaultFlags(0)
        self._target_radps = 0.0
        self._setpoint_radps = 0.0

    def _reset_state(self) -> None:
        """Everything a reset puts back except the schedules."""
        self._state = BoardState.IDLE
        self._faults = FaultFlags(0)
        #: The commanded speed (clamped); the target follows it while ARMED.
        self._setpoint_radps = 0.0
        #: What the power stage drives towards: the setpoint, or the stop ramp's value.
        self._target_radps = 0.0
        self._watchdog_deadline_s = math.inf
        self._command_checker = AliveCounterChecker()
        self._estop_checker = AliveCounterChecker()
        self._control_checker = AliveCounterChecker()
        self._limited = False
        self._feedback_counter = AliveCounter()
        self._status_counter = AliveCounter()
        self._reject_streak = 0
        self._stats = BoardStats()

    # ----------------------------------------------------------------------------------------
    # Frames from the host [Commands from the host], [Frame checks], [E-stop]
    # ----------------------------------------------------------------------------------------

    def receive(self, now_s: float, arbitration_id: int, data: bytes) -> None:
        """A frame from the bus at ``now_s``; frames for other nodes are ignored."""
        if arbitration_id == self._estop_id:
            self._on_estop(arbitration_id, data)
        elif arbitration_id == self._command_id:
            self._on_command(now_s, arbitration_id, data)
        elif arbitration_id in self._control_ids:
            self._on_control(now_s, arbitration_id, data)

    def _on_estop(self, arbitration_id: int, data: bytes) -> None:
        """[E-stop] target zero at once, latch ``ESTOP``, ``FAULT``; acted on even with a bad
        CRC or a repeated counter (the bad frame is still counted)."""
        try:
            msg = self._codec.decode(arbitration_id, data)
        except ProtocolError:
            self._reject(command=False)
        else:
            assert isinstance(msg, EStop)
            if self._estop_checker.check(msg.counter).status is CounterStatus.REPEATED:
                self._reject(command=False)
        # Stopping is always the safe side: act whatever the checks said.
        self._latch(FaultFlags.ESTOP)

    def _on_command(self, now_s: float, arbitration_id: int, data: bytes) -> None:
        """[Frame checks] accepted only with the right length, CRC, defined values and a new
        alive counter (a skip is accepted and counted); [Commands from the host] in ``ARMED``
        ``VELOCITY`` sets the target (clamped to the board's maximum speed), ``HOLD`` zero; in
        ``IDLE`` or ``FAULT`` a valid command only counts; [Command timeout] each valid command
        in ``ARMED`` restarts the watchdog."""
        try:
            msg = self._codec.decode(arbitration_id, data)
        except ProtocolError:  # length, CRC or an undefined value
            self._reject(command=True)
            return
        if not isinstance(msg, WheelCommand) or msg.node_id != self.node_id:
            return
        check = self._command_checker.check(msg.counter)
        if check.status is CounterStatus.REPEATED:
            self._reject(command=True)
            return
        self._reject_streak = 0
        self._stats.accepted_commands += 1
        self._stats.skipped_commands += check.skipped
        if self._state is not BoardState.ARMED:
            return
        self._watchdog_deadline_s = now_s + self._config.command_timeout_s
        if msg.mode is CommandMode.VELOCITY:
            limit = self._max_speed_radps
            self._setpoint_radps = _clamp(msg.velocity_radps, -limit, limit)
            self._limited = abs(msg.velocity_radps) > limit
        else:
            self._setpoint_radps = 0.0
            self._limited = False
        self._target_radps = self._setpoint_radps

    def _on_control(self, now_s: float, arbitration_id: int, data: bytes) -> None:
        """[Commands from the host] ``Arm``, ``Disarm``, ``ClearFaults`` for this board or all,
        after the frame checks (one counter sequence for every board)."""
        try:
            msg = self._codec.decode(arbitration_id, data)
        except ProtocolError:
            self._reject(command=False)
            return
        if not isinstance(msg, BoardControl):
            return
        if self._control_checker.check(msg.counter).status is CounterStatus.REPEATED:
            self._reject(command=False)
            return
        if msg.node_id not in (None, self.node_id):
            return
        if msg.action is BoardAction.ARM:
            # IDLE -> ARMED when nothing is latched; the watchdog starts now and the first
            # command after arming is accepted with any counter.
            if self._state is BoardState.IDLE and not self._faults:
                self._state = BoardState.ARMED
                self._setpoint_radps = 0.0
                self._target_radps = 0.0  # follows the (not yet received) command: zero
                self._command_checker.reset()
                self._watchdog_deadline_s = now_s + self._config.command_timeout_s
        elif msg.action is BoardAction.DISARM:
            # ARMED -> IDLE; the stop ramp takes the target down.
            if self._state is BoardState.ARMED:
                self._state = BoardState.IDLE
                self._setpoint_radps = 0.0
                self._watchdog_deadline_s = math.inf
        elif msg.action is BoardAction.CLEAR_FAULTS:
            # Clears every latch, FAULT -> IDLE (never straight to ARMED); the first command
            # after it takes any counter; a cause that persists latches again at once.
            self._faults = FaultFlags(0)
            self._reject_streak = 0
            self._command_checker.reset()
            if self._state is BoardState.FAULT:
                self._state = BoardState.IDLE
            self._latch_persisting_causes()

    def _reject(self, *, command: bool) -> None:
        """[Frame checks] a rejected frame is counted; three rejected ``WheelCommand`` frames
        in a row latch ``BAD_COMMAND_FRAMES``."""
        self._stats.rejected_frames += 1
        if command:
            self._reject_streak += 1
            if self._reject_streak >= BAD_FRAMES_IN_A_ROW:
                self._latch(FaultFlags.BAD_COMMAND_FRAMES)

    # ----------------------------------------------------------------------------------------
    # Faults [Faults]
    # ----------------------------------------------------------------------------------------

    def latch(self, flags: FaultFlags) -> None:
        """A fault is detected (by a detector of the board, or by the checks above): it
        latches until ``ClearFaults``, the board enters ``FAULT`` and stops, at once for
        ``ESTOP`` and ``OVER_CURRENT``, by the stop ramp otherwise."""
        self._latch(flags)

    def _latch(self, flags: FaultFlags) -> None:
        self._faults |= flags
        if self._state is not BoardState.FAULT:
            log.debug("board %d: %s latched, FAULT", self.node_id, flags.name)
        self._state = BoardState.FAULT
        self._setpoint_radps = 0.0
        self._watchdog_deadline_s = math.inf
        if flags & _IMMEDIATE_STOP:
            self._target_radps = 0.0

    def _latch_persisting_causes(self) -> None:
        causes = self._hardware.fault_causes()
        if causes:
            self._latch(causes)

    # ----------------------------------------------------------------------------------------
    # Timers: command watchdog [Command timeout], cyclic frames [Cyclic frames from the board]
    # ----------------------------------------------------------------------------------------

    def next_timer_s(self) -> float:
        """When :meth:`service` next has something to do, s."""
        # (Comparisons, not min(): the simulator asks at every turn of its loop.)
        feedback_s, status_s = self._feedback_due_s, self._status_due_s
        soonest = status_s if status_s < feedback_s else feedback_s
        if self._state is BoardState.ARMED and self._watchdog_deadline_s < soonest:
            soonest = self._watchdog_deadline_s
        return soonest

    def service(self, now_s: float) -> list[Frame]:
        """Fire every timer due at ``now_s``; return the frames produced, in order.

        [Command timeout] ``ARMED`` and no valid command for ``command_timeout_s``: latch
        ``COMMAND_TIMEOUT`` (the ramp takes the target to zero).  [Cyclic frames from the
        board] ``WheelFeedback`` every ``feedback_period_s`` and ``WheelStatus`` every
        ``status_period_s``, in every state, each in slot ``k`` at ``boot + k * period`` (an
        absolute schedule: the phase never drifts); the feedback task runs
        :meth:`BoardHardware.feedback_delay_s` after its slot.
        """
        due_s = now_s + TIME_EPS_S
        if self._state is BoardState.ARMED and self._watchdog_deadline_s <= due_s:
            self._latch(FaultFlags.COMMAND_TIMEOUT)
        out: list[Frame] = []
        if self._feedback_due_s <= due_s:
            out.append(self._feedback_frame(now_s))
            self._stats.feedback_sent += 1
            self._feedback_slot += 1
            nominal_s = self._origin_s + self._feedback_slot * self._config.feedback_period_s
            self._feedback_due_s = nominal_s + self._hardware.feedback_delay_s()
        if self._status_due_s <= due_s:
            out.append(self._status_frame())
            self._stats.status_sent += 1
            self._status_slot += 1
            self._status_due_s = self._origin_s + self._status_slot * self._config.status_period_s
        return out

    def sample_clock_ticks(self, now_s: float) -> int:
        """The board's clock at ``now_s`` in whole ``SampleTime`` ticks since its last boot
        (unwrapped): ``clock_offset_s`` at boot, then ``1 + clock_drift_ppm * 1e-6`` board
        seconds per second of ``now_s``; floored, as a counter is."""
        clock_s = self._clock_offset_s + (now_s - self._origin_s) * self._clock_rate
        # (The 1e-6 tick absorbs float rounding of slot times that are whole ticks.)
        return math.floor(clock_s / self._sample_tick_s + 1e-6)

    def _feedback_frame(self, now_s: float) -> Frame:
        """Encoder position (wrapping to the signal's width) and the board's clock when it was
        read, measured speed (saturating), state bits (README "Clock rules for boards")."""
        flags = FeedbackFlags(0)
        if self._state is BoardState.ARMED:
            flags |= FeedbackFlags.ARMED
        if self._state is BoardState.FAULT:
            flags |= FeedbackFlags.FAULT
        if self._limited and self._state is BoardState.ARMED:
            flags |= FeedbackFlags.LIMITED
        ticks = self.sample_clock_ticks(now_s)
        if ticks < self._sample_wrap:
            flags |= FeedbackFlags.RESTARTED
        velocity_radps = self._hardware.measured_velocity_radps()
        msg = WheelFeedback(
            node_id=self.node_id,
            position_counts=wrap_signed(self._hardware.encoder_counts(), self._position_bits),
            velocity_radps=_clamp(velocity_radps, *self._velocity_range),
            flags=flags,
            counter=self._feedback_counter.next(),
            sample_time_s=(ticks % self._sample_wrap) * self._sample_tick_s,
        )
        return Frame(*self._codec.encode(msg))

    def _status_frame(self) -> Frame:
        """The heartbeat: state, latches, readings (saturating), version, rejected frames."""
        hardware = self._hardware
        msg = WheelStatus(
            node_id=self.node_id,
            state=self._state,
            faults=self._faults,
            bus_voltage_v=_clamp(hardware.bus_voltage_v(), *self._voltage_range),
            motor_current_a=_clamp(hardware.motor_current_a(), *self._current_range),
            temperature_c=_clamp(hardware.temperature_c(), *self._temperature_range),
            firmware_major=self._version[0],
            firmware_minor=self._version[1],
            rejected_frames=self._stats.rejected_frames % 256,
            counter=self._status_counter.next(),
        )
        return Frame(*self._codec.encode(msg))

    # ----------------------------------------------------------------------------------------
    # The speed loop: the stop ramp [States], [Faults]
    # ----------------------------------------------------------------------------------------

    @property
    def ramping(self) -> bool:
        """True while the stop ramp runs: not ``ARMED`` and the target not yet zero."""
        return self._state is not BoardState.ARMED and self._target_radps != 0.0

    def next_speed_tick_s(self, after_s: float) -> float:
        """The first tick of the speed loop after ``after_s``: a fixed grid from the last boot
        (``SPEED_LOOP_PERIOD_S``), so the ramp does not depend on how time is sliced."""
        k = math.floor((after_s - self._origin_s) / SPEED_LOOP_PERIOD_S + 1e-6) + 1
        return self._origin_s + k * SPEED_LOOP_PERIOD_S

    def speed_tick(self) -> None:
        """One tick of the speed loop while :attr:`ramping`: the target steps down by
        ``stop_deceleration_radps2 * SPEED_LOOP_PERIOD_S`` towards zero."""
        decrement = self._config.stop_deceleration_radps2 * SPEED_LOOP_PERIOD_S
        if abs(self._target_radps) <= decrement:
            self._target_radps = 0.0
        else:
            self._target_radps -= math.copysign(decrement, self._target_radps)


def _clamp(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)
