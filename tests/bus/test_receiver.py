"""The one receive path: frames in, newest sample per board and the link counters out (pure,
explicit times); and the live port's bus filters let through every frame the receiver uses."""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections import deque
from collections.abc import Iterator
from typing import Any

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
from mecanum_drive.bus.port import LinkStats, board_views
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


def test_board_views_say_when_each_boards_frames_were_on_the_bus(
    robot_config: RobotConfig,
) -> None:
    """The drive state machine tells a board's answer from an echo of its past by these
    (drive_state: answers, not echoes): the bus stamp where there is one, else when read."""
    rx = FrameReceiver(robot_config)
    status = WheelStatus(2, BoardState.ARMED, FaultFlags(0), 24.0, 1.0, 35.0, 1, 0, 0, 0)
    rx.receive(_frame(status), 5.0, 1.5)  # read at 5.0, on the bus at 1.5: a backlog
    rx.receive(_feedback(2, 100, 0), 5.01)  # no bus stamp
    snap = rx.snapshot(5.05, TxCounters())
    assert (snap.status[Wheel.REAR_LEFT].stamp_s, snap.status[Wheel.REAR_LEFT].sample_s) == (
        5.0,
        1.5,
    )
    view = next(v for v in board_views(snap, 5.05) if v.wheel is Wheel.REAR_LEFT)
    assert (view.status_on_bus_s, view.feedback_on_bus_s) == (1.5, 5.01)
    assert view.status_age_s == pytest.approx(0.05)  # staleness still counts from the read
    other = next(v for v in board_views(snap, 5.05) if v.wheel is Wheel.FRONT_LEFT)
    assert (other.status_on_bus_s, other.feedback_on_bus_s) == (None, None)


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


# ------------------------------------------------------------------------------------------------
# Position and SampleTime unwrapped per board (firmware_proto/README.md "Clock rules for boards")
# ------------------------------------------------------------------------------------------------

TICK_S = 50e-6  # SampleTime's LSB
WRAP_TICKS = 1 << 13  # SampleTime wraps at 8192 ticks = 409.6 ms
HALF_POSITION = 1 << 18  # Position is signed 19-bit


def _stamped(
    node: int,
    counts: int,
    ticks: int,
    counter: int,
    *,
    restarted: bool = False,
) -> can.Message:
    """A feedback frame whose Position and SampleTime are what the wire carries (wrapped)."""
    flags = FeedbackFlags.ARMED | (FeedbackFlags.RESTARTED if restarted else FeedbackFlags(0))
    position = (counts + HALF_POSITION) % (2 * HALF_POSITION) - HALF_POSITION
    sample_time_s = (ticks % WRAP_TICKS) * TICK_S
    return _frame(WheelFeedback(node, position, 0.0, flags, counter % 16, sample_time_s))


def _board(rx: FrameReceiver) -> tuple[int, float]:
    fb = rx.snapshot(0.0, TxCounters()).feedback[Wheel.REAR_LEFT]
    assert fb.board_time_s is not None
    return fb.position_counts, fb.board_time_s


def test_receiver_unwraps_position_and_sample_time_across_their_wraps(
    robot_config: RobotConfig,
) -> None:
    """10 ms frames (200 ticks) of a wheel turning 100,000 counts per frame: Position wraps
    every 5.2 frames, SampleTime every 41; the host sees the unwrapped count and clock."""
    rx = FrameReceiver(robot_config)
    start_counts, start_ticks = HALF_POSITION - 50_000, WRAP_TICKS - 300
    for k in range(100):
        counts, ticks = start_counts + 100_000 * k, start_ticks + 200 * k
        rx.receive(_stamped(2, counts, ticks, k), 1.0 + 0.01 * k)
        position, board_time_s = _board(rx)
        # The first frame starts both at what it carries (the count as signed 19-bit).
        assert position == counts
        assert board_time_s == pytest.approx(ticks * TICK_S, abs=1e-12)
    assert rx.unwrapper.resyncs == {"gap": 0, "reboot": 0}


def test_receiver_position_keeps_the_int32_wrap_the_odometry_expects(
    robot_config: RobotConfig,
) -> None:
    rx = FrameReceiver(robot_config)
    counts = 2**31 - 150_000  # the board's own count near the int32 limit
    for k in range(4):
        rx.receive(_stamped(2, counts + 100_000 * k, 200 * k, k), 1.0 + 0.01 * k)
    position, _ = _board(rx)
    # Started at the frame's 19-bit value, then +300,000: the int32 folding of that.
    first = (counts + HALF_POSITION) % (2 * HALF_POSITION) - HALF_POSITION
    assert position == first + 300_000


def test_receiver_late_frame_keeps_the_boards_interval(robot_config: RobotConfig) -> None:
    """Issue 15: a frame the host stamps 35 ms late (a busy reader, no bus stamp) still has its
    board time on schedule: the interval is the board's 10 ms, not the host's 45 ms."""
    rx = FrameReceiver(robot_config)
    rx.receive(_stamped(2, 0, 1000, 0), 1.000)
    _, first_s = _board(rx)
    rx.receive(_stamped(2, 500, 1200, 1), 1.045)  # sampled at 1.010, read at 1.045
    _, late_s = _board(rx)
    rx.receive(_stamped(2, 1000, 1400, 2), 1.046)  # sampled at 1.020, read right after
    _, next_s = _board(rx)
    assert late_s - first_s == pytest.approx(0.010, abs=1e-12)
    assert next_s - late_s == pytest.approx(0.010, abs=1e-12)


