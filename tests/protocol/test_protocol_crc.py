"""CRC-8 SAE J1850 and the frame CRC over the data id."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from firmware_proto import crc
from firmware_proto.crc import crc8_j1850, frame_crc


def _bitwise(data: bytes) -> int:
    """The textbook MSB-first CRC, independent of the table."""
    reg = 0xFF
    for byte in data:
        reg ^= byte
        for _ in range(8):
            reg = ((reg << 1) ^ 0x1D) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
    return reg ^ 0xFF


def test_crc_check_value_is_0x4b() -> None:
    # The catalogue's CRC-8/SAE-J1850 check value.
    assert crc8_j1850(b"123456789") == 0x4B == crc.CHECK


def test_crc_known_values() -> None:
    # Empty input: init 0xFF, xor-out 0xFF -> 0x00.  The others are the examples of AUTOSAR's
    # CRC library specification (SWS_Crc, CRC-8 SAE J1850).
    assert crc8_j1850(b"") == 0x00
    assert crc8_j1850(bytes(4)) == 0x59
    assert crc8_j1850(b"\xf2\x01\x83") == 0x37
    assert crc8_j1850(b"\xff\xff\xff\xff") == 0x74


@given(st.binary(max_size=64))
def test_crc_table_equals_bitwise(data: bytes) -> None:
    assert crc8_j1850(data) == _bitwise(data)


@given(st.integers(0, 0x7FF), st.binary(min_size=1, max_size=8), st.data())
def test_crc_frame_covers_data_id_then_payload_without_crc_byte(
    frame_id: int, data: bytes, draw: st.DataObject
) -> None:
    index = draw.draw(st.integers(0, len(data) - 1))
    rest = data[:index] + data[index + 1 :]
    expected = _bitwise(bytes([frame_id & 0xFF, frame_id >> 8]) + rest)
    assert frame_crc(frame_id, data, index) == expected
    # The CRC byte's own value does not matter.
    changed = data[:index] + bytes([data[index] ^ 0xFF]) + data[index + 1 :]
    assert frame_crc(frame_id, changed, index) == expected


def test_crc_data_id_distinguishes_nodes() -> None:
    body = b"\x00\x15\xe8\x03"
    assert frame_crc(0x022, body) != frame_crc(0x023, body)


@given(st.integers(0, 255), st.integers(0, 255), st.integers(0, 255))
def test_crc_pair_table_feeds_two_bytes(register: int, b0: int, b1: int) -> None:
    table = crc.pair_table()
    assert table[(b0 | b1 << 8) ^ register] == crc.update(register, (b0, b1))
