"""The simulated wheel firmware: four boards that speak firmware_proto exactly as real ones must.

Pure core (explicit time, deterministic for a seed)::

    firmware.WheelFirmware     one board's firmware (firmware_proto/README.md), nothing else
    motor.Motor                first-order speed response with limits, floor-quantized encoder
    hardware.SimulatedHardware the sensors the firmware reads; injected causes, frozen encoder
    link.CanLink               the board's link to the bus; frames dropped, corrupted, delayed
    board.WheelBoard           firmware + motor + hardware + link on one timeline; power
    traction.traction_map      the wheels' rolling speeds -> body twist, by traction (slip)
    robot.SimulatedRobot       four boards + exact SE(2) ground truth + fault injection
    faults, scenario           the injectable faults and their YAML timeline

Thin shell: :class:`~mecanum_drive.sim.runner.SimRunner` runs a robot on a python-can bus in a
1 kHz thread; ``mecanum-drive sim`` is the command line.  docs/sim.md describes it all.
"""

from __future__ import annotations

from mecanum_drive.sim.board import BoardSnapshot, WheelBoard
from mecanum_drive.sim.faults import (
    FAULT_TYPES,
    AddLatency,
    CorruptFrames,
    Fault,
    FaultRecord,
    FreezeEncoder,
    LatchFault,
    Reboot,
    SilenceFrames,
    Slip,
)
from mecanum_drive.sim.firmware import BoardHardware, BoardStats, Frame, WheelFirmware
from mecanum_drive.sim.hardware import SimulatedHardware, StatusReadings
from mecanum_drive.sim.link import CanLink
from mecanum_drive.sim.motor import Motor, MotorParams
from mecanum_drive.sim.robot import SimulatedRobot, TruthSample, WheelTruth
from mecanum_drive.sim.runner import RunnerStats, SimRunner
from mecanum_drive.sim.scenario import Scenario, ScenarioEvent, load_scenario, parse_scenario

__all__ = [
    "FAULT_TYPES",
    "AddLatency",
    "BoardHardware",
    "BoardSnapshot",
    "BoardStats",
    "CanLink",
    "CorruptFrames",
    "Fault",
    "FaultRecord",
    "Frame",
    "FreezeEncoder",
    "LatchFault",
    "Motor",
    "MotorParams",
    "Reboot",
    "RunnerStats",
    "Scenario",
    "ScenarioEvent",
    "SilenceFrames",
    "SimRunner",
    "SimulatedHardware",
    "SimulatedRobot",
    "Slip",
    "StatusReadings",
    "TruthSample",
    "WheelBoard",
    "WheelFirmware",
    "WheelTruth",
    "load_scenario",
    "parse_scenario",
]
