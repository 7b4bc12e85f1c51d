"""Exceptions raised by firmware_proto.

Hierarchy::

    ProtocolError (ValueError)
    ├── UnknownFrameError      an arbitration id (or message name/class) the DBC does not define
    ├── FrameLengthError       a data length other than the message's DLC
    ├── CrcError               the CRC-8 byte does not match the frame id and payload
    ├── ValueRangeError        decode: a raw value outside its range or undefined (enum);
    │                          encode: a value that cannot be encoded (range, NaN, type)
    └── DatabaseError          the DBC breaks a rule the codec relies on (at construction)

``FrameLengthError`` and ``CrcError`` carry ``expected`` and ``actual``; they share that
constructor through a private base class, which is not part of the hierarchy users catch.

:meth:`firmware_proto.codec.Codec.decode` raises nothing but these, whatever the input, so a
receive thread catches :class:`ProtocolError` per frame, counts it and goes on.  Every error
carries the ``arbitration_id`` of the frame (None when there is no frame, e.g. a bad DBC).
"""

from __future__ import annotations


class ProtocolError(ValueError):
    """Base class of every error raised by firmware_proto.

    :param text: what went wrong, naming the message, the field or signal and the bad value.
    :param arbitration_id: the frame's 11-bit id, when the error is about a frame.
    """

    def __init__(self, text: str, *, arbitration_id: int | None = None) -> None:
        super().__init__(text)
        self.arbitration_id = arbitration_id


class UnknownFrameError(ProtocolError):
    """The arbitration id, message name or message class is not defined by the DBC."""


class _MismatchError(ProtocolError):
    """A received value that differs from the one the frame requires.

    :param expected: the value required (None where it is not known).
    :param actual: the value received.
    """

    def __init__(
        self,
        text: str,
        *,
        arbitration_id: int | None = None,
        expected: int | None = None,
        actual: int | None = None,
    ) -> None:
        super().__init__(text, arbitration_id=arbitration_id)
        self.expected = expected
        self.actual = actual


class FrameLengthError(_MismatchError):
    """The frame's data length differs from the message's DLC.

    :param expected: the DLC the DBC defines (None when the id itself was unknown).
    :param actual: the length received.
    """


class CrcError(_MismatchError):
    """The CRC byte does not match the CRC computed over the frame id and the payload.

    :param expected: the CRC computed from the frame.
    :param actual: the CRC byte received.
    """


class ValueRangeError(ProtocolError):
    """A value outside its defined range: undefined on decode, or unencodable on encode.

    :param field: the Python field (``velocity_radps``) or DBC signal (``Mode``) concerned.
    """

    def __init__(
        self, text: str, *, arbitration_id: int | None = None, field: str | None = None
    ) -> None:
        super().__init__(text, arbitration_id=arbitration_id)
        self.field = field


class DatabaseError(ProtocolError):
    """The DBC cannot be loaded, or breaks a rule the codec relies on."""
