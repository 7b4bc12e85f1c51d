"""The Python codec: round trips, typed errors on any input, hand-computed frames, ids, filters."""

from __future__ import annotations

import contextlib
import math
from dataclasses import fields, replace
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_proto.codec import Codec, default_codec
from firmware_proto.crc import frame_crc
from firmware_proto.errors import (
    CrcError,
    FrameLengthError,
    ProtocolError,
    UnknownFrameError,
    ValueRangeError,
)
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
    message_from_dict,
    message_to_dict,
    position_delta_counts,
    wrap_position_counts,
)
from firmware_proto.rounding import scaled_to_raw

CODEC = default_codec()

nodes = st.integers(0, 15)
counters = st.integers(0, 15)


def flags_of(flag_type: Any) -> st.SearchStrategy[Any]:
    members = list(flag_type)
    return st.lists(st.sampled_from(members), unique=True).map(
        lambda chosen: flag_type(sum(int(m) for m in chosen))
    )


def physical(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


messages: st.SearchStrategy[Message] = st.one_of(
    st.builds(
        WheelCommand, nodes, physical(-32.767, 32.767), st.sampled_from(CommandMode), counters
    ),
    st.builds(
        WheelFeedback,
        nodes,
        st.integers(-(2**18), 2**18 - 1),
        physical(-32.767, 32.767),
        flags_of(FeedbackFlags),
        counters,
        physical(0.0, 0.40955),
    ),
    st.builds(
        WheelStatus,
        nodes,
        st.sampled_from(BoardState),
        flags_of(FaultFlags),
        physical(0.0, 63.75),
        physical(-32.0, 31.75),
        physical(-40.0, 215.0),
        st.integers(0, 15),
        st.integers(0, 15),
        st.integers(0, 255),
        counters,
    ),
    st.builds(EStop, counters),
    st.builds(BoardControl, st.none() | nodes, st.sampled_from(BoardAction), counters),
    st.builds(ImuYawRate, physical(-16.3835, 16.3835), st.booleans(), counters),
)  # fmt: skip

#: The LSB of every float field (from the DBC's scales), for "equal within one LSB".
LSB = {
    (WheelCommand, "velocity_radps"): 0.001,
    (WheelFeedback, "velocity_radps"): 0.001,
    (WheelFeedback, "sample_time_s"): 0.00005,
    (WheelStatus, "bus_voltage_v"): 0.25,
    (WheelStatus, "motor_current_a"): 0.25,
    (WheelStatus, "temperature_c"): 1.0,
    (ImuYawRate, "yaw_rate_radps"): 0.0005,
}

ALL_IDS = sorted(i for frame in CODEC.frames for i in frame.frame_ids)


@given(messages)
def test_codec_round_trip_within_one_lsb(message: Message) -> None:
    frame_id, data = CODEC.encode(message)
    decoded = CODEC.decode(frame_id, data)
    assert type(decoded) is type(message)
    for fld in fields(message):
        before, after = getattr(message, fld.name), getattr(decoded, fld.name)
        lsb = LSB.get((type(message), fld.name))
        if lsb is None:
            assert after == before, fld.name
        else:
            # Rounded to the nearest LSB: at most half an LSB away.
            assert abs(after - before) <= lsb / 2 + 1e-9, fld.name
    # A decoded message encodes to the very same frame.
    assert CODEC.encode(decoded) == (frame_id, data)


@given(messages)
def test_codec_matches_cantools_bit_placement(message: Message) -> None:
    frame_id, data = CODEC.encode(message)
    name = type(message).__name__
    # Raw values rounded as the codec rounds (README "Rounding"): cantools' own scaling takes a
    # tie to the even raw value (temperature 2.5 degC: 42, not 43), which is not what is
    # compared here, the bit placement.
    layouts = CODEC.signal_layouts(name)
    signals = {
        signal: scaled_to_raw(value, layouts[signal].scale, layouts[signal].offset)
        for signal, value in CODEC.to_signals(message).items()
    }
    raw = bytearray(CODEC.database.encode_message(name, {**signals, "Crc": 0}, scaling=False))
    raw[0] = frame_crc(frame_id, bytes(raw))
    assert bytes(raw) == data


@given(st.sampled_from(ALL_IDS), st.binary(max_size=12))
def test_codec_random_bytes_raise_only_typed_errors(frame_id: int, data: bytes) -> None:
    try:
        message = CODEC.decode(frame_id, data)
    except ProtocolError:
        return
    assert CODEC.decode(*CODEC.encode(message)) == message


@given(st.sampled_from(ALL_IDS), st.binary(min_size=1, max_size=8))
def test_codec_random_payload_with_valid_crc_raises_only_range_errors(
    frame_id: int, body: bytes
) -> None:
    info, _ = CODEC.identify(frame_id)
    data = (body + bytes(8))[: info.dlc]
    data = bytes([frame_crc(frame_id, data)]) + data[1:]
    try:
        message = CODEC.decode(frame_id, data)
    except ValueRangeError:
        return
    # Reserved bits are ignored, so re-encoding may clear them; the content survives.
    assert CODEC.decode(*CODEC.encode(message)) == message


@given(st.integers(-(2**40), 2**40) | st.none() | st.text(max_size=3), st.binary(max_size=9))
def test_codec_any_id_raises_only_typed_errors(frame_id: Any, data: bytes) -> None:
    with contextlib.suppress(ProtocolError):
        CODEC.decode(frame_id, data)


@pytest.mark.parametrize("data", ["not bytes", None, 42, [1, 2, 3, 4]])
def test_codec_non_bytes_data_raises_a_protocol_error(data: Any) -> None:
    with pytest.raises(ProtocolError):
        CODEC.decode(0x020, data)


def test_codec_wheel_command_hand_computed() -> None:
    # Node 2 -> id 0x020 + 2.  Byte 1 = counter 5 | mode VELOCITY (1) << 4 = 0x15;
    # bytes 2-3 = 1.0 rad/s / 0.001 = 1000 = 0x03E8 little-endian.
    frame_id, data = CODEC.encode(WheelCommand(2, 1.0, CommandMode.VELOCITY, 5))
    assert frame_id == 0x022
    assert data[1:] == bytes([0x15, 0xE8, 0x03])
    assert data[0] == frame_crc(0x022, data)
    # -1.5 rad/s -> -1500 = 0xFA24 as int16.
    _, data = CODEC.encode(WheelCommand(0, -1.5, CommandMode.VELOCITY, 0))
    assert data[1:] == bytes([0x10, 0x24, 0xFA])


def test_codec_wheel_feedback_hand_computed() -> None:
    message = WheelFeedback(3, -2, 0.5, FeedbackFlags.ARMED | FeedbackFlags.LIMITED, 9)
    frame_id, data = CODEC.encode(message)
    # Byte 1: counter 9 | ARMED bit 12 | LIMITED bit 14 -> 0x09 | 0x10 | 0x40 = 0x59.
    # Bytes 2-3: 500 = 0x01F4; bits 32-50: -2 as 19 bits = 0x7FFFE, SampleTime 0 in bits 51-63:
    # bytes 4-7 = 0x0007FFFE little-endian.
    assert frame_id == 0x043
    assert data[1:] == bytes([0x59, 0xF4, 0x01, 0xFE, 0xFF, 0x07, 0x00])


def test_codec_wheel_feedback_position_and_sample_time_hand_computed() -> None:
    message = WheelFeedback(0, 262_143, 0.0, FeedbackFlags.RESTARTED, 0, 0.40955)
    _, data = CODEC.encode(message)
    # Byte 1: RESTARTED is bit 15 -> 0x80.  Bits 32-50: 2**18 - 1 = 0x3FFFF; bits 51-63:
    # 0.40955 s / 50 us = 8191 = 0x1FFF -> 0x1FFF << 19 | 0x3FFFF = 0xFFFBFFFF.
    assert data[1:] == bytes([0x80, 0x00, 0x00, 0xFF, 0xFF, 0xFB, 0xFF])
    assert CODEC.decode(0x040, data) == message


def test_codec_wheel_status_hand_computed() -> None:
    message = WheelStatus(
        1, BoardState.FAULT, FaultFlags.OVER_CURRENT | FaultFlags.ESTOP,
        24.5, -3.25, 41.0, 1, 2, 200, 9,
    )  # fmt: skip
    frame_id, data = CODEC.encode(message)
    # Byte 1: counter 9 | FAULT (2) << 4 = 0x29.  Byte 2: faults bit 0 and bit 6 = 0x41.
    # Byte 3: 200.  Byte 4: 24.5 V / 0.25 = 98.  Byte 5: -3.25 A / 0.25 = -13 = 0xF3.
    # Byte 6: 41 degC + 40 = 81.  Byte 7: major 1 | minor 2 << 4 = 0x21.
    assert frame_id == 0x031
    assert data[1:] == bytes([0x29, 0x41, 200, 98, 0xF3, 81, 0x21])


def test_codec_board_control_targets_one_board_or_all() -> None:
    frame_id, one = CODEC.encode(BoardControl(3, BoardAction.ARM, 1))
    _, every = CODEC.encode(BoardControl(None, BoardAction.CLEAR_FAULTS, 2))
    # One id for all boards; byte 1 = counter | action << 4, byte 2 = target | all-boards << 4.
    assert frame_id == 0x010
    assert one[1:] == bytes([0x11, 0x03])
    assert every[1:] == bytes([0x32, 0x10])
    assert CODEC.decode(0x010, every) == BoardControl(None, BoardAction.CLEAR_FAULTS, 2)


def test_codec_estop_and_imu_hand_computed() -> None:
    assert CODEC.encode(EStop(15))[1][1:] == bytes([0x0F])
    frame_id, data = CODEC.encode(ImuYawRate(-0.5, True, 4))
    # -0.5 / 0.0005 = -1000 = 0xFC18; byte 1 = counter 4 | valid bit 12 = 0x14.
    assert frame_id == 0x050
    assert data[1:] == bytes([0x14, 0x18, 0xFC])


def test_codec_decode_errors_are_typed() -> None:
    frame_id, data = CODEC.encode(WheelCommand(1, 1.0, CommandMode.VELOCITY, 0))
    with pytest.raises(UnknownFrameError) as unknown:
        CODEC.decode(0x7FF, data)
    assert unknown.value.arbitration_id == 0x7FF
    with pytest.raises(FrameLengthError) as length:
        CODEC.decode(frame_id, data[:3])
    assert (length.value.expected, length.value.actual) == (4, 3)
    with pytest.raises(CrcError) as crc:
        CODEC.decode(frame_id, bytes([data[0] ^ 1]) + data[1:])
    assert crc.value.arbitration_id == frame_id
    with pytest.raises(CrcError):
        CODEC.decode(frame_id + 1, data)  # the data id is part of the CRC
    # Mode 2 is undefined: a valid CRC does not make it acceptable.
    body = bytes([0x00, 0x20, 0xE8, 0x03])
    with pytest.raises(ValueRangeError, match="Mode"):
        CODEC.decode(frame_id, bytes([frame_crc(frame_id, body)]) + body[1:])
    # Raw -32768 is reserved, so that the range is symmetric.
    body = bytes([0x00, 0x10, 0x00, 0x80])
    with pytest.raises(ValueRangeError, match="VelocitySetpoint"):
        CODEC.decode(frame_id, bytes([frame_crc(frame_id, body)]) + body[1:])


def test_codec_reserved_bits_are_ignored() -> None:
    # (WheelFeedback's bit 15 was reserved until protocol 2 made it Restarted; ImuYawRate's
    # bits 13-15 still are.)
    frame_id, data = CODEC.encode(ImuYawRate(1.0, True, 3))
    body = bytes([0x00, data[1] | 0x80]) + data[2:]  # bit 15 is reserved
    decoded = CODEC.decode(frame_id, bytes([frame_crc(frame_id, body)]) + body[1:])
    assert decoded == ImuYawRate(1.0, True, 3)


def test_codec_accepts_bytearray_and_memoryview() -> None:
    frame_id, data = CODEC.encode(EStop(2))
    assert CODEC.decode(frame_id, bytearray(data)) == EStop(2)
    assert CODEC.decode(frame_id, memoryview(data)) == EStop(2)


GOOD = WheelCommand(1, 1.0, CommandMode.VELOCITY, 0)


@pytest.mark.parametrize(
    "message",
    [
        replace(GOOD, velocity_radps=math.nan),
        replace(GOOD, velocity_radps=math.inf),
        replace(GOOD, velocity_radps=32.7676),
        replace(GOOD, velocity_radps=-32.768),
        replace(GOOD, velocity_radps="fast"),  # type: ignore[arg-type]
        replace(GOOD, node_id=16),
        replace(GOOD, node_id=-1),
        replace(GOOD, node_id=None),  # type: ignore[arg-type]
        replace(GOOD, counter=16),
        replace(GOOD, counter=1.5),  # type: ignore[arg-type]
        replace(GOOD, mode=7),  # type: ignore[arg-type]
        WheelFeedback(0, 2**18, 0.0, FeedbackFlags(0), 0),
        WheelFeedback(0, 0, 0.0, FeedbackFlags(16), 0),
        WheelFeedback(0, 0, 0.0, FeedbackFlags(0), 0, 0.4096),
        WheelStatus(0, BoardState.IDLE, FaultFlags(0), 64.0, 0.0, 0.0, 1, 0, 0, 0),
        WheelStatus(0, BoardState.IDLE, FaultFlags(0), 24.0, 0.0, 0.0, 16, 0, 0, 0),
        WheelStatus(0, BoardState.IDLE, FaultFlags(0), 24.0, 0.0, 0.0, 1, 0, 256, 0),
        BoardControl(16, BoardAction.ARM, 0),
        ImuYawRate(17.0, True, 0),
    ],
)
def test_codec_unencodable_values_raise_value_range_error(message: Any) -> None:
    with pytest.raises(ValueRangeError):
        CODEC.encode(message)


def test_codec_encode_accepts_numpy_scalars() -> None:
    np = pytest.importorskip("numpy")
    message = WheelCommand(1, np.float64(1.25), CommandMode.VELOCITY, 0)
    assert CODEC.decode(*CODEC.encode(message)) == replace(message, velocity_radps=1.25)


def test_codec_encode_rejects_non_messages() -> None:
    with pytest.raises(UnknownFrameError):
        CODEC.encode("WheelCommand")  # type: ignore[arg-type]


def test_codec_frame_id_and_identify() -> None:
    assert CODEC.frame_id("WheelFeedback", 3) == 0x043
    assert CODEC.frame_id(BoardControl, 7) == 0x010  # the target is in the payload
    info, node = CODEC.identify(0x043)
    assert (info.name, node) == ("WheelFeedback", 3)
    assert CODEC.identify(0x000)[1] is None
    with pytest.raises(ValueRangeError):
        CODEC.frame_id(WheelCommand)
    with pytest.raises(ValueRangeError):
        CODEC.frame_id(WheelCommand, 16)
    with pytest.raises(UnknownFrameError):
        CODEC.frame_id("Heartbeat", 0)
    with pytest.raises(UnknownFrameError):
        CODEC.identify(0x060)


def test_codec_field_range_is_the_dbc_signal_range() -> None:
    # The DBC's [min|max] of the signal behind each field, in the field's units.
    assert CODEC.field_range(WheelFeedback, "velocity_radps") == (-32.767, 32.767)
    assert CODEC.field_range("WheelCommand", "velocity_radps") == (-32.767, 32.767)
    assert CODEC.field_range(WheelStatus, "bus_voltage_v") == (0.0, 63.75)
    assert CODEC.field_range(WheelStatus, "motor_current_a") == (-32.0, 31.75)
    assert CODEC.field_range(WheelStatus, "temperature_c") == (-40.0, 215.0)  # offset -40
    assert CODEC.field_range(WheelStatus, "rejected_frames") == (0, 255)
    assert CODEC.field_range(ImuYawRate, "yaw_rate_radps") == (-16.3835, 16.3835)
    # Every end of every range encodes, and one LSB beyond it does not.
    status = WheelStatus(0, BoardState.IDLE, FaultFlags(0), 24.0, 0.0, 20.0, 1, 0, 0, 0)
    for name, lsb in (("bus_voltage_v", 0.25), ("motor_current_a", 0.25), ("temperature_c", 1)):
        low, high = CODEC.field_range(WheelStatus, name)
        CODEC.encode(replace(status, **{name: low}))
        CODEC.encode(replace(status, **{name: high}))
        with pytest.raises(ValueRangeError):
            CODEC.encode(replace(status, **{name: high + lsb}))
        with pytest.raises(ValueRangeError):
            CODEC.encode(replace(status, **{name: low - lsb}))


def test_codec_field_range_of_a_non_numeric_field_is_a_key_error() -> None:
    with pytest.raises(KeyError, match=r"no numeric field 'mode'.*velocity_radps, counter"):
        CODEC.field_range(WheelCommand, "mode")
    with pytest.raises(KeyError, match="no numeric field 'speed'"):
        CODEC.field_range(WheelCommand, "speed")
    with pytest.raises(UnknownFrameError):
        CODEC.field_range("Heartbeat", "velocity_radps")


def _accepted(filters: list[dict[str, Any]]) -> set[int]:
    return {i for i in range(0x800) if any(i & f["can_mask"] == f["can_id"] for f in filters)}


def test_codec_receive_filters_accept_exactly_the_requested_ids() -> None:
    host = CODEC.receive_filters([0, 1, 2, 3])
    # Two aligned blocks of four: 0x030-0x033 (status) and 0x040-0x043 (feedback).
    assert host == [
        {"can_id": 0x030, "can_mask": 0x7FC, "extended": False},
        {"can_id": 0x040, "can_mask": 0x7FC, "extended": False},
    ]
    board = CODEC.receive_filters([5], messages=[EStop, BoardControl, WheelCommand])
    assert _accepted(board) == {0x000, 0x010, 0x025}
    odd = CODEC.receive_filters([1, 2, 3, 9], messages=["WheelFeedback", ImuYawRate])
    assert _accepted(odd) == {0x041, 0x042, 0x043, 0x049, 0x050}


def test_codec_source_is_inspectable() -> None:
    source = CODEC.source(WheelFeedback)
    assert "def encode(m):" in source
    assert "def make_decoder(" in source


def test_codec_two_instances_are_independent() -> None:
    other = Codec.from_dbc()
    message = EStop(4)
    assert other.encode(message) == CODEC.encode(message)


def test_messages_dict_round_trip() -> None:
    message = WheelStatus(
        2, BoardState.ARMED, FaultFlags.ESTOP | FaultFlags.UNDER_VOLTAGE,
        24.0, 1.0, 30.0, 1, 0, 3, 4,
    )  # fmt: skip
    data = message_to_dict(message)
    assert data["faults"] == ["UNDER_VOLTAGE", "ESTOP"]
    assert data["state"] == "ARMED"
    assert message_from_dict("WheelStatus", data) == message


def test_messages_position_wrap_helpers() -> None:
    assert wrap_position_counts(2**31) == -(2**31)
    assert wrap_position_counts(-(2**31) - 1) == 2**31 - 1
    assert wrap_position_counts(12345) == 12345
    # Across the wrap: from 2**31 - 10 to -2**31 + 5 is +15 counts, not -(2**32 - 15).
    assert position_delta_counts(-(2**31) + 5, 2**31 - 10) == 15
    assert position_delta_counts(-3, 4) == -7
