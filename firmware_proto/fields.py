"""Which DBC signal carries each message field: the one table between Python and DBC names.

Python fields follow PEP 8 and carry units (``velocity_radps``); DBC signals follow DBC
convention (``VelocitySetpoint``).  :data:`FIELD_SIGNALS` maps one to the other, and says *how*
a field is carried (an integer, a scaled float, an enum, flags, ...).  It names signals only:
ids, positions, widths, scales and ranges are read from the DBC (:mod:`firmware_proto.layout`
checks that the DBC and this table agree, signal by signal).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import TypeAlias

from firmware_proto.messages import (
    BoardAction,
    BoardControl,
    BoardState,
    CommandMode,
    EStop,
    FaultFlags,
    FeedbackFlags,
    ImuYawRate,
    Message,
    WheelCommand,
    WheelFeedback,
    WheelStatus,
)

#: Signals every message carries: the CRC byte (the codec's own) and the alive counter.
CRC_SIGNAL = "Crc"
COUNTER_SIGNAL = "Counter"

MessageType: TypeAlias = type[Message]


@dataclass(frozen=True, slots=True)
class Raw:
    """An integer field carried as the signal's raw value (scale 1, offset 0)."""

    signal: str


@dataclass(frozen=True, slots=True)
class Scaled:
    """A float field: ``physical = raw * scale + offset``, rounded to the nearest raw value."""

    signal: str


@dataclass(frozen=True, slots=True)
class Choice:
    """An enum field; member names and values equal the signal's value table."""

    signal: str
    enum: type[IntEnum]


@dataclass(frozen=True, slots=True)
class Flags:
    """An IntFlag field, one 1-bit signal per member (member name -> signal name)."""

    flags: type[IntFlag]
    signals: Mapping[str, str]


@dataclass(frozen=True, slots=True)
class Bit:
    """A bool field carried in a 1-bit signal."""

    signal: str


@dataclass(frozen=True, slots=True)
class Target:
    """``node_id: int | None`` in the payload: a node signal, and a 1-bit "all nodes" signal."""

    node_signal: str
    all_signal: str


@dataclass(frozen=True, slots=True)
class NodeFromId:
    """``node_id`` carried by the frame id (``id = base_id + node_id``), not by the payload."""


Binding: TypeAlias = Raw | Scaled | Choice | Flags | Bit | Target | NodeFromId

#: Python field -> DBC signal(s), per message, in dataclass field order.  The ``Crc`` signal is
#: the codec's own; every other signal of the DBC is bound exactly once (checked).
FIELD_SIGNALS: dict[MessageType, dict[str, Binding]] = {
    EStop: {"counter": Raw(COUNTER_SIGNAL)},
    BoardControl: {
        "node_id": Target("TargetNode", "AllBoards"),
        "action": Choice("Action", BoardAction),
        "counter": Raw(COUNTER_SIGNAL),
    },
    WheelCommand: {
        "node_id": NodeFromId(),
        "velocity_radps": Scaled("VelocitySetpoint"),
        "mode": Choice("Mode", CommandMode),
        "counter": Raw(COUNTER_SIGNAL),
    },
    WheelStatus: {
        "node_id": NodeFromId(),
        "state": Choice("State", BoardState),
        "faults": Flags(
            FaultFlags,
            {
                "OVER_CURRENT": "FaultOverCurrent",
                "OVER_TEMPERATURE": "FaultOverTemperature",
                "ENCODER_FAULT": "FaultEncoder",
                "COMMAND_TIMEOUT": "FaultCommandTimeout",
                "UNDER_VOLTAGE": "FaultUnderVoltage",
                "BAD_COMMAND_FRAMES": "FaultBadCommandFrames",
                "ESTOP": "FaultEStop",
            },
        ),
        "bus_voltage_v": Scaled("BusVoltage"),
        "motor_current_a": Scaled("MotorCurrent"),
        "temperature_c": Scaled("Temperature"),
        "firmware_major": Raw("FirmwareMajor"),
        "firmware_minor": Raw("FirmwareMinor"),
        "rejected_frames": Raw("RejectedFrames"),
        "counter": Raw(COUNTER_SIGNAL),
    },
    WheelFeedback: {
        "node_id": NodeFromId(),
        "position_counts": Raw("Position"),
        "velocity_radps": Scaled("Velocity"),
        "flags": Flags(
            FeedbackFlags,
            {"ARMED": "Armed", "FAULT": "Faulted", "LIMITED": "Limited", "RESTARTED": "Restarted"},
        ),
        "counter": Raw(COUNTER_SIGNAL),
        "sample_time_s": Scaled("SampleTime"),
    },
    ImuYawRate: {
        "yaw_rate_radps": Scaled("YawRate"),
        "valid": Bit("Valid"),
        "counter": Raw(COUNTER_SIGNAL),
    },
}
