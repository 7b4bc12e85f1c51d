"""The kernel's SocketCAN path on a real vcan bus, through python-can's ``socketcan`` interface.

Every test here can fail only on a real kernel CAN stack: frames cross between two processes,
the kernel stamps and filters them, and a wrong channel name is refused by the kernel.
"""

from __future__ import annotations

import errno
import itertools
import json
import select
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import can
import pytest
from hil_process import LoggedProcess

pytestmark = pytest.mark.vcan

SENDER = Path(__file__).with_name("frame_sender.py")
#: Seconds to wait for all frames: the child's start and ``import can`` take seconds in a VM.
RECEIVE_DEADLINE_S = 120.0
#: Seconds of silence that show no further frame is coming once the sender has exited.
QUIET_S = 0.5
#: A name no interface has; checked before use.
MISSING_CHANNEL = "vcan-absent"

_CAN_EFF_FLAG = 0x8000_0000  # linux/can.h: extended frame format bit of can_id
_CAN_EFF_MASK = 0x1FFF_FFFF
_CAN_FRAME = struct.Struct("=IB3x8s")  # linux/can.h struct can_frame, 16 bytes


@dataclass(frozen=True, slots=True)
class Frame:
    """What a test compares of a CAN frame: id, id format and payload."""

    arbitration_id: int
    is_extended_id: bool
    data: bytes

    @classmethod
    def of(cls, message: can.Message) -> Frame:
        """Return the comparable part of a received python-can message."""
        return cls(message.arbitration_id, message.is_extended_id, bytes(message.data))


def sequence_frames(count: int) -> list[Frame]:
    """Return ``count`` distinct frames: alternating 11/29-bit ids, every length 0..8."""
    return [
        Frame(
            arbitration_id=(0x1800_0000 | i) if i % 2 else (0x100 + i),
            is_extended_id=bool(i % 2),
            data=bytes((i + k) & 0xFF for k in range(i % 9)),
        )
        for i in range(count)
    ]


def start_sender(
    start_process: Callable[..., LoggedProcess], channel: str, frames: Sequence[Frame]
) -> LoggedProcess:
    """Start ``frame_sender.py`` in its own process, sending ``frames`` on ``channel``."""
    spec = [[f.arbitration_id, f.is_extended_id, f.data.hex()] for f in frames]
    return start_process([SENDER, channel, json.dumps(spec)], module=None, label="frame_sender")


def receive(bus: can.BusABC, count: int, sender: LoggedProcess) -> list[can.Message]:
    """Return the first ``count`` frames from ``bus``; fail early if the sender died."""
    received: list[can.Message] = []
    deadline = time.monotonic() + RECEIVE_DEADLINE_S
    while len(received) < count:
        remaining_s = deadline - time.monotonic()
        if remaining_s <= 0:
            pytest.fail(f"received {len(received)} of {count} frames in {RECEIVE_DEADLINE_S} s")
        message = bus.recv(timeout=min(remaining_s, 1.0))
        if message is not None:
            received.append(message)
        elif sender.poll() not in (None, 0):
            pytest.fail(f"sender exited {sender.returncode}: {sender.stderr_text()}")
    return received


def assert_sender_succeeded(sender: LoggedProcess, count: int) -> None:
    """Wait for the sender and check it reported sending ``count`` frames."""
    assert sender.wait(timeout=RECEIVE_DEADLINE_S) == 0, sender.stderr_text()
    assert sender.stdout_text().split() == ["sent", str(count)]


def test_vcan_bus_carries_frames_between_processes_in_order(
    vcan_channel: str,
    open_bus: Callable[..., can.BusABC],
    start_process: Callable[..., LoggedProcess],
) -> None:
    frames = sequence_frames(100)
    bus = open_bus()  # bound before the sender starts, so no frame can be missed
    wall_before_s = time.time()
    sender = start_sender(start_process, vcan_channel, frames)

    received = receive(bus, len(frames), sender)
    assert_sender_succeeded(sender, len(frames))
    wall_after_s = time.time()

    assert [Frame.of(m) for m in received] == frames
    assert all(m.channel == vcan_channel and not m.is_error_frame for m in received)
    assert bus.recv(timeout=QUIET_S) is None, "a frame arrived beyond those sent"
    # The kernel stamps each frame on reception (SO_TIMESTAMPNS, CLOCK_REALTIME): no hardware,
    # so the stamps must lie inside this test's wall-clock window and never go backwards.
    stamps_s = [m.timestamp for m in received]
    assert all(b >= a for a, b in itertools.pairwise(stamps_s))
    assert stamps_s[-1] > stamps_s[0]
    assert wall_before_s <= stamps_s[0]
    assert stamps_s[-1] <= wall_after_s


