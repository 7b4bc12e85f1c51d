"""CRC-8 SAE J1850, the end-to-end checksum of every frame (as in AUTOSAR E2E profiles 1/11).

Parameters (the catalogue's CRC-8/SAE-J1850): polynomial 0x1D, initial value 0xFF, no bit
reflection, final XOR 0xFF; the check value over ASCII ``"123456789"`` is 0x4B.

The frame CRC (:func:`frame_crc`) covers the *data id* first, the 11-bit frame id as two bytes
little-endian (``id & 0xFF``, ``id >> 8``), then every payload byte except the CRC byte itself, in
order.  ``firmware_proto/c/mecanum_e2e.c`` implements the same for the firmware.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable

POLY = 0x1D
INIT = 0xFF
XOROUT = 0xFF
CHECK = 0x4B


def _table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        reg = byte
        for _ in range(8):
            reg = ((reg << 1) ^ POLY) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
        table.append(reg)
    return tuple(table)


#: ``TABLE[r ^ b]`` is the register after feeding byte ``b`` into register ``r``.
TABLE: tuple[int, ...] = _table()


def update(register: int, data: Iterable[int]) -> int:
    """Feed bytes into a CRC register (no final XOR): the building block of the others."""
    table = TABLE
    for byte in data:
        register = table[register ^ byte]
    return register


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 of ``data`` (init 0xFF, final XOR 0xFF)."""
    return update(INIT, data) ^ XOROUT


def data_id_register(frame_id: int) -> int:
    """The CRC register after the initial value and the data id (frame id, 2 bytes LE)."""
    return update(INIT, (frame_id & 0xFF, (frame_id >> 8) & 0xFF))


def frame_crc(frame_id: int, data: bytes, crc_index: int = 0) -> int:
    """The CRC a frame must carry: over the data id and ``data`` without byte ``crc_index``.

    :param frame_id: the frame's 11-bit arbitration id.
    :param data: the whole payload (the CRC byte's current value is ignored).
    :param crc_index: position of the CRC byte in the payload (0 in this protocol's DBC).
    """
    register = update(data_id_register(frame_id), data[:crc_index])
    return update(register, data[crc_index + 1 :]) ^ XOROUT


@functools.cache
def pair_table() -> tuple[int, ...]:
    """A 65,536-entry table that feeds two bytes at once.

    ``pair_table()[(b0 | b1 << 8) ^ r]`` is the register after feeding ``b0`` then ``b1`` into
    ``r``: the index is a little-endian 16-bit slice of the payload, so the codec can take it
    straight from the payload as an integer.
    """
    table = TABLE
    return tuple(table[table[i & 0xFF] ^ (i >> 8)] for i in range(1 << 16))