def test_receiver_board_clock_is_the_boards_not_the_hosts(robot_config: RobotConfig) -> None:
    """A board whose clock runs 100 ppm fast and starts at an arbitrary tick: the intervals
    are the board's (the host's stamps only resolve whole wraps)."""
    rx = FrameReceiver(robot_config)
    for k in range(300):
        board_ticks = 5000 + math.floor(k * 200 * 1.0001)
        rx.receive(_stamped(2, 0, board_ticks, k), 7.0 + 0.01 * k)
    _, board_time_s = _board(rx)
    assert board_time_s == pytest.approx((5000 + math.floor(299 * 200 * 1.0001)) * TICK_S)


def test_receiver_resynchronises_after_a_reboot(robot_config: RobotConfig) -> None:
    """A reboot shows as RESTARTED set again (the board's first 409.6 ms): its clock and count
    restarted at 0.  The board time goes on by the host's gap, never back; the position
    restarts at the board's count, as protocol 1's int32 did."""
    rx = FrameReceiver(robot_config)
    for k in range(100):  # a board up for long: RESTARTED clear
        rx.receive(_stamped(2, 1000 * k, 3000 + 200 * k, k), 1.0 + 0.01 * k)
    _, before_s = _board(rx)
    rx.receive(_stamped(2, 0, 0, 0, restarted=True), 2.05)  # rebooted; first frame 60 ms later
    position, after_s = _board(rx)
    assert position == 0
    assert after_s - before_s == pytest.approx(0.06, abs=TICK_S)
    rx.receive(_stamped(2, 40, 200, 1, restarted=True), 2.06)
    position, next_s = _board(rx)
    assert (position, next_s - after_s) == (40, pytest.approx(0.010, abs=1e-12))
    assert rx.unwrapper.resyncs["reboot"] == 1


def test_receiver_a_reboot_within_the_first_wrap_is_seen_by_the_time_going_back(
    robot_config: RobotConfig,
) -> None:
    rx = FrameReceiver(robot_config)
    for k in range(10):  # just booted: RESTARTED set, ticks since boot
        rx.receive(_stamped(2, 10 * k, 200 * k, k, restarted=True), 1.0 + 0.01 * k)
    rx.receive(_stamped(2, 0, 40, 0, restarted=True), 1.2)  # rebooted again: 40 < 1800
    position, _ = _board(rx)
    assert position == 0
    assert rx.unwrapper.resyncs["reboot"] == 1


def test_receiver_resynchronises_after_a_gap_longer_than_the_wrap(
    robot_config: RobotConfig,
) -> None:
    """1.3 s without a frame (3.17 wraps): the host's gap says how many wraps the board clock
    made; within one wrap the frame's own ticks are exact.  The position's modular difference
    still holds (the wheel turned 150,000 < 2^18 counts)."""
    rx = FrameReceiver(robot_config)
    rx.receive(_stamped(2, 0, 100, 0), 1.0)
    _, before_s = _board(rx)
    gap_ticks = 26_000  # 1.3 s on the board
    rx.receive(_stamped(2, 150_000, 100 + gap_ticks, 1), 2.3 + 0.03)  # host stamp 30 ms late
    position, after_s = _board(rx)
    assert after_s - before_s == pytest.approx(gap_ticks * TICK_S, abs=1e-12)
    assert position == 150_000
    assert rx.unwrapper.resyncs == {"gap": 1, "reboot": 0}


def test_receiver_unwraps_each_board_on_its_own(robot_config: RobotConfig) -> None:
    rx = FrameReceiver(robot_config)
    rx.receive(_stamped(2, 5, 100, 0), 1.0)  # rear_left
    rx.receive(_stamped(0, -7, 8000, 0), 1.0)  # front_left
    rx.receive(_stamped(2, 10, 300, 1), 1.01)
    rx.receive(_stamped(0, -3, 8200, 1), 1.01)  # front_left's clock wrapped, not rear_left's
    snap = rx.snapshot(0.0, TxCounters()).feedback
    assert snap[Wheel.REAR_LEFT].board_time_s == pytest.approx(300 * TICK_S)
    assert snap[Wheel.FRONT_LEFT].board_time_s == pytest.approx(8200 * TICK_S)
    assert (snap[Wheel.REAR_LEFT].position_counts, snap[Wheel.FRONT_LEFT].position_counts) == (
        10,
        -3,
    )


class _YieldingDeque(deque[Any]):
    """A deque whose copy lets other threads run between items, as a collection running a
    finalizer in the middle of ``tuple(deque)`` can."""

    def __iter__(self) -> Iterator[Any]:
        for item in super().__iter__():
            time.sleep(0.0005)
            yield item


def test_snapshot_is_not_torn_by_frames_arriving_meanwhile(robot_config: RobotConfig) -> None:
    """Found by tools/fuzz frames (bus harness) in CI: the control cycle's snapshot copied the
    arrivals while the receive thread appended one, "deque mutated during iteration", a failed
    cycle.  The copy and the receive thread's writes now exclude each other."""
    rx = FrameReceiver(robot_config)
    for k in range(40):
        rx.receive(_feedback(2, 100 * k, k % 16), 1.0 + 0.01 * k)
    rx._arrivals = _YieldingDeque(rx._arrivals, maxlen=ARRIVAL_WINDOW)
    errors: list[BaseException] = []

    def receive_more() -> None:
        try:
            for k in range(40, 80):
                rx.receive(_feedback(2, 100 * k, k % 16), 1.0 + 0.01 * k)
                time.sleep(0.0002)
        except BaseException as exc:  # reported below, not lost with the thread
            errors.append(exc)

    other = threading.Thread(target=receive_more)
    other.start()
    try:
        for _ in range(5):
            snap = rx.snapshot(2.0, TxCounters())
            seqs = [a.seq for a in snap.arrivals]
            assert seqs == sorted(seqs)
    finally:
        other.join()
    assert errors == []
    assert len(rx.snapshot(2.0, TxCounters()).arrivals) == 80
