"""The faults the simulator can inject, as plain values.

Each fault is a frozen dataclass naming the wheel it affects.  :meth:`SimulatedRobot.inject`
applies one now, :meth:`SimulatedRobot.schedule` at a given time, and a scenario file
(:mod:`mecanum_drive.sim.scenario`) lists them on a timeline.  ``duration_s = None`` means "until
the simulation ends"; for :class:`LatchFault` it means a one-off latch (the cause goes away at
once, so ``ClearFaults`` clears it for good).

The fields, their types and bounds are the scenario file's schema (``fault:`` names the class by
its :data:`FAULT_TYPES` key).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from mecanum_drive.config import bounded
from mecanum_drive.core.wheels import Wheel

#: Which of a board's cyclic frames a fault acts on.
FrameSelection = Literal["feedback", "status", "all"]

#: Faults a board can latch, by their ``FaultFlags`` member name in lower case.
FaultName = Literal[
    "over_current",
    "over_temperature",
    "encoder_fault",
    "under_voltage",
    "command_timeout",
    "bad_command_frames",
    "estop",
]


@dataclass(frozen=True, slots=True)
class SilenceFrames:
    """The board stops sending its feedback and/or status frames (it keeps working)."""

    wheel: Wheel
    frames: FrameSelection = "all"
    duration_s: float | None = bounded(None, gt=0.0)

    def describe(self) -> str:
        return f"silence {self.frames} frames{_for(self.duration_s)}"


@dataclass(frozen=True, slots=True)
class LatchFault:
    """The board detects a fault and latches it.

    With ``duration_s`` the cause persists that long: a ``ClearFaults`` meanwhile latches the fault
    again.  Over-current, over-temperature and under-voltage also show in the status readings.
    """

    wheel: Wheel
    flag: FaultName
    duration_s: float | None = bounded(None, gt=0.0)

    def describe(self) -> str:
        cause = f", cause persists {self.duration_s:g} s" if self.duration_s is not None else ""
        return f"latch {self.flag}{cause}"


@dataclass(frozen=True, slots=True)
class FreezeEncoder:
    """The encoder stops counting (undetected by the board): position holds, velocity reads 0."""

    wheel: Wheel
    duration_s: float | None = bounded(None, gt=0.0)

    def describe(self) -> str:
        return f"freeze encoder{_for(self.duration_s)}"


@dataclass(frozen=True, slots=True)
class Slip:
    """The wheel's contact keeps only ``ground_fraction`` of its traction (1 grips, 0 none).

    Below 1 the wheel slips: the gripping wheels set the body's motion (three are enough) and
    this one only what they leave open (docs/sim.md, "Traction"); its encoder keeps turning with
    its motor.  A stiff speed loop holds the wheel at its command, so while the commands agree
    the slip is invisible and harmless; ``spin`` > 0 makes the drive over-run its command by
    that fraction while the slip lasts (a drive that needs the ground's load to hold its speed:
    the wheel spins up), and the encoders disagree.
    """

    wheel: Wheel
    ground_fraction: float = bounded(ge=0.0, le=1.0)
    duration_s: float | None = bounded(None, gt=0.0)
    spin: float = bounded(0.0, ge=0.0, le=10.0)

    def describe(self) -> str:
        spin = f", spins {100.0 * self.spin:g} % fast" if self.spin else ""
        return f"slip, traction {self.ground_fraction:g}{spin}{_for(self.duration_s)}"


@dataclass(frozen=True, slots=True)
class CorruptFrames:
    """The board's outgoing frames arrive corrupted: a flipped CRC bit, or one byte short.

    Ends after ``duration_s`` or ``count`` corrupted frames, whichever comes first (neither:
    never ends).
    """

    wheel: Wheel
    corruption: Literal["crc", "length"] = "crc"
    frames: FrameSelection = "all"
    duration_s: float | None = bounded(None, gt=0.0)
    count: int | None = bounded(None, ge=1)

    def describe(self) -> str:
        limit = f", {self.count} frames at most" if self.count is not None else ""
        return f"corrupt {self.frames} frames ({self.corruption}){limit}{_for(self.duration_s)}"


@dataclass(frozen=True, slots=True)
class AddLatency:
    """Frames to (``rx``) and/or from (``tx``) the board are delayed by ``latency_s``."""

    wheel: Wheel
    latency_s: float = bounded(gt=0.0, le=10.0)
    direction: Literal["rx", "tx", "both"] = "both"
    duration_s: float | None = bounded(None, gt=0.0)

    def describe(self) -> str:
        return f"add {self.latency_s * 1e3:g} ms latency ({self.direction}){_for(self.duration_s)}"


@dataclass(frozen=True, slots=True)
class Reboot:
    """The board resets: silent and deaf for ``downtime_s``, then ``IDLE`` with counters and
    encoder position at 0 and every latch cleared."""

    wheel: Wheel
    downtime_s: float = bounded(0.0, ge=0.0, le=60.0)

    def describe(self) -> str:
        return f"reboot (down {self.downtime_s:g} s)"


Fault = SilenceFrames | LatchFault | FreezeEncoder | Slip | CorruptFrames | AddLatency | Reboot

#: Scenario-file names of the fault types.
FAULT_TYPES: dict[str, type[Fault]] = {
    "silence": SilenceFrames,
    "latch_fault": LatchFault,
    "freeze_encoder": FreezeEncoder,
    "slip": Slip,
    "corrupt": CorruptFrames,
    "latency": AddLatency,
    "reboot": Reboot,
}


@dataclass(frozen=True, slots=True)
class FaultRecord:
    """One injected fault, as logged: when it started or ended, on which wheel, what.

    :param time_s: simulation time of the event, s (the robot's clock).
    :param event: ``start`` when applied, ``end`` when its duration ran out.
    """

    time_s: float
    event: Literal["start", "end"]
    fault: Fault

    @property
    def wheel(self) -> Wheel:
        return self.fault.wheel

    def describe(self, origin_s: float = 0.0) -> str:
        """One line for the log; times relative to ``origin_s`` (the simulation's start)."""
        verb = "" if self.event == "start" else "end of: "
        when = self.time_s - origin_s
        return f"t={when:.4f} s {self.fault.wheel.value}: {verb}{self.fault.describe()}"


def _for(duration_s: float | None) -> str:
    return f" for {duration_s:g} s" if duration_s is not None else ""
