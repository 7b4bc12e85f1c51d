"""The one receive path: frames in, newest sample per board and the link counters out (pure,
explicit times); and the live port's bus filters let through every frame the receiver uses."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import can
import pytest

from firmware_proto.codec import default_codec
from firmware_proto.messages import (
    BoardState,
    CommandMode,
    FaultFlags,
    FeedbackFlags,
    ImuYawRate,
    Message,
    WheelCommand,
    WheelFeedback,
    WheelStatus,
)
from mecanum_drive.bus.can_port import CanDriveHardware
from mecanum_drive.bus.port import LinkStats
from mecanum_drive.bus.receiver import (
    ARRIVAL_WINDOW,
    CAN_ERR_ACK,
    CAN_ERR_BUSOFF,
    CAN_ERR_CNT,
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_RX_WARNING,
    CAN_ERR_CRTL_TX_PASSIVE,
    CAN_ERR_CRTL_TX_WARNING,
    CAN_ERR_PROT,
    CAN_ERR_RESTARTED,
    FrameKind,
    FrameReceiver,
    TxCounters,
    describe_error_frame,
)
from mecanum_drive.command.supervision import StreamKind
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.wheels import Wheel
from tests.helpers import wait_for

_channels = itertools.count()


def _frame(message: Message, timestamp: float = 0.0) -> can.Message:
    arbitration_id, data = default_codec().encode(message)
    return can.Message(
        timestamp=timestamp, arbitration_id=arbitration_id, data=data, is_extended_id=False
    )


def _raw(arbitration_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


def _feedback(node: int, counts: int, counter: int) -> can.Message:
    return _frame(WheelFeedback(node, counts, 1.5, FeedbackFlags.ARMED, counter))


def test_receiver_keeps_the_newest_sample_per_board(robot_config: RobotConfig) -> None:
    rx = FrameReceiver(robot_config)
    # Node 2 is rear_left in config/robot.yaml.
    assert rx.receive(_feedback(2, 100, 0), 1.0, 0.99) is FrameKind.FEEDBACK
    assert rx.receive(_feedback(2, 200, 1), 1.01) is FrameKind.FEEDBACK
    status = WheelStatus(2, BoardState.ARMED, FaultFlags(0), 24.0, 1.0, 35.0, 1, 0, 0, 0)
    assert rx.receive(_frame(status), 1.02) is FrameKind.STATUS
    assert rx.receive(_frame(ImuYawRate(0.25, True, 0)), 1.03) is FrameKind.IMU
    snap = rx.snapshot(1.05, TxCounters(frames_sent=8))
    fb = snap.feedback[Wheel.REAR_LEFT]
    assert (fb.position_counts, fb.stamp_s, fb.bus_stamp_s, fb.sample_s) == (200, 1.01, None, 1.01)
    assert snap.status[Wheel.REAR_LEFT].stamp_s == 1.02
    assert snap.imu is not None
    assert (snap.imu.yaw_rate_radps, snap.imu.valid, snap.imu.stamp_s) == (
        pytest.approx(0.25, abs=1e-3),
        True,
        1.03,
    )
    assert snap.receiver_heartbeat_s == 1.05
    assert snap.stats.frames_sent == 8
    assert snap.stats.frames_received == 4
    # The second feedback frame had no bus stamp: timed when read, counted.
    assert snap.stats.reader_stamped_frames == 1


def test_receiver_counter_rule_drops_repeats_and_counts_skips(robot_config: RobotConfig) -> None:
    rx = FrameReceiver(robot_config)
    rx.receive(_feedback(0, 10, 3), 1.0)
    rx.receive(_feedback(0, 20, 3), 1.01)  # repeated: a stuck sender, dropped
    rx.receive(_feedback(0, 30, 6), 1.02)  # 4 and 5 missed: kept, two skips
    rx.receive(_feedback(1, 40, 6), 1.02)  # another board's stream: its first frame
    snap = rx.snapshot(1.02, TxCounters())
    assert snap.feedback[Wheel.FRONT_LEFT].position_counts == 30
    assert snap.feedback[Wheel.FRONT_RIGHT].position_counts == 40
    assert (snap.stats.counter_repeats, snap.stats.counter_skips) == (1, 2)


def test_receiver_counts_what_it_cannot_use(robot_config: RobotConfig) -> None:
    rx = FrameReceiver(robot_config)
    good = _feedback(1, 5, 0)
    kinds = [
        rx.receive(_raw(good.arbitration_id, bytes(8)), 1.0),  # a bad CRC
        rx.receive(_raw(0x7FF, b"\x00"), 1.0),  # not a protocol id
        rx.receive(can.Message(arbitration_id=0x12345, data=b"", is_extended_id=True), 1.0),
        rx.receive(_frame(WheelCommand(1, 0.0, CommandMode.HOLD, 0)), 1.0),  # host-to-board
        rx.receive(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True), 1.0),
    ]
    assert kinds == [
        FrameKind.REFUSED,
        FrameKind.REFUSED,
        FrameKind.IGNORED,
        FrameKind.IGNORED,
        FrameKind.ERROR_FRAME,
    ]
    stats = rx.snapshot(1.0, TxCounters()).stats
    assert stats.decode_errors == {"CrcError": 1, "UnknownFrameError": 1}
    # Error frames are not counted as received; the others are.
    assert (stats.frames_received, stats.frames_ignored, stats.error_frames) == (4, 2, 1)
    assert stats.bus_off
    assert stats.last_error == f"error frame 0x{CAN_ERR_BUSOFF:x}"
    rx.receive(can.Message(arbitration_id=CAN_ERR_RESTARTED, is_error_frame=True), 1.1)
    assert not rx.snapshot(1.1, TxCounters()).stats.bus_off
    # A send error is the last error shown, over a receive-side one.
    stats = rx.snapshot(1.1, TxCounters(send_errors=1, last_error="send: ENOBUFS")).stats
    assert stats.last_error == "send: ENOBUFS"


def test_receiver_hands_every_supervised_frame_to_the_supervision(
    robot_config: RobotConfig,
) -> None:
    """Good, repeated and refused frames of a board's streams all go out as arrivals, in order,
    numbered, timed by the bus where it said when; other frames do not."""
    rx = FrameReceiver(robot_config)
    rx.receive(_feedback(0, 10, 3), 1.0, 0.995)
    rx.receive(_feedback(0, 20, 3), 1.01)  # repeated: dropped as a sample, still an arrival
    bad = _feedback(2, 5, 4)
    rx.receive(_raw(bad.arbitration_id, bytes([bad.data[0] ^ 1]) + bytes(bad.data[1:])), 1.02)
    status = WheelStatus(1, BoardState.ARMED, FaultFlags(0), 24.0, 1.0, 35.0, 1, 0, 0, 7)
    rx.receive(_frame(status), 1.03, 1.029)
    rx.receive(_frame(ImuYawRate(0.25, True, 5)), 1.04)
    rx.receive(_raw(0x7FF, b"\x00"), 1.05)  # not a protocol id: no stream
    rx.receive(_feedback(9, 5, 0), 1.06)  # a board no wheel has: no stream
    arrivals = rx.snapshot(1.06, TxCounters()).arrivals
    assert [(a.seq, a.kind, a.wheel, a.stamp_s, a.counter, a.error) for a in arrivals] == [
        (0, StreamKind.FEEDBACK, Wheel.FRONT_LEFT, 0.995, 3, None),
        (1, StreamKind.FEEDBACK, Wheel.FRONT_LEFT, 1.01, 3, None),
        (2, StreamKind.FEEDBACK, Wheel.REAR_LEFT, 1.02, None, "CrcError"),
        (3, StreamKind.STATUS, Wheel.FRONT_RIGHT, 1.029, 7, None),
        (4, StreamKind.IMU, None, 1.04, 5, None),
    ]
    for i in range(ARRIVAL_WINDOW + 10):  # a bounded window of the newest
        rx.receive(_feedback(3, i, i % 16), 2.0 + i * 0.01)
    arrivals = rx.snapshot(3.0, TxCounters()).arrivals
    assert len(arrivals) == ARRIVAL_WINDOW
    assert arrivals[-1].seq == 5 + ARRIVAL_WINDOW + 9


def test_receiver_follows_the_controllers_error_state(robot_config: RobotConfig) -> None:
    """SocketCAN error frames (linux/can/error.h): warning, passive, bus-off, restarted."""
    rx = FrameReceiver(robot_config)

    def error(arbitration_id: int, data: bytes = bytes(8)) -> LinkStats:
        rx.receive(can.Message(arbitration_id=arbitration_id, data=data, is_error_frame=True), 1.0)
        return rx.snapshot(1.0, TxCounters()).stats

    assert rx.snapshot(1.0, TxCounters()).stats.error_state == "active"
    stats = error(
        CAN_ERR_CRTL | CAN_ERR_CNT, bytes([0, CAN_ERR_CRTL_TX_WARNING, 0, 0, 0, 0, 97, 3])
    )
    assert (stats.error_state, stats.tx_error_counter, stats.rx_error_counter) == ("warning", 97, 3)
    assert stats.last_error_frame == "controller (tx warning), error counters"
    stats = error(CAN_ERR_CRTL, bytes([0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0]))
    assert (stats.error_state, stats.error_passive_events) == ("passive", 1)
    stats = error(CAN_ERR_BUSOFF)
    assert (stats.error_state, stats.bus_off, stats.bus_off_count) == ("bus-off", True, 1)
    stats = error(CAN_ERR_CRTL, bytes([0, CAN_ERR_CRTL_RX_WARNING, 0, 0, 0, 0, 0, 0]))
    assert stats.error_state == "bus-off"  # only a restart ends a bus-off
    stats = error(CAN_ERR_RESTARTED)
    assert (stats.error_state, stats.bus_off, stats.bus_off_count) == ("active", False, 1)
    stats = error(CAN_ERR_BUSOFF)
    assert stats.bus_off_count == 2
    assert stats.error_frames == 6
    assert describe_error_frame(CAN_ERR_PROT | CAN_ERR_ACK, b"") == "protocol violation, no ack"


def test_receiver_ignores_boards_no_wheel_is_configured_with(robot_config: RobotConfig) -> None:
    rx = FrameReceiver(robot_config)
    assert rx.receive(_feedback(9, 5, 0), 1.0) is FrameKind.UNKNOWN_NODE
    snap = rx.snapshot(1.0, TxCounters())
    assert snap.feedback == {}
    assert snap.stats.frames_ignored == 1


@pytest.fixture
def board_bus(robot_config: RobotConfig) -> Iterator[tuple[RobotConfig, can.BusABC]]:
    channel = f"test-receiver-{next(_channels)}"
    cfg = robot_config.replace(can=robot_config.can.__class__("virtual", channel, 500_000))
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    yield cfg, bus
    bus.shutdown()


@pytest.mark.integration  # the port's reader thread
def test_can_port_receives_the_imu(board_bus: tuple[RobotConfig, can.BusABC]) -> None:
    # The bus filters once let through only what a WheelBoard sends, and the IMU is another
    # sender (the DBC's Imu node): its yaw rate never reached the odometry.
    cfg, bus = board_bus
    hw = CanDriveHardware.open(cfg)
    try:
        bus.send(_frame(ImuYawRate(-0.5, True, 0)))
        assert wait_for(lambda: hw.snapshot().imu is not None), hw.snapshot().stats
        imu = hw.snapshot().imu
        assert imu is not None
        assert imu.yaw_rate_radps == pytest.approx(-0.5, abs=1e-3)
    finally:
        hw.close()
