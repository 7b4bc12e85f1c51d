"""Hand-written CAN frames for the simulator's tests, straight from the DBC's bit layout.

The simulator is tested against these, not against the codec it uses, so a codec bug cannot hide
a firmware bug (or the reverse).  Layouts (firmware_proto/mecanum.dbc, Intel byte order): byte 0
CRC-8 SAE J1850 over the id (2 bytes LE) and bytes 1..; the low nibble of byte 1 the counter.
The tests at the bottom check these helpers against the real codec, byte for byte.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

from firmware_proto.codec import DEFAULT_DBC, Codec
from firmware_proto.crc import frame_crc

ESTOP_ID = 0x000
BOARD_CONTROL_ID = 0x010
WHEEL_COMMAND_BASE = 0x020
WHEEL_STATUS_BASE = 0x030
WHEEL_FEEDBACK_BASE = 0x040

ARM, DISARM, CLEAR_FAULTS = 1, 2, 3
HOLD, VELOCITY = 0, 1
IDLE, ARMED, FAULT = 0, 1, 2
# Fault bits of WheelStatus byte 2.
OVER_CURRENT, OVER_TEMPERATURE, ENCODER_FAULT, COMMAND_TIMEOUT = 0x01, 0x02, 0x04, 0x08
UNDER_VOLTAGE, BAD_COMMAND_FRAMES, ESTOP = 0x10, 0x20, 0x40


def with_crc(arbitration_id: int, body: bytes) -> bytes:
    """``body`` (bytes 1..) with its CRC byte in front."""
    data = b"\x00" + body
    return bytes([frame_crc(arbitration_id, data)]) + body


def estop(counter: int = 0) -> tuple[int, bytes]:
    return ESTOP_ID, with_crc(ESTOP_ID, bytes([counter & 0xF]))


def board_control(action: int, counter: int, node: int | None) -> tuple[int, bytes]:
    target, every = (0, 1) if node is None else (node, 0)
    body = bytes([(counter & 0xF) | (action << 4), target | (every << 4)])
    return BOARD_CONTROL_ID, with_crc(BOARD_CONTROL_ID, body)


def wheel_command(
    node: int, velocity_radps: float, counter: int, mode: int = VELOCITY
) -> tuple[int, bytes]:
    arbitration_id = WHEEL_COMMAND_BASE + node
    body = bytes([(counter & 0xF) | (mode << 4)]) + struct.pack("<h", round(velocity_radps * 1e3))
    return arbitration_id, with_crc(arbitration_id, body)


@dataclass(frozen=True)
class Feedback:
    node: int
    counter: int
    armed: bool
    faulted: bool
    limited: bool
    velocity_radps: float
    position_counts: int
    restarted: bool = False
    sample_ticks: int = 0


#: WheelFeedback's wrapping fields: Position is bits 32-50 (signed), SampleTime bits 51-63
#: (unsigned, 50 us per tick).
POSITION_BITS = 19
SAMPLE_TICK_S = 50e-6
SAMPLE_WRAP = 1 << 13


def wrap19(counts: int) -> int:
    """An unbounded count as the 19-bit Position field carries it."""
    half = 1 << (POSITION_BITS - 1)
    return (counts + half) % (2 * half) - half


@dataclass(frozen=True)
class Status:
    node: int
    counter: int
    state: int
    faults: int
    rejected_frames: int
    bus_voltage_v: float
    motor_current_a: float
    temperature_c: float
    firmware: tuple[int, int]


def crc_ok(arbitration_id: int, data: bytes) -> bool:
    return frame_crc(arbitration_id, data) == data[0]


def parse_feedback(arbitration_id: int, data: bytes) -> Feedback:
    assert WHEEL_FEEDBACK_BASE <= arbitration_id < WHEEL_FEEDBACK_BASE + 16
    assert len(data) == 8, data.hex()
    assert crc_ok(arbitration_id, data), f"bad CRC {data.hex()}"
    velocity_raw, tail = struct.unpack_from("<hI", data, 2)
    return Feedback(
        node=arbitration_id - WHEEL_FEEDBACK_BASE,
        counter=data[1] & 0xF,
        armed=bool(data[1] & 0x10),
        faulted=bool(data[1] & 0x20),
        limited=bool(data[1] & 0x40),
        velocity_radps=velocity_raw / 1e3,
        position_counts=wrap19(tail & ((1 << POSITION_BITS) - 1)),
        restarted=bool(data[1] & 0x80),
        sample_ticks=tail >> POSITION_BITS,
    )


def parse_status(arbitration_id: int, data: bytes) -> Status:
    assert WHEEL_STATUS_BASE <= arbitration_id < WHEEL_STATUS_BASE + 16
    assert len(data) == 8, data.hex()
    assert crc_ok(arbitration_id, data), f"bad CRC {data.hex()}"
    return Status(
        node=arbitration_id - WHEEL_STATUS_BASE,
        counter=data[1] & 0xF,
        state=(data[1] >> 4) & 0x3,
        faults=data[2] & 0x7F,
        rejected_frames=data[3],
        bus_voltage_v=data[4] * 0.25,
        motor_current_a=struct.unpack_from("<b", data, 5)[0] * 0.25,
        temperature_c=data[6] - 40.0,
        firmware=(data[7] & 0xF, data[7] >> 4),
    )


def is_feedback(arbitration_id: int) -> bool:
    return WHEEL_FEEDBACK_BASE <= arbitration_id < WHEEL_FEEDBACK_BASE + 16


def is_status(arbitration_id: int) -> bool:
    return WHEEL_STATUS_BASE <= arbitration_id < WHEEL_STATUS_BASE + 16


# ------------------------------------------------------------------------------------------------
# The helpers agree with the codec (so a layout misunderstanding here fails loudly).
# ------------------------------------------------------------------------------------------------


def test_sim_frames_helpers_match_the_codec() -> None:
    from firmware_proto.codec import default_codec
    from firmware_proto.messages import (
        BoardAction,
        BoardControl,
        BoardState,
        CommandMode,
        EStop,
        FaultFlags,
        FeedbackFlags,
        WheelCommand,
        WheelFeedback,
        WheelStatus,
    )

    codec = default_codec()
    assert codec.encode(EStop(counter=5)) == estop(5)
    assert codec.encode(BoardControl(node_id=3, action=BoardAction.ARM, counter=9)) == (
        board_control(ARM, 9, 3)
    )
    assert codec.encode(
        BoardControl(node_id=None, action=BoardAction.CLEAR_FAULTS, counter=15)
    ) == board_control(CLEAR_FAULTS, 15, None)
    assert codec.encode(
        WheelCommand(node_id=2, velocity_radps=-12.345, mode=CommandMode.VELOCITY, counter=4)
    ) == wheel_command(2, -12.345, 4)
    fb_id, fb_data = codec.encode(
        WheelFeedback(
            node_id=1,
            position_counts=-123456,
            velocity_radps=3.25,
            flags=FeedbackFlags.ARMED | FeedbackFlags.LIMITED | FeedbackFlags.RESTARTED,
            counter=11,
            sample_time_s=0.31415,
        )
    )
    assert parse_feedback(fb_id, fb_data) == Feedback(
        1, 11, True, False, True, 3.25, -123456, True, 6283
    )
    st_id, st_data = codec.encode(
        WheelStatus(
            node_id=3,
            state=BoardState.FAULT,
            faults=FaultFlags.ESTOP | FaultFlags.OVER_CURRENT,
            bus_voltage_v=24.0,
            motor_current_a=-1.5,
            temperature_c=35.0,
            firmware_major=1,
            firmware_minor=2,
            rejected_frames=7,
            counter=6,
        )
    )
    assert parse_status(st_id, st_data) == Status(
        3, 6, FAULT, ESTOP | OVER_CURRENT, 7, 24.0, -1.5, 35.0, (1, 2)
    )


def test_sim_frames_crc_detects_a_flipped_bit() -> None:
    arbitration_id, data = wheel_command(0, 1.0, 0)
    assert crc_ok(arbitration_id, data)
    assert not crc_ok(arbitration_id, bytes([data[0] ^ 1]) + data[1:])
    with pytest.raises(AssertionError):
        parse_feedback(WHEEL_FEEDBACK_BASE, bytes(8))  # all zeros: wrong CRC


IMU_YAW_RATE_ID = 0x050


def parse_imu(arbitration_id: int, data: bytes) -> tuple[int, bool, float]:
    """(counter, valid, yaw rate in rad/s) of an ImuYawRate frame."""
    assert arbitration_id == IMU_YAW_RATE_ID
    assert len(data) == 4, data.hex()
    assert crc_ok(arbitration_id, data), f"bad CRC {data.hex()}"
    return data[1] & 0xF, bool(data[1] & 0x10), struct.unpack_from("<h", data, 2)[0] * 0.0005


def test_sim_frames_imu_helper_matches_the_codec() -> None:
    from firmware_proto.codec import default_codec
    from firmware_proto.messages import ImuYawRate

    frame = default_codec().encode(ImuYawRate(yaw_rate_radps=-1.2345, valid=True, counter=9))
    counter, valid, yaw_rate = parse_imu(*frame)
    assert (counter, valid) == (9, True)
    assert yaw_rate == pytest.approx(-1.2345, abs=0.00025)


def codec_with(tmp_path: Path, replacements: Mapping[str, str]) -> Codec:
    """A codec of the packaged DBC with some of its text replaced (e.g. a signal's range)."""
    text = DEFAULT_DBC.read_text(encoding="utf-8")
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / "variant.dbc"
    path.write_text(text, encoding="utf-8")
    return Codec.from_dbc(path)
