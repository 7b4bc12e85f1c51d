"""One simulated wheel board: its firmware run against its environment, on one timeline.

The parts, each a module of its own:

* :mod:`~mecanum_drive.sim.firmware` -- the firmware (``firmware_proto/README.md``);
* :mod:`~mecanum_drive.sim.motor` -- the motor and encoder physics;
* :mod:`~mecanum_drive.sim.hardware` -- the sensors and detectors the firmware reads, with the
  fault causes and the frozen encoder injected into them;
* :mod:`~mecanum_drive.sim.link` -- the link to the bus, with the frames dropped, corrupted or
  delayed on it.

:class:`WheelBoard` adds time and power.  Pure: time is an explicit ``now_s`` on every call
(non-decreasing), no clock, no thread, no bus.  Input is raw ``(arbitration_id, data)`` frames
(:meth:`WheelBoard.receive`), output is raw frames to send (:meth:`WheelBoard.step`).  The
motor is integrated in closed form from one firmware event to the next (a timer, a received
frame, a tick of the speed loop while the stop ramp runs), so every timer fires at its exact
time whatever the caller's step size.  A reboot powers the board off for its downtime: silent,
deaf, the motor coasting; then the firmware boots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_proto.codec import Codec
from firmware_proto.messages import BoardState, FaultFlags
from mecanum_drive.config import FirmwareConfig
from mecanum_drive.sim.firmware import TIME_EPS_S, BoardStats, Frame, WheelFirmware
from mecanum_drive.sim.hardware import SimulatedHardware, StatusReadings
from mecanum_drive.sim.link import CanLink
from mecanum_drive.sim.motor import Motor


def default_clock(node_id: int) -> tuple[float, float]:
    """A board's clock unless told otherwise: ``(offset at boot in s, drift in ppm)``.

    Different for every node and never the simulator's own time, so that a host which used its
    own clock for the boards' sample times would be caught: 1.37 ms + 0.53 ms per node id at
    boot (not a whole number of 50 us ticks), and -30, -10, +10 or +30 ppm (a crystal's
    tolerance).
    """
    return 0.00137 + 0.00053 * node_id, 20.0 * (node_id % 4) - 30.0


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


class WheelBoard:
    """One wheel board: firmware, motor, hardware and link.  Call :meth:`power_up` once, then
    :meth:`receive` and :meth:`step` with non-decreasing times.

    :param node_id: CAN node id (0..15).
    :param motor: the wheel's motor model (board sign).
    :param firmware: the ``firmware`` configuration section (periods, timeout, stop ramp).
    :param codec: the firmware_proto codec.
    :param rng: the generator of the feedback timing jitter.
    :param feedback_jitter_s: each feedback frame is delayed by a uniform ``[0, jitter)``, s.
    :param max_speed_radps: the board's own clamp on commanded speeds, rad/s.
    :param firmware_version: ``(major, minor)`` reported in the status.
    :param readings: the healthy sensor readings of the status (voltage, temperature).
    :param clock_offset_s: the board's clock at boot, s (None: :func:`default_clock`'s).
    :param clock_drift_ppm: how fast the board's clock runs against the simulator's, ppm
        (None: :func:`default_clock`'s).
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
        clock_offset_s: float | None = None,
        clock_drift_ppm: float | None = None,
    ) -> None:
        if feedback_jitter_s < 0.0 or feedback_jitter_s >= firmware.feedback_period_s:
            raise ValueError(
                f"feedback_jitter_s must be in [0, feedback_period_s = "
                f"{firmware.feedback_period_s:g}), got {feedback_jitter_s!r}"
            )
        self.node_id = node_id
        default_offset_s, default_drift_ppm = default_clock(node_id)
        self.hardware = SimulatedHardware(
            motor, rng, feedback_jitter_s=feedback_jitter_s, readings=readings
        )
        self.link = CanLink(codec, node_id)
        self.firmware = WheelFirmware(
            node_id,
            firmware,
            codec,
            self.hardware,
            max_speed_radps=max_speed_radps,
            firmware_version=firmware_version,
            clock_offset_s=default_offset_s if clock_offset_s is None else clock_offset_s,
            clock_drift_ppm=default_drift_ppm if clock_drift_ppm is None else clock_drift_ppm,
        )
        self._now_s: float | None = None
        self._down_until_s: float | None = None

    # ----------------------------------------------------------------------------------------
    # Time and frames
    # ----------------------------------------------------------------------------------------

    def power_up(self, now_s: float) -> None:
        """Switch the board on at ``now_s`` (the origin of its feedback and status schedules)."""
        if self._now_s is not None:
            raise RuntimeError(f"board {self.node_id} is already powered up")
        self._now_s = now_s
        self.firmware.boot(now_s)

    @property
    def now_s(self) -> float:
        """The board's time, s (the last time it was stepped to)."""
        if self._now_s is None:
            raise RuntimeError(f"board {self.node_id} is not powered up")
        return self._now_s

    def step(self, now_s: float) -> list[Frame]:
        """Advance to ``now_s`` (integrating the motor, firing every timer at its time) and return
        the frames that reach the bus by then, in order."""
        self._advance(now_s)
        return self.link.sent_by(now_s)

    def receive(self, now_s: float, arbitration_id: int, data: bytes) -> None:
        """A frame on the bus at ``now_s``.  Frames for other nodes are ignored."""
        self._advance(now_s)
        if self._down_until_s is not None:
            return  # off: deaf
        frame = self.link.receive(now_s, Frame(arbitration_id, bytes(data)))
        if frame is not None:
            self.firmware.receive(now_s, *frame)

    def next_event_s(self) -> float:
        """The earliest time at which the board has something to do or a frame to send, s."""
        timer_s = self._next_timer_s()
        release_s = self.link.next_release_s()
        return release_s if release_s < timer_s else timer_s

    def _next_timer_s(self) -> float:
        # (Comparisons, not min(): the robot asks every board at every turn of its loop, and
        # min() costs ten times more.)
        if self._down_until_s is not None:
            return self._down_until_s
        timer_s = self.firmware.next_timer_s()
        arrival_s = self.link.next_arrival_s()
        return arrival_s if arrival_s < timer_s else timer_s

    # ----------------------------------------------------------------------------------------
    # Observation
    # ----------------------------------------------------------------------------------------

    @property
    def motor(self) -> Motor:
        return self.hardware.motor

    @property
    def state(self) -> BoardState:
        return self.firmware.state

    @property
    def faults(self) -> FaultFlags:
        """The latched faults."""
        return self.firmware.faults

    @property
    def stats(self) -> BoardStats:
        """A copy of the firmware's counters."""
        return self.firmware.stats

    @property
    def target_radps(self) -> float:
        return self.firmware.target_radps

    def is_steady(self) -> bool:
        """True when the motor turns at an exactly constant speed until the board's next event
        (no stop ramp running, the speed settled on the target)."""
        if self.firmware.ramping:
            return False
        return self.motor.settled(self.firmware.target_radps)

    @property
    def is_down(self) -> bool:
        """True while rebooting."""
        return self._down_until_s is not None

    def snapshot(self) -> BoardSnapshot:
        """The board's visible state now."""
        return BoardSnapshot(
            node_id=self.node_id,
            state=self.firmware.state,
            faults=self.firmware.faults,
            target_radps=self.firmware.target_radps,
            velocity_radps=self.motor.velocity_radps,
            angle_rad=self.motor.angle_rad,
            encoder_counts=self.motor.encoder_counts(),
            encoder_frozen=self.motor.encoder_frozen,
            down=self._down_until_s is not None,
            stats=self.stats,
        )

    # ----------------------------------------------------------------------------------------
    # Faults that reach the firmware, and power
    # ----------------------------------------------------------------------------------------

    def add_fault_cause(self, flag: FaultFlags) -> None:
        """A fault's cause appears: the fault latches now, and again after every ``ClearFaults``
        (and at boot) until :meth:`remove_fault_cause`."""
        self.hardware.add_fault_cause(flag)
        self.firmware.latch(flag)

    def remove_fault_cause(self, flag: FaultFlags) -> None:
        """A fault's cause goes away (the latch stays until ``ClearFaults``)."""
        self.hardware.remove_fault_cause(flag)

    def latch_fault(self, flag: FaultFlags) -> None:
        """Latch a fault once (its cause is gone at once)."""
        self.firmware.latch(flag)

    def reboot(self, downtime_s: float = 0.0) -> None:
        """Reset now: silent and deaf for ``downtime_s``, then ``IDLE`` with everything at 0."""
        now = self.now_s
        self.link.clear()
        self.firmware.halt()  # the power stage is off: the motor coasts down
        if downtime_s > 0.0:
            self._down_until_s = now + downtime_s
        else:
            self._boot(now)

    def _boot(self, now_s: float) -> None:
        self._down_until_s = None
        self.firmware.boot(now_s)

    # ----------------------------------------------------------------------------------------
    # Internals
    # ----------------------------------------------------------------------------------------

    def _advance(self, now_s: float) -> None:
        if self._now_s is None:
            raise RuntimeError(f"board {self.node_id}: power_up() before step()/receive()")
        if now_s < self._now_s:
            raise ValueError(f"board {self.node_id}: time went back from {self._now_s} to {now_s}")
        while True:
            event_s = self._next_timer_s()
            self._integrate(min(event_s, now_s))
            if event_s > now_s + TIME_EPS_S:
                return
            self._service(event_s)

    def _integrate(self, t_s: float) -> None:
        """The motor from the board's time to ``t_s``, at the firmware's target.

        While the stop ramp runs the target changes at every tick of the firmware's speed loop,
        so the motor is integrated from tick to tick (the result does not depend on how the
        caller slices time); otherwise in one step.
        """
        assert self._now_s is not None
        firmware = self.firmware
        while t_s > self._now_s:
            if not firmware.ramping:
                self.motor.step(firmware.target_radps, t_s - self._now_s)
                self._now_s = t_s
                return
            tick_s = firmware.next_speed_tick_s(self._now_s)
            end_s = min(t_s, tick_s)
            self.motor.step(firmware.target_radps, end_s - self._now_s)
            self._now_s = end_s
            if tick_s - end_s <= TIME_EPS_S:
                firmware.speed_tick()

    def _service(self, t_s: float) -> None:
        """Everything due at ``t_s`` (the board has been integrated to ``t_s``)."""
        if self._down_until_s is not None:
            if self._down_until_s <= t_s + TIME_EPS_S:
                self._boot(t_s)
            return
        for frame in self.link.received_by(t_s):
            self.firmware.receive(t_s, *frame)
        for frame in self.firmware.service(t_s):
            self.link.send(t_s, frame)
