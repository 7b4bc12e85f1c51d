"""The CAN wire protocol between the host and the wheel boards: DBC, codec, CRC, counters.

``mecanum.dbc`` is the single source of truth; :class:`~firmware_proto.codec.Codec` is compiled
from it, and ``c/`` holds the C codec generated from it for the firmware (README.md).  This
package never imports ``mecanum_drive``.
"""

from __future__ import annotations

from firmware_proto.codec import Codec, default_codec
from firmware_proto.counter import AliveCounter, AliveCounterChecker, CounterCheck, CounterStatus
from firmware_proto.crc import crc8_j1850
from firmware_proto.errors import (
    CrcError,
    DatabaseError,
    FrameLengthError,
    ProtocolError,
    UnknownFrameError,
    ValueRangeError,
)
from firmware_proto.layout import FrameInfo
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

__all__ = [
    "AliveCounter",
    "AliveCounterChecker",
    "BoardAction",
    "BoardControl",
    "BoardState",
    "Codec",
    "CommandMode",
    "CounterCheck",
    "CounterStatus",
    "CrcError",
    "DatabaseError",
    "EStop",
    "FaultFlags",
    "FeedbackFlags",
    "FrameInfo",
    "FrameLengthError",
    "ImuYawRate",
    "Message",
    "ProtocolError",
    "UnknownFrameError",
    "ValueRangeError",
    "WheelCommand",
    "WheelFeedback",
    "WheelStatus",
    "crc8_j1850",
    "default_codec",
]
