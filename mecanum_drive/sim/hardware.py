"""The simulated hardware one board's firmware reads, and the faults injected into it.

:class:`SimulatedHardware` is the :class:`~mecanum_drive.sim.firmware.BoardHardware` of a
simulated board: the encoder, speed measurement and current of its
:class:`~mecanum_drive.sim.motor.Motor`, healthy supply and temperature readings, the fault
detectors and the latency of the feedback task.  The environment acts on it: a fault's cause
that persists (the detectors see it, and over-current, over-temperature and under-voltage show
in the readings) and a frozen encoder.  Pure: no clock; the only random draw is the feedback
latency, from its own generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_proto.messages import FaultFlags
from mecanum_drive.sim.motor import Motor

#: What a sensor reads while a fault's cause persists.  The over-current reading is beyond what
#: the status signal carries: the firmware saturates it (31.75 A on the wire).
OVER_CURRENT_READING_A = 40.0
OVER_TEMPERATURE_READING_C = 95.0
UNDER_VOLTAGE_READING_V = 18.0


@dataclass(frozen=True, slots=True)
class StatusReadings:
    """What a healthy board's sensors read (the simulator's defaults).

    :param bus_voltage_v: supply voltage, V.
    :param temperature_c: driver temperature, degrees Celsius.
    """

    bus_voltage_v: float = 24.0
    temperature_c: float = 35.0


class SimulatedHardware:
    """One simulated board's sensors and detectors around its motor (board sign).

    :param motor: the wheel's motor and encoder.
    :param rng: the generator of the feedback latency.
    :param feedback_jitter_s: the feedback task runs a uniform ``[0, jitter)`` after its slot, s.
    :param readings: the healthy supply and temperature readings.
    """

    def __init__(
        self,
        motor: Motor,
        rng: np.random.Generator,
        *,
        feedback_jitter_s: float = 0.0,
        readings: StatusReadings | None = None,
    ) -> None:
        self.motor = motor
        self._rng = rng
        self._jitter_s = feedback_jitter_s
        self._readings = readings or StatusReadings()
        #: Fault flag -> number of causes present (overlapping injections end separately).
        self._causes: dict[FaultFlags, int] = {}
        self._freezes = 0
        self._jitter_pool: list[float] = []
        # The board before the firmware/environment split drew one latency when it was built
        # and never used it; skipping it keeps every seed's frames as they were.
        self.feedback_delay_s()

    # ----------------------------------------------------------------------------------------
    # What the firmware reads (BoardHardware)
    # ----------------------------------------------------------------------------------------

    def encoder_counts(self) -> int:
        return self.motor.encoder_counts()

    def measured_velocity_radps(self) -> float:
        return self.motor.measured_velocity_radps()

    def motor_current_a(self) -> float:
        if FaultFlags.OVER_CURRENT in self._causes:
            return OVER_CURRENT_READING_A
        return self.motor.current_a()

    def bus_voltage_v(self) -> float:
        if FaultFlags.UNDER_VOLTAGE in self._causes:
            return UNDER_VOLTAGE_READING_V
        return self._readings.bus_voltage_v

    def temperature_c(self) -> float:
        if FaultFlags.OVER_TEMPERATURE in self._causes:
            return OVER_TEMPERATURE_READING_C
        return self._readings.temperature_c

    def fault_causes(self) -> FaultFlags:
        causes = FaultFlags(0)
        for flag in self._causes:
            causes |= flag
        return causes

    def reset_encoder(self) -> None:
        self.motor.reset_encoder()

    def feedback_delay_s(self) -> float:
        if self._jitter_s <= 0.0:
            return 0.0
        if not self._jitter_pool:  # drawn in batches: one numpy call per 256 frames
            self._jitter_pool = self._rng.uniform(0.0, self._jitter_s, 256).tolist()
            self._jitter_pool.reverse()
        return self._jitter_pool.pop()

    # ----------------------------------------------------------------------------------------
    # What the environment does to it
    # ----------------------------------------------------------------------------------------

    def add_fault_cause(self, flag: FaultFlags) -> None:
        """A fault's cause appears (the detectors see it until :meth:`remove_fault_cause`)."""
        self._causes[flag] = self._causes.get(flag, 0) + 1

    def remove_fault_cause(self, flag: FaultFlags) -> None:
        """One cause of a fault goes away."""
        count = self._causes.get(flag, 0) - 1
        if count > 0:
            self._causes[flag] = count
        else:
            self._causes.pop(flag, None)

    def freeze_encoder(self) -> None:
        """The encoder stops counting (undetected) until every freeze has ended."""
        self._freezes += 1
        self.motor.freeze_encoder()

    def unfreeze_encoder(self) -> None:
        """One freeze ends; the encoder counts again when none is left."""
        self._freezes -= 1
        if self._freezes > 0:
            self.motor.freeze_encoder()  # (a reboot in between unfroze it)
        else:
            self.motor.unfreeze_encoder()
