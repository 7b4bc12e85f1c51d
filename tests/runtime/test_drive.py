"""The one drive wiring: the port on the bus, the odometry feed as the loop's observer, and the
safe stop in order (zero, DISARM, the bus closed); a wiring that fails closes the bus."""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterator

import can
import pytest

from firmware_proto.codec import default_codec
from firmware_proto.messages import (
    BoardAction,
    BoardControl,
    CommandMode,
    FeedbackFlags,
    WheelCommand,
    WheelFeedback,
)
from mecanum_drive.bus.can_port import open_drive_bus
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.errors import ConfigError
from mecanum_drive.runtime.drive import build_drive
from tests.helpers import wait_for

_channels = itertools.count()


@pytest.fixture
def cfg(robot_config: RobotConfig) -> RobotConfig:
    channel = f"test-drive-{next(_channels)}"
    return robot_config.replace(
        can=dataclasses.replace(robot_config.can, interface="virtual", channel=channel)
    )


@pytest.fixture
def board_bus(cfg: RobotConfig) -> Iterator[can.BusABC]:
    bus = can.Bus(interface="virtual", channel=cfg.can.channel, receive_own_messages=False)
    yield bus
    bus.shutdown()


def test_build_drive_feeds_the_odometry_from_the_loop(
    cfg: RobotConfig, board_bus: can.BusABC
) -> None:
    drive = build_drive(cfg, open_drive_bus(cfg), realtime=False)
    codec = default_codec()
    try:
        for k in range(3):
            for wheel in WHEEL_ORDER:
                feedback = WheelFeedback(cfg.wheels[wheel].node_id, 0, 0.0, FeedbackFlags(0), k)
                arbitration_id, data = codec.encode(feedback)
                board_bus.send(
                    can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
                )
        assert wait_for(lambda: len(drive.hardware.snapshot().feedback) == 4)
        now = drive.hardware.snapshot().receiver_heartbeat_s + 0.01
        drive.loop.run_cycle(now)  # the loop's cycle hands the feed what the port received
        assert drive.odometry.snapshot().initialized
    finally:
        drive.stop()


def test_build_drive_stop_zeroes_then_disarms_then_closes_the_bus(
    cfg: RobotConfig, board_bus: can.BusABC
) -> None:
    bus = open_drive_bus(cfg)
    drive = build_drive(cfg, bus, realtime=False)
    drive.start()
    drive.stop()
    assert bus._is_shutdown  # type: ignore[attr-defined]
    codec = default_codec()
    received = []
    while (msg := board_bus.recv(timeout=0.0)) is not None:
        received.append(codec.decode(msg.arbitration_id, bytes(msg.data)))
    n = cfg.control.shutdown_zero_cycles
    tail = received[-(4 * n + 1) :]
    assert all(
        isinstance(m, WheelCommand) and m.velocity_radps == 0.0 and m.mode is CommandMode.HOLD
        for m in tail[:-1]
    ), tail
    assert isinstance(tail[-1], BoardControl)
    assert tail[-1].action is BoardAction.DISARM
    drive.stop()  # idempotent


def test_build_drive_closes_the_bus_when_the_wiring_fails(cfg: RobotConfig) -> None:
    # Gates the odometry refuses (Odometry.from_config raises after the port is up).
    bad = cfg.replace(odometry=dataclasses.replace(cfg.odometry, reject_gate_chi2=5.0))
    bus = open_drive_bus(bad)
    with pytest.raises(ConfigError):
        build_drive(bad, bus, realtime=False)
    assert bus._is_shutdown  # type: ignore[attr-defined]
