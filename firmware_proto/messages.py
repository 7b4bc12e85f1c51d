"""The protocol's messages as typed, immutable Python values (what the codec encodes and decodes).

Fields are in SI units and Python names; ``firmware_proto.codec`` holds the one table that maps
them to the DBC's signals, and the DBC (``mecanum.dbc``) holds every id, bit position, scale and
range.  The enum values below mirror the DBC's value tables; the codec checks at construction
that they agree, name by name and value by value.

Speeds and positions are in the board's own sign (``board = direction * wheel``, see
docs/architecture.md).  Message objects are not validated when they are built (they are built
at up to 8 kHz); :meth:`~firmware_proto.codec.Codec.encode` validates every field.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Any, TypeAlias


class BoardState(IntEnum):
    """A wheel board's state (``WheelStatus.State``; README "States")."""

    IDLE = 0
    ARMED = 1
    FAULT = 2


class CommandMode(IntEnum):
    """What a board does with a ``WheelCommand`` while ARMED."""

    #: Target speed zero; the board stays armed.
    HOLD = 0
    #: Follow ``velocity_radps``.
    VELOCITY = 1


class BoardAction(IntEnum):
    """A state transition requested with ``BoardControl``."""

    ARM = 1
    DISARM = 2
    CLEAR_FAULTS = 3


class FaultFlags(IntFlag):
    """Latched faults of a board (``WheelStatus.Fault*``); they stay set until CLEAR_FAULTS."""

    OVER_CURRENT = 0x01
    OVER_TEMPERATURE = 0x02
    ENCODER_FAULT = 0x04
    COMMAND_TIMEOUT = 0x08
    UNDER_VOLTAGE = 0x10
    BAD_COMMAND_FRAMES = 0x20
    ESTOP = 0x40


class FeedbackFlags(IntFlag):
    """Status bits carried by every ``WheelFeedback`` frame."""

    #: The board is ARMED.
    ARMED = 0x01
    #: The board is in FAULT (the next ``WheelStatus`` says which fault).
    FAULT = 0x02
    #: The board limits the motor: setpoint beyond its maximum speed, or current limit active.
    LIMITED = 0x04
    #: The board's ``SampleTime`` has not wrapped since its reset (its first 409.6 ms): a
    #: receiver that sees it set again, or sees the time go back while it is set, saw a reboot.
    RESTARTED = 0x08


@dataclass(frozen=True, slots=True)
class WheelCommand:
    """Host to one board, every control cycle: the wheel's velocity setpoint.

    :param node_id: the board's node id (0..15); the frame id derives from it.
    :param velocity_radps: setpoint in rad/s, board sign; resolution 0.001 rad/s,
        range +-32.767 rad/s.
    :param mode: HOLD (target zero) or VELOCITY (follow ``velocity_radps``).
    :param counter: 4-bit alive counter (0..15).
    """

    node_id: int
    velocity_radps: float
    mode: CommandMode
    counter: int


@dataclass(frozen=True, slots=True)
class WheelFeedback:
    """Board to host, cyclic (up to 1 kHz): encoder position, its sample time, measured velocity.

    Position and sample time are wrapping fields, as they are on the wire (README "Counters and
    wrap-around"); :class:`~mecanum_drive.bus.receiver.FrameReceiver` unwraps them per board.

    :param node_id: the sending board's node id (0..15).
    :param position_counts: motor encoder position in raw counts, the low 19 bits of the
        board's count read as signed (-2**18..2**18-1, wrapping modulo 2**19).
    :param velocity_radps: measured wheel velocity in rad/s, board sign (0.001 rad/s LSB).
    :param flags: :class:`FeedbackFlags`.
    :param counter: 4-bit alive counter (0..15).
    :param sample_time_s: the board's clock when it latched the position, s since its reset,
        wrapping modulo 0.4096 s (50 us LSB).
    """

    node_id: int
    position_counts: int
    velocity_radps: float
    flags: FeedbackFlags
    counter: int
    sample_time_s: float = 0.0