def read_raw_frames(bus: can.BusABC, until: Frame) -> list[Frame]:
    """Read ``struct can_frame`` straight off the bus's kernel socket up to frame ``until``.

    Bypasses python-can's receive path, so no software filter can hide anything.
    """
    sock = bus.socket  # type: ignore[attr-defined]  # socketcan's raw CAN socket
    frames: list[Frame] = []
    deadline = time.monotonic() + RECEIVE_DEADLINE_S
    while not frames or frames[-1] != until:
        remaining_s = deadline - time.monotonic()
        assert remaining_s > 0, f"sentinel not seen in {RECEIVE_DEADLINE_S} s; got {frames}"
        if select.select([sock], [], [], remaining_s)[0]:
            can_id, length, data = _CAN_FRAME.unpack(sock.recv(_CAN_FRAME.size))
            extended = bool(can_id & _CAN_EFF_FLAG)
            frames.append(
                Frame(can_id & (_CAN_EFF_MASK if extended else 0x7FF), extended, data[:length])
            )
    assert not select.select([sock], [], [], QUIET_S)[0], "a frame arrived after the sentinel"
    return frames


def test_vcan_bus_kernel_filter_drops_unmatched_frames(
    vcan_channel: str,
    open_bus: Callable[..., can.BusABC],
    start_process: Callable[..., LoggedProcess],
) -> None:
    # Keep standard 0x123 exactly, and extended ids 0x18FF_xxxx. With "extended" given,
    # python-can adds CAN_EFF_FLAG to the mask, so extended 0x123 must NOT pass the first one.
    filters = [
        {"can_id": 0x123, "can_mask": 0x7FF, "extended": False},
        {"can_id": 0x18FF_0000, "can_mask": 0x1FFF_0000, "extended": True},
    ]
    sentinel = Frame(0x123, False, b"END")
    frames = [
        Frame(0x120, False, b"\x01"),
        Frame(0x123, False, b"\x02"),  # kept
        Frame(0x123, True, b"\x03"),  # dropped: extended id with the same low bits
        Frame(0x18FF_0001, True, b"\x04"),  # kept
        Frame(0x18FE_0001, True, b"\x05"),
        Frame(0x0FF, False, b""),
        Frame(0x523, False, b"\x06"),
        Frame(0x18FF_ABCD, True, b"\x07\x08"),  # kept
        sentinel,  # kept; the last frame, so the kernel has judged every other one by then
    ]
    kept = [frames[1], frames[3], frames[7], sentinel]
    filtered = open_bus(can_filters=filters)
    control = open_bus()  # no filter: proves the dropped frames were on the bus
    sender = start_sender(start_process, vcan_channel, frames)

    assert read_raw_frames(filtered, until=sentinel) == kept
    assert [Frame.of(m) for m in receive(control, len(frames), sender)] == frames
    assert_sender_succeeded(sender, len(frames))


def test_vcan_bus_open_on_missing_channel_raises(vcan_channel: str) -> None:
    assert not Path("/sys/class/net", MISSING_CHANNEL).exists()
    with pytest.raises(OSError, match="No such device") as excinfo:
        can.Bus(interface="socketcan", channel=MISSING_CHANNEL)
    assert excinfo.value.errno == errno.ENODEV


def test_vcan_bus_send_to_missing_channel_raises_can_error(
    vcan_channel: str, open_bus: Callable[..., can.BusABC]
) -> None:
    assert not Path("/sys/class/net", MISSING_CHANNEL).exists()
    bus = open_bus(channel="")  # bound to every CAN interface; each send names its channel
    bus.send(can.Message(arbitration_id=0x1, data=b"ok", channel=vcan_channel))  # control
    with pytest.raises(can.CanOperationError, match="No such device") as excinfo:
        bus.send(can.Message(arbitration_id=0x1, data=b"no", channel=MISSING_CHANNEL))
    assert excinfo.value.error_code == errno.ENODEV


def test_vcan_bus_sender_process_fails_on_missing_channel(
    vcan_channel: str, start_process: Callable[..., LoggedProcess]
) -> None:
    sender = start_sender(start_process, MISSING_CHANNEL, sequence_frames(1))
    assert sender.wait(timeout=RECEIVE_DEADLINE_S) != 0
    assert "No such device" in sender.stderr_text()
    assert sender.stdout_text() == ""
