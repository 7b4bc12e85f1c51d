"""The hardware port over a recording: its clock is the recording's, it receives through the one
receive path, skips the host's own frames and sends nothing."""

from __future__ import annotations

from collections.abc import Iterator

import can

from firmware_proto.codec import default_codec
from firmware_proto.messages import (
    CommandMode,
    FeedbackFlags,
    ImuYawRate,
    Message,
    WheelCommand,
    WheelFeedback,
)
from mecanum_drive.bus.receiver import FrameKind
from mecanum_drive.bus.replay import ReplayHardware
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.wheels import Wheel

T0 = 1_700_000_000.0


def _frame(message: Message, t: float, *, is_rx: bool = True) -> can.Message:
    arbitration_id, data = default_codec().encode(message)
    return can.Message(
        timestamp=t, arbitration_id=arbitration_id, data=data, is_extended_id=False, is_rx=is_rx
    )


def _recording() -> list[can.Message]:
    return [
        _frame(WheelFeedback(0, 100, 1.0, FeedbackFlags.ARMED, 0), T0),
        _frame(WheelCommand(0, 0.0, CommandMode.HOLD, 0), T0 + 0.001, is_rx=False),
        _frame(ImuYawRate(0.1, True, 0), T0 + 0.004),
        _frame(ImuYawRate(0.2, True, 1), T0 + 0.008),
        _frame(WheelFeedback(0, 200, 1.0, FeedbackFlags.ARMED, 1), T0 + 0.010),
        _frame(WheelFeedback(0, 300, 1.0, FeedbackFlags.ARMED, 1), T0 + 0.020),  # repeated
    ]


def test_replay_port_receives_up_to_its_clock(robot_config: RobotConfig) -> None:
    port = ReplayHardware(_recording(), robot_config)
    assert port.next_stamp_s() == T0
    port.advance(T0 + 0.01)  # everything stamped before the cycle
    snap = port.snapshot()
    assert port.clock() == snap.receiver_heartbeat_s == T0 + 0.01
    fb = snap.feedback[Wheel.FRONT_LEFT]
    # Read at its own timestamp, which is also its bus time.
    assert (fb.position_counts, fb.stamp_s, fb.sample_s) == (100, T0, T0)
    assert snap.imu is not None
    assert snap.imu.stamp_s == T0 + 0.008  # the newest IMU frame
    assert snap.stats.reader_stamped_frames == 0
    assert port.next_stamp_s() == T0 + 0.010
    port.advance(T0 + 0.03)
    snap = port.snapshot()
    assert snap.feedback[Wheel.FRONT_LEFT].position_counts == 200
    assert snap.stats.counter_repeats == 1
    assert port.next_stamp_s() is None
    tally = port.tally
    assert (tally.frames, tally.sent_frames) == (6, 1)
    assert (tally.count(FrameKind.FEEDBACK), tally.count(FrameKind.IMU)) == (3, 2)
    assert (tally.first_stamp_s, tally.last_stamp_s) == (T0, T0 + 0.020)
    port.close()


def test_replay_port_send_only_counts(robot_config: RobotConfig) -> None:
    port = ReplayHardware([], robot_config)
    assert port.send([WheelCommand(n, 0.0, CommandMode.HOLD, 0) for n in range(4)]) == 4
    assert port.snapshot().stats.frames_sent == 4
    assert port.next_stamp_s() is None
    assert port.tally.frames == 0


def test_replay_port_closes_its_reader(robot_config: RobotConfig) -> None:
    closed: list[bool] = []

    def frames() -> Iterator[can.Message]:
        try:
            yield from _recording()
        finally:
            closed.append(True)

    port = ReplayHardware(frames(), robot_config)
    port.advance(T0 + 0.005)
    port.close()
    assert closed == [True]