@dataclass(frozen=True, slots=True)
class WheelStatus:
    """Board to host, about 10 Hz: the heartbeat.

    :param node_id: the sending board's node id (0..15).
    :param state: :class:`BoardState`.
    :param faults: the latched :class:`FaultFlags`.
    :param bus_voltage_v: supply voltage in V (0.25 V LSB, 0..63.75 V).
    :param motor_current_a: motor current in A (0.25 A LSB, -32..31.75 A).
    :param temperature_c: temperature in degrees Celsius (1 degC LSB, -40..215 degC).
    :param firmware_major: protocol version the firmware implements (0..15).
    :param firmware_minor: firmware release within that protocol version (0..15).
    :param rejected_frames: rejected command frames since power-up, modulo 256.
    :param counter: 4-bit alive counter (0..15).
    """

    node_id: int
    state: BoardState
    faults: FaultFlags
    bus_voltage_v: float
    motor_current_a: float
    temperature_c: float
    firmware_major: int
    firmware_minor: int
    rejected_frames: int
    counter: int


@dataclass(frozen=True, slots=True)
class EStop:
    """Host broadcast, highest priority: every board stops at once and latches ESTOP.

    :param counter: 4-bit alive counter (0..15).
    """

    counter: int


@dataclass(frozen=True, slots=True)
class BoardControl:
    """Host to one board or to all: arm, disarm, clear faults.

    :param node_id: the board addressed (0..15), or None for every board.
    :param action: :class:`BoardAction`.
    :param counter: 4-bit alive counter (0..15), one sequence for all boards.
    """

    node_id: int | None
    action: BoardAction
    counter: int


@dataclass(frozen=True, slots=True)
class ImuYawRate:
    """Optional chassis IMU to host: yaw rate about body z (REP-103, CCW positive).

    :param yaw_rate_radps: yaw rate in rad/s (0.0005 rad/s LSB, +-16.3835 rad/s).
    :param valid: False while the IMU has no valid measurement.
    :param counter: 4-bit alive counter (0..15).
    """

    yaw_rate_radps: float
    valid: bool
    counter: int


Message: TypeAlias = WheelCommand | WheelFeedback | WheelStatus | EStop | BoardControl | ImuYawRate

#: Every message class, by its DBC name (the DBC names the messages exactly like the classes).
MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.__name__: cls
    for cls in (EStop, BoardControl, WheelCommand, WheelStatus, WheelFeedback, ImuYawRate)
}

_POSITION_MODULUS = 1 << 32


def wrap_position_counts(counts: int) -> int:
    """An unbounded encoder count folded into the wire's signed 32-bit range (modulo 2**32)."""
    return (counts + (1 << 31)) % _POSITION_MODULUS - (1 << 31)


def wrap_signed(value: int, bits: int) -> int:
    """``value`` folded into the signed range of a ``bits``-wide two's-complement field."""
    half = 1 << (bits - 1)
    return (value + half) % (half << 1) - half


def position_delta_counts(new_counts: int, old_counts: int) -> int:
    """Counts moved from ``old_counts`` to ``new_counts``, across the 32-bit wrap.

    The difference modulo 2**32 read as signed 32-bit: correct while the encoder moves less
    than 2**31 counts between two samples.
    """
    return wrap_position_counts(new_counts - old_counts)


def message_to_dict(message: Message) -> dict[str, Any]:
    """A message as plain JSON-able data: enums by name, flags as a list of names."""
    out: dict[str, Any] = {}
    for fld in dataclasses.fields(message):
        value = getattr(message, fld.name)
        if isinstance(value, IntFlag):
            out[fld.name] = [m.name for m in type(value) if m in value]
        elif isinstance(value, IntEnum):
            out[fld.name] = value.name
        else:
            out[fld.name] = value
    return out


def message_from_dict(name: str, data: dict[str, Any]) -> Message:
    """The inverse of :func:`message_to_dict`, for the message class called ``name``.

    :raises KeyError: unknown message name, field, enum or flag name.
    """
    cls = MESSAGE_TYPES[name]
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for fld in dataclasses.fields(cls):
        tp, value = hints[fld.name], data[fld.name]
        if isinstance(tp, type) and issubclass(tp, IntFlag):
            flags = tp(0)
            for flag_name in value:
                flags |= tp[flag_name]
            value = flags
        elif isinstance(tp, type) and issubclass(tp, IntEnum):
            value = tp[value]
        values[fld.name] = value
    return cls(**values)
