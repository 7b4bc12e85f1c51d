"""The error hierarchy: what each error carries, and which ``except`` clauses catch it."""

from __future__ import annotations

import pytest

from firmware_proto.codec import default_codec
from firmware_proto.crc import frame_crc
from firmware_proto.errors import CrcError, FrameLengthError, ProtocolError
from firmware_proto.messages import CommandMode, WheelCommand


@pytest.mark.parametrize("error", [FrameLengthError, CrcError])
def test_errors_mismatch_carries_expected_actual_and_id(
    error: type[FrameLengthError | CrcError],
) -> None:
    exc = error("bad frame", arbitration_id=0x021, expected=4, actual=3)
    assert (exc.arbitration_id, exc.expected, exc.actual) == (0x021, 4, 3)
    assert str(exc) == "bad frame"
    assert isinstance(exc, ProtocolError)
    assert isinstance(exc, ValueError)
    bare = error("no frame")
    assert (bare.arbitration_id, bare.expected, bare.actual) == (None, None, None)


def test_errors_length_and_crc_errors_do_not_catch_each_other() -> None:
    assert not issubclass(CrcError, FrameLengthError)
    assert not issubclass(FrameLengthError, CrcError)


def test_errors_codec_crc_error_names_computed_and_received_crc() -> None:
    codec = default_codec()
    frame_id, data = codec.encode(WheelCommand(1, 1.0, CommandMode.VELOCITY, 0))
    corrupted = bytes([data[0] ^ 1]) + data[1:]
    with pytest.raises(CrcError) as crc:
        codec.decode(frame_id, corrupted)
    # expected: the CRC over the frame as received (byte 0 is not covered); actual: byte 0.
    assert (crc.value.expected, crc.value.actual) == (frame_crc(frame_id, corrupted), data[0] ^ 1)
