"""The firmware of one simulated wheel board, exactly as ``firmware_proto/README.md`` specifies.

Pure: time is an explicit ``now_s`` on every call (non-decreasing), no clock, no thread, no bus.
Input is raw ``(arbitration_id, data)`` frames (:meth:`WheelBoard.receive`), output is raw
frames to send (:meth:`WheelBoard.step`).  The board owns its :class:`~mecanum_drive.sim.motor.
Motor` and integrates it between events, so every timer (feedback slot, status slot, command
watchdog) fires at its exact time whatever the caller's step size.

Semantics implemented (README section in brackets):

* states ``IDLE``/``ARMED``/``FAULT``; power-up in ``IDLE`` [States]
* ``Arm`` (``IDLE`` -> ``ARMED`` when nothing is latched; starts the watchdog), ``Disarm``
  (``ARMED`` -> ``IDLE``, ramp), ``ClearFaults`` (clears every latch, ``FAULT`` -> ``IDLE``; a cause
  that persists latches again at once) [Commands from the host]
* ``WheelCommand`` accepted only with the right length, CRC and a *new* alive counter; a repeated
  counter is rejected, a skip accepted and counted; the first frame after power-up, arming or
  ``ClearFaults`` is accepted with any counter; ``VELOCITY`` sets the target (clamped to the
  board's maximum speed), ``HOLD`` sets zero; in ``IDLE``/``FAULT`` a valid command only counts
  [Frame checks]
* three rejected ``WheelCommand`` frames in a row latch ``BAD_COMMAND_FRAMES`` [Frame checks]
* the command watchdog: ``ARMED`` and no valid command for ``command_timeout_s`` -> ramp to zero
  at ``stop_deceleration_radps2``, latch ``COMMAND_TIMEOUT``, ``FAULT`` [Command timeout]
* ``EStop``: target zero at once, latch ``ESTOP``, ``FAULT``; acted on even with a bad CRC or
  counter (the bad frame is still counted) [E-stop]
* every fault latches; stop by ramp, at once for ``ESTOP`` and ``OVER_CURRENT`` [Faults]
* ``WheelFeedback`` every ``feedback_period_s`` in every state, ``WheelStatus`` every
  ``status_period_s`` [Cyclic frames]; the slots keep their phase (absolute schedule) and each
  feedback frame is delayed by a random ``[0, feedback_jitter_s)``
* reboot: silent for its downtime, then ``IDLE`` with counters and encoder at 0 [Reboot]

Interpretations where the README is silent (docs/sim.md lists them): a ``BoardControl`` frame is
checked for length, CRC, defined values and a new counter (the DBC: one counter sequence seen by
every board, whichever board it addresses), a bad one is ignored and counted in
``rejected_frames``; bad ``BoardControl`` and ``EStop`` frames do not count towards the
three-in-a-row of ``BAD_COMMAND_FRAMES``, which the README defines for ``WheelCommand``; ``Arm``
while ``ARMED``, ``Disarm`` while not ``ARMED`` and ``ClearFaults`` while ``ARMED`` change no
state (the host repeats ``BoardControl`` until the status confirms it, so a late repeat must be
harmless).  Readings are clamped to what the DBC can carry (its signals saturate).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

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
    wrap_position_counts,
)
from mecanum_drive.config import FirmwareConfig
from mecanum_drive.sim.faults import FrameSelection
from mecanum_drive.sim.motor import Motor

log = logging.getLogger(__name__)

#: Timers due within this much of ``now_s`` fire (absorbs float rounding of slot times), s.
_TIME_EPS_S = 1e-9
#: Period of the firmware's speed loop, which steps the stop ramp down, s.
_RAMP_TICK_S = 0.001
#: Rejected WheelCommand frames in a row that latch BAD_COMMAND_FRAMES (README, Frame checks).
BAD_FRAMES_IN_A_ROW = 3
#: Faults that stop the motor at once instead of by the stop ramp (README, Faults).
_IMMEDIATE_STOP = FaultFlags.ESTOP | FaultFlags.OVER_CURRENT


class Frame(NamedTuple):
    """A raw CAN frame: 11-bit ``arbitration_id`` and payload."""

    arbitration_id: int
    data: bytes


@dataclass(frozen=True, slots=True)
class StatusReadings:
    """What a board's sensors report in its status (the simulator's defaults are healthy).

    :param bus_voltage_v: supply voltage, V.
    :param temperature_c: driver temperature, degrees Celsius.
    """

    bus_voltage_v: float = 24.0
    temperature_c: float = 35.0


#: Readings a board reports while a fault's cause persists (they must be encodable).
FAULT_READINGS: dict[FaultFlags, tuple[str, float]] = {
    FaultFlags.OVER_CURRENT: ("motor_current_a", 31.75),
    FaultFlags.OVER_TEMPERATURE: ("temperature_c", 95.0),
    FaultFlags.UNDER_VOLTAGE: ("bus_voltage_v", 18.0),
}


@dataclass(frozen=True, slots=True)
class BoardStats:
    """Counters of one board since its last reset.

    :param accepted_commands: valid WheelCommand frames (any state).
    :param rejected_frames: frames ignored for length, CRC or a repeated counter (what the status
        reports, before saturation).
    :param skipped_commands: WheelCommand frames missing from counter gaps.
    :param feedback_sent: WheelFeedback frames produced.
    :param status_sent: WheelStatus frames produced.
    """

    accepted_commands: int = 0
    rejected_frames: int = 0
    skipped_commands: int = 0
    feedback_sent: int = 0
    status_sent: int = 0


@dataclass(frozen=True, slots=True)
class BoardSnapshot:
    """The visible state of a board at one instant (board sign, wheel side).

    :param target_radps: the speed the board drives the motor towards, rad/s.
    :param velocity_radps: the motor's true speed, rad/s.
    :param angle_rad: the motor's true accumulated wheel angle, rad.
    :param encoder_counts: the encoder count (unwrapped).
    """

    node_id: int
    state: BoardState
    faults: FaultFlags
    target_radps: float
    velocity_radps: float
    angle_rad: float
    encoder_counts: int
    encoder_frozen: bool
    down: bool
    stats: BoardStats


#: What the DBC's signals can carry (they saturate): feedback velocity, status readings.
_VELOCITY_LIMIT_RADPS = 32.767
_READING_RANGES: dict[str, tuple[float, float]] = {
    "bus_voltage_v": (0.0, 63.75),
    "motor_current_a": (-32.0, 31.75),
    "temperature_c": (-40.0, 215.0),
}


def _clamp(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


class _Corruption:
    """An active frame corruption (identity matters: overlapping faults end separately)."""

    __slots__ = ("frames", "kind", "on_exhausted", "remaining")

    def __init__(
        self,
        kind: str,
        frames: FrameSelection,
        count: int | None,
        on_exhausted: Callable[[float], None] | None,
    ) -> None:
        self.kind = kind
        self.frames = frames
        self.remaining = count
        self.on_exhausted = on_exhausted


class WheelBoard:
    """One wheel board's firmware and motor.  Call :meth:`power_up` once, then :meth:`receive`
    and :meth:`step` with non-decreasing times.

    :param node_id: CAN node id (0..15).
    :param motor: the wheel's motor model (board sign).
    :param firmware: the ``firmware`` configuration section (periods, timeout, stop ramp).
    :param codec: the firmware_proto codec.
    :param rng: the generator of the feedback timing jitter.
    :param feedback_jitter_s: each feedback frame is delayed by a uniform ``[0, jitter)``, s.
    :param max_speed_radps: the board's own clamp on commanded speeds, rad/s.
    :param firmware_version: ``(major, minor)`` reported in the status.
    :param readings: the healthy sensor readings of the status (voltage, temperature).
    """

    def __init__(
        self,
        node_id: int,
        motor: Motor,
        firmware: FirmwareConfig,
        codec: Codec,
        rng: np.random.Generator,
        *,
        feedback_jitter_s: float = 0.0,
        max_speed_radps: float = math.inf,
        firmware_version: tuple[int, int] = (1, 0),
        readings: StatusReadings | None = None,
    ) -> None:
        if feedback_jitter_s < 0.0 or feedback_jitter_s >= firmware.feedback_period_s:
            raise ValueError(
                f"feedback_jitter_s must be in [0, feedback_period_s = "
                f"{firmware.feedback_period_s:g}), got {feedback_jitter_s!r}"
            )
        self.node_id = node_id
        self.motor = motor
        self._fw = firmware
        self._codec = codec
        self._rng = rng
        self._jitter_s = feedback_jitter_s
        self._max_speed_radps = max_speed_radps
        self._version = firmware_version
        self._readings = readings or StatusReadings()
        self._cmd_id = codec.frame_id(WheelCommand, node_id)
        self._estop_id = codec.frame_id(EStop, None)
        self._control_ids = {
            codec.frame_id(BoardControl, node_id),
            codec.frame_id(BoardControl, None),
        }
        # Fault-injection state (survives a reboot: it is the environment, not the firmware).
        self._causes: dict[FaultFlags, int] = {}  # flag -> number of active causes
        self._silenced: list[tuple[object, FrameSelection]] = []
        self._corruptions: list[_Corruption] = []
        self._tx_latency: list[tuple[object, float]] = []
        self._rx_latency: list[tuple[object, float]] = []
        self._corruption_tokens: dict[object, _Corruption] = {}
        self._jitter_pool: list[float] = []
        self._now_s: float | None = None
        self._reset_firmware(0.0)
        self._down_until_s: float | None = None
        self._outbox: deque[tuple[float, Frame]] = deque()
        self._rx_queue: deque[tuple[float, int, bytes]] = deque()
        self._last_release_s = -math.inf

    # ----------------------------------------------------------------------------------------
    # Lifecycle and time
    # ----------------------------------------------------------------------------------------

    def power_up(self, now_s: float) -> None:
        """Switch the board on at ``now_s`` (the origin of its feedback and status schedules)."""
        if self._now_s is not None:
            raise RuntimeError(f"board {self.node_id} is already powered up")
        self._now_s = now_s
        self._reset_firmware(now_s)

    @property
    def now_s(self) -> float:
        """The board's time, s (the last time it was stepped to)."""
        if self._now_s is None:
            raise RuntimeError(f"board {self.node_id} is not powered up")
        return self._now_s

    def step(self, now_s: float) -> list[Frame]:
        """Advance to ``now_s`` (integrating the motor, firing every timer at its time) and return
        the frames due for sending by then, in order."""
        self._advance(now_s)
        out: list[Frame] = []
        while self._outbox and self._outbox[0][0] <= now_s + _TIME_EPS_S:
            out.append(self._outbox.popleft()[1])
        return out

    def receive(self, now_s: float, arbitration_id: int, data: bytes) -> None:
        """A frame on the bus at ``now_s``.  Frames for other nodes are ignored."""
        self._advance(now_s)
        if self._down_until_s is not None:
            return  # rebooting: deaf
        latency = self._latency(self._rx_latency)
        if latency > 0.0:
            self._rx_queue.append((now_s + latency, arbitration_id, bytes(data)))
        else:
            self._handle(now_s, arbitration_id, bytes(data))

    def next_event_s(self) -> float:
        """The earliest time at which the board has something to do or a frame to send, s."""
        timer = self._next_timer_s()
        if self._outbox:
            return min(timer, self._outbox[0][0])
        return timer

    def _next_timer_s(self) -> float:
        if self._down_until_s is not None:
            return self._down_until_s
        soonest = min(self._feedback_due_s, self._status_due_s)
        if self._state is BoardState.ARMED:
            soonest = min(soonest, self._watchdog_deadline_s)
        if self._rx_queue:
            soonest = min(soonest, self._rx_queue[0][0])
        return soonest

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
    def stats(self) -> BoardStats:
        c = self._counts
        return BoardStats(
            accepted_commands=c[0],
            rejected_frames=c[1],
            skipped_commands=c[2],
            feedback_sent=c[3],
            status_sent=c[4],
        )

    @property
    def target_radps(self) -> float:
        return self._target_radps

    def is_steady(self) -> bool:
        """True when the motor turns at an exactly constant speed until the board's next event
        (no stop ramp running, the speed settled on the target)."""
        if self._state is not BoardState.ARMED and self._target_radps != 0.0:
            return False  # the stop ramp runs
        return self.motor.settled(self._target_radps)

    @property
    def is_down(self) -> bool:
        """True while rebooting."""
        return self._down_until_s is not None

    def snapshot(self) -> BoardSnapshot:
        """The board's visible state now."""
        return BoardSnapshot(
            node_id=self.node_id,
            state=self._state,
            faults=self._faults,
            target_radps=self._target_radps,
            velocity_radps=self.motor.velocity_radps,
            angle_rad=self.motor.angle_rad,
            encoder_counts=self.motor.encoder_counts(),
            encoder_frozen=self.motor.encoder_frozen,
            down=self._down_until_s is not None,
            stats=self.stats,
        )

    # ----------------------------------------------------------------------------------------
    # Fault injection (the environment acting on the board)
    # ----------------------------------------------------------------------------------------

    def add_fault_cause(self, flag: FaultFlags) -> None:
        """A fault's cause appears: the fault latches now, and again after every ``ClearFaults``
        until :meth:`remove_fault_cause`."""
        self._causes[flag] = self._causes.get(flag, 0) + 1
        self._latch(flag)

    def remove_fault_cause(self, flag: FaultFlags) -> None:
        """A fault's cause goes away (the latch stays until ``ClearFaults``)."""
        count = self._causes.get(flag, 0) - 1
        if count > 0:
            self._causes[flag] = count
        else:
            self._causes.pop(flag, None)

    def latch_fault(self, flag: FaultFlags) -> None:
        """Latch a fault once (its cause is gone at once)."""
        self._latch(flag)

    def silence(self, token: object, frames: FrameSelection) -> None:
        """Stop sending the selected cyclic frames until :meth:`unsilence` with the same token."""
        self._silenced.append((token, frames))

    def unsilence(self, token: object) -> None:
        self._silenced = [(t, f) for t, f in self._silenced if t is not token]

    def corrupt(
        self,
        token: object,
        kind: str,
        frames: FrameSelection,
        count: int | None = None,
        on_exhausted: Callable[[float], None] | None = None,
    ) -> None:
        """Corrupt the selected outgoing frames (``kind`` ``crc`` or ``length``) until
        :meth:`uncorrupt` or ``count`` frames; ``on_exhausted(time_s)`` is called then."""
        if kind not in ("crc", "length"):
            raise ValueError(f"corruption kind must be 'crc' or 'length', got {kind!r}")
        corruption = _Corruption(kind, frames, count, on_exhausted)
        self._corruptions.append(corruption)
        self._corruption_tokens[token] = corruption

    def uncorrupt(self, token: object) -> None:
        corruption = self._corruption_tokens.pop(token, None)
        self._corruptions = [c for c in self._corruptions if c is not corruption]

    def add_latency(self, token: object, latency_s: float, *, rx: bool, tx: bool) -> None:
        """Delay received (``rx``) and/or sent (``tx``) frames by ``latency_s`` seconds."""
        if rx:
            self._rx_latency.append((token, latency_s))
        if tx:
            self._tx_latency.append((token, latency_s))

    def remove_latency(self, token: object) -> None:
        self._rx_latency = [(t, v) for t, v in self._rx_latency if t is not token]
        self._tx_latency = [(t, v) for t, v in self._tx_latency if t is not token]

    def reboot(self, downtime_s: float = 0.0) -> None:
        """Reset now: silent and deaf for ``downtime_s``, then ``IDLE`` with everything at 0."""
        now = self.now_s
        self._outbox.clear()
        self._rx_queue.clear()
        self._state = BoardState.IDLE
        self._faults = FaultFlags(0)
        self._target_radps = 0.0  # the power stage is off: the motor coasts down
        self._setpoint_radps = 0.0
        if downtime_s > 0.0:
            self._down_until_s = now + downtime_s
        else:
            self._boot(now)

    # ----------------------------------------------------------------------------------------
    # Internals
    # ----------------------------------------------------------------------------------------

    def _reset_firmware(self, now_s: float) -> None:
        """Everything a reset puts back: state, latches, counters, statistics, schedules."""
        self._state = BoardState.IDLE
        self._faults = FaultFlags(0)
        self._setpoint_radps = 0.0
        self._target_radps = 0.0
        self._watchdog_deadline_s = math.inf
        self._cmd_checker = AliveCounterChecker()
        self._estop_checker = AliveCounterChecker()
        self._control_checker = AliveCounterChecker()
        self._limited = False
        self._feedback_counter = AliveCounter()
        self._status_counter = AliveCounter()
        self._reject_streak = 0
        # accepted, rejected, skipped, feedback sent, status sent (see BoardStats)
        self._counts = [0, 0, 0, 0, 0]
        self._origin_s = now_s
        self._feedback_slot = 0
        self._feedback_due_s = now_s + self._draw_jitter()
        self._status_slot = 0
        self._status_due_s = now_s

    def _boot(self, now_s: float) -> None:
        self._down_until_s = None
        self._reset_firmware(now_s)
        self.motor.reset_encoder()
        # A cause that persists across the reset is detected again at boot.
        for flag in self._causes:
            self._latch(flag)

    def _draw_jitter(self) -> float:
        if self._jitter_s <= 0.0:
            return 0.0
        if not self._jitter_pool:  # drawn in batches: one numpy call per 256 frames
            self._jitter_pool = self._rng.uniform(0.0, self._jitter_s, 256).tolist()
            self._jitter_pool.reverse()
        return self._jitter_pool.pop()

    def _advance(self, now_s: float) -> None:
        if self._now_s is None:
            raise RuntimeError(f"board {self.node_id}: power_up() before step()/receive()")
        if now_s < self._now_s:
            raise ValueError(f"board {self.node_id}: time went back from {self._now_s} to {now_s}")
        while True:
            event_s = self._next_timer_s()
            t_next = min(event_s, now_s)
            self._integrate(t_next)
            if event_s > now_s + _TIME_EPS_S:
                return
            self._service(event_s)

    def _integrate(self, t_s: float) -> None:
        """Motor from the board's time to ``t_s``.

        The stop ramp runs in the firmware's speed loop: the target steps down by
        ``stop_deceleration * tick`` at every tick of a fixed grid from power-up (``_RAMP_TICK_S``),
        so the result does not depend on how the caller slices time.
        """
        assert self._now_s is not None
        while t_s > self._now_s:
            if self._state is BoardState.ARMED or self._target_radps == 0.0:
                self.motor.step(self._target_radps, t_s - self._now_s)
                self._now_s = t_s
                return
            k = math.floor((self._now_s - self._origin_s) / _RAMP_TICK_S + 1e-6) + 1
            tick = self._origin_s + k * _RAMP_TICK_S
            end = min(t_s, tick)
            self.motor.step(self._target_radps, end - self._now_s)
            self._now_s = end
            if tick - end <= _TIME_EPS_S:  # a tick of the speed loop: the ramp steps down
                decrement = self._fw.stop_deceleration_radps2 * _RAMP_TICK_S
                if abs(self._target_radps) <= decrement:
                    self._target_radps = 0.0
                else:
                    self._target_radps -= math.copysign(decrement, self._target_radps)

    def _service(self, t_s: float) -> None:
        """Everything due at ``t_s`` (the board has been integrated to ``t_s``)."""
        if self._down_until_s is not None:
            if self._down_until_s <= t_s + _TIME_EPS_S:
                self._boot(t_s)
            return
        while self._rx_queue and self._rx_queue[0][0] <= t_s + _TIME_EPS_S:
            _, arbitration_id, data = self._rx_queue.popleft()
            self._handle(t_s, arbitration_id, data)
        if self._state is BoardState.ARMED and self._watchdog_deadline_s <= t_s + _TIME_EPS_S:
            self._latch(FaultFlags.COMMAND_TIMEOUT)
        if self._feedback_due_s <= t_s + _TIME_EPS_S:
            self._emit(t_s, self._feedback_frame(), "feedback")
            self._counts[3] += 1
            self._schedule_feedback()
        if self._status_due_s <= t_s + _TIME_EPS_S:
            self._emit(t_s, self._status_frame(), "status")
            self._counts[4] += 1
            # Absolute schedule: slot k at origin + k * period, never drifting.
            self._status_slot += 1
            self._status_due_s = self._origin_s + self._status_slot * self._fw.status_period_s

    def _schedule_feedback(self) -> None:
        self._feedback_slot += 1
        nominal = self._origin_s + self._feedback_slot * self._fw.feedback_period_s
        self._feedback_due_s = nominal + self._draw_jitter()

    def _emit(self, t_s: float, frame: Frame, kind: str) -> None:
        if any(sel in ("all", kind) for _, sel in self._silenced):
            return
        frame = self._maybe_corrupt(t_s, frame, kind)
        release = max(t_s + self._latency(self._tx_latency), self._last_release_s)
        self._last_release_s = release
        self._outbox.append((release, frame))

    def _maybe_corrupt(self, t_s: float, frame: Frame, kind: str) -> Frame:
        for corruption in reversed(self._corruptions):
            if corruption.frames not in ("all", kind):
                continue
            # One flipped bit (in the CRC byte) is always detected by the CRC-8.
            data = frame.data
            data = bytes([data[0] ^ 0x01]) + data[1:] if corruption.kind == "crc" else data[:-1]
            if corruption.remaining is not None:
                corruption.remaining -= 1
                if corruption.remaining <= 0:
                    self._corruptions = [c for c in self._corruptions if c is not corruption]
                    if corruption.on_exhausted is not None:
                        corruption.on_exhausted(t_s)
            return Frame(frame.arbitration_id, data)
        return frame

    @staticmethod
    def _latency(entries: list[tuple[object, float]]) -> float:
        return max((v for _, v in entries), default=0.0)

    def _feedback_frame(self) -> Frame:
        flags = FeedbackFlags(0)
        if self._state is BoardState.ARMED:
            flags |= FeedbackFlags.ARMED
        if self._state is BoardState.FAULT:
            flags |= FeedbackFlags.FAULT
        if self._limited and self._state is BoardState.ARMED:
            flags |= FeedbackFlags.LIMITED
        velocity = self.motor.measured_velocity_radps()
        msg = WheelFeedback(
            node_id=self.node_id,
            position_counts=wrap_position_counts(self.motor.encoder_counts()),
            velocity_radps=_clamp(velocity, -_VELOCITY_LIMIT_RADPS, _VELOCITY_LIMIT_RADPS),
            flags=flags,
            counter=self._feedback_counter.next(),
        )
        return Frame(*self._codec.encode(msg))

    def _status_frame(self) -> Frame:
        readings = {
            "bus_voltage_v": self._readings.bus_voltage_v,
            "temperature_c": self._readings.temperature_c,
            "motor_current_a": self.motor.current_a(),
        }
        for flag in self._causes:
            if flag in FAULT_READINGS:
                key, value = FAULT_READINGS[flag]
                readings[key] = value
        for key, (low, high) in _READING_RANGES.items():
            readings[key] = _clamp(readings[key], low, high)
        msg = WheelStatus(
            node_id=self.node_id,
            state=self._state,
            faults=self._faults,
            bus_voltage_v=readings["bus_voltage_v"],
            motor_current_a=readings["motor_current_a"],
            temperature_c=readings["temperature_c"],
            firmware_major=self._version[0],
            firmware_minor=self._version[1],
            rejected_frames=self._counts[1] % 256,
            counter=self._status_counter.next(),
        )
        return Frame(*self._codec.encode(msg))

    def _latch(self, flag: FaultFlags) -> None:
        self._faults |= flag
        if self._state is not BoardState.FAULT:
            log.debug("board %d: %s latched, FAULT", self.node_id, flag.name)
        self._state = BoardState.FAULT
        self._setpoint_radps = 0.0
        self._watchdog_deadline_s = math.inf
        if flag & _IMMEDIATE_STOP:
            self._target_radps = 0.0

    def _reject(self, *, command: bool) -> None:
        self._counts[1] += 1
        if command:
            self._reject_streak += 1
            if self._reject_streak >= BAD_FRAMES_IN_A_ROW:
                self._latch(FaultFlags.BAD_COMMAND_FRAMES)

    def _handle(self, now_s: float, arbitration_id: int, data: bytes) -> None:
        if arbitration_id == self._estop_id:
            self._handle_estop(arbitration_id, data)
        elif arbitration_id == self._cmd_id:
            self._handle_command(now_s, arbitration_id, data)
        elif arbitration_id in self._control_ids:
            self._handle_control(now_s, arbitration_id, data)

    def _handle_estop(self, arbitration_id: int, data: bytes) -> None:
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

    def _handle_command(self, now_s: float, arbitration_id: int, data: bytes) -> None:
        try:
            msg = self._codec.decode(arbitration_id, data)
        except ProtocolError:
            self._reject(command=True)
            return
        if not isinstance(msg, WheelCommand) or msg.node_id != self.node_id:
            return
        check = self._cmd_checker.check(msg.counter)
        if check.status is CounterStatus.REPEATED:
            self._reject(command=True)
            return
        self._reject_streak = 0
        self._counts[0] += 1
        self._counts[2] += check.skipped
        if self._state is not BoardState.ARMED:
            return
        self._watchdog_deadline_s = now_s + self._fw.command_timeout_s
        if msg.mode is CommandMode.VELOCITY:
            limit = self._max_speed_radps
            self._setpoint_radps = _clamp(msg.velocity_radps, -limit, limit)
            self._limited = abs(msg.velocity_radps) > limit
        else:
            self._setpoint_radps = 0.0
            self._limited = False
        self._target_radps = self._setpoint_radps

    def _handle_control(self, now_s: float, arbitration_id: int, data: bytes) -> None:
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
            if self._state is BoardState.IDLE and not self._faults:
                self._state = BoardState.ARMED
                self._setpoint_radps = 0.0
                self._target_radps = 0.0  # follows the (not yet received) command: zero
                self._cmd_checker.reset()
                self._watchdog_deadline_s = now_s + self._fw.command_timeout_s
        elif msg.action is BoardAction.DISARM:
            if self._state is BoardState.ARMED:
                self._state = BoardState.IDLE
                self._setpoint_radps = 0.0
                self._watchdog_deadline_s = math.inf
        elif msg.action is BoardAction.CLEAR_FAULTS:
            self._faults = FaultFlags(0)
            self._reject_streak = 0
            self._cmd_checker.reset()
            if self._state is BoardState.FAULT:
                self._state = BoardState.IDLE
            for flag in self._causes:  # a cause that persists latches again at once
                self._latch(flag)
