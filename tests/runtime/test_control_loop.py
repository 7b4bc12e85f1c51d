"""The loop shell: cycles against a fake port with explicit time, safe shutdown, error handling;
and the CAN port over python-can's virtual bus with hand-written frames."""

from __future__ import annotations

import dataclasses
import itertools
import logging
import time
from collections.abc import Iterator, Sequence

import can
import pytest

from firmware_proto.codec import default_codec
from firmware_proto.messages import (
    BoardAction,
    BoardControl,
    BoardState,
    CommandMode,
    FaultFlags,
    FeedbackFlags,
    Message,
    WheelCommand,
    WheelFeedback,
    WheelStatus,
)
from mecanum_drive.bus.can_port import CanDriveHardware
from mecanum_drive.bus.port import FeedbackSample, LinkStats, RxSnapshot, StatusSample
from mecanum_drive.command.drive_state import DriveState, Request
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.runtime.loop import DriveLoop
from tests.helpers import wait_for

_channels = itertools.count()
#: The major a board of this protocol reports (the DBC's ProtocolVersion).
MAJOR = default_codec().protocol_version


class FakeHardware:
    """A DriveHardware whose boards are whatever the test says; records what was sent."""

    def __init__(self, cfg: RobotConfig) -> None:
        self.cfg = cfg
        self.sent: list[Message] = []
        self.now = 0.0
        self.armed = False
        self.closed = False
        self.silent: set[Wheel] = set()
        self.last_seen: dict[Wheel, float] = {}
        #: When set, the receive thread's heartbeat stops at this time (a hung reader).
        self.heartbeat_stopped_at: float | None = None

    def send(self, messages: Sequence[Message]) -> int:
        self.sent.extend(messages)
        for m in messages:
            if isinstance(m, BoardControl) and m.action is BoardAction.ARM:
                self.armed = True
        return len(messages)

    def snapshot(self) -> RxSnapshot:
        """Every board not silenced was just heard from; a silenced one keeps its last time."""
        state = BoardState.ARMED if self.armed else BoardState.IDLE
        flags = FeedbackFlags.ARMED if self.armed else FeedbackFlags(0)
        for w in WHEEL_ORDER:
            if w not in self.silent:
                self.last_seen[w] = self.now
        status = {
            w: StatusSample(
                WheelStatus(
                    self.cfg.wheels[w].node_id,
                    state,
                    FaultFlags(0),
                    24.0,
                    0.5,
                    30.0,
                    MAJOR,
                    0,
                    0,
                    0,
                ),
                seen,
            )
            for w, seen in self.last_seen.items()
        }
        feedback = {w: FeedbackSample(0, 0.0, flags, 0, seen) for w, seen in self.last_seen.items()}
        heartbeat = self.now if self.heartbeat_stopped_at is None else self.heartbeat_stopped_at
        return RxSnapshot(feedback, status, None, heartbeat, LinkStats())

    def close(self) -> None:
        self.closed = True


def commands(messages: Sequence[Message]) -> list[WheelCommand]:
    return [m for m in messages if isinstance(m, WheelCommand)]


def test_cycles_arm_and_drive_with_explicit_time(robot_config: RobotConfig) -> None:
    hw = FakeHardware(robot_config)
    loop = DriveLoop(robot_config, hw, clock=lambda: hw.now, realtime=False)
    loop.request(Request.ARM)
    for i in range(100):
        hw.now = i * 0.01
        loop.set_twist(Twist(0.2, 0.0, 0.0))
        loop.run_cycle(hw.now)
    assert loop.state is DriveState.ACTIVE
    last = commands(hw.sent[-4:])
    assert all(c.mode is CommandMode.VELOCITY for c in last)
    assert abs(last[1].velocity_radps) == pytest.approx(0.2 / robot_config.geometry.wheel_radius_m)
    health = loop.health()
    assert health.state is DriveState.ACTIVE
    assert health.commanded.vx == pytest.approx(0.2)
    assert health.boards[0].armed


def _tick(loop: DriveLoop, hw: FakeHardware, t: float, twist: Twist | None = None) -> float:
    """One 10 ms cycle after ``t`` on the fake hardware's clock (with ``twist`` set first)."""
    t += 0.01
    hw.now = t
    if twist is not None:
        loop.set_twist(twist)
    loop.run_cycle(t)
    return t


def test_each_state_change_is_logged_once_with_its_reason(
    robot_config: RobotConfig, caplog: pytest.LogCaptureFixture
) -> None:
    """The journal says when and why the drive changed state (a FAULT or ESTOP as a warning),
    once per change, not once per cycle."""
    hw = FakeHardware(robot_config)
    loop = DriveLoop(robot_config, hw, clock=lambda: hw.now, realtime=False)
    caplog.set_level(logging.INFO, logger="mecanum_drive.runtime.loop")
    loop.request(Request.ARM)
    for i in range(50):
        hw.now = i * 0.01
        loop.run_cycle(hw.now)
    loop.request(Request.ESTOP)
    for i in range(50, 100):
        hw.now = i * 0.01
        loop.run_cycle(hw.now)
    lines = [
        (r.levelno, r.getMessage()) for r in caplog.records if r.getMessage().startswith("drive ")
    ]
    assert lines == [
        (logging.INFO, "drive ARMING: arming"),
        (logging.INFO, "drive ACTIVE: all boards armed"),
        (logging.WARNING, "drive ESTOP: e-stop requested (latched until clear_faults)"),
    ]


def test_silent_board_faults_within_status_timeout_plus_two_cycles(
    robot_config: RobotConfig,
) -> None:
    hw = FakeHardware(robot_config)
    loop = DriveLoop(robot_config, hw, clock=lambda: hw.now, realtime=False)
    loop.request(Request.ARM)
    t = 0.0
    for _ in range(50):
        t = _tick(loop, hw, t, Twist(0.3, 0.0, 0.0))
    # The rear-right board goes silent (last heard at t).
    hw.silent.add(Wheel.REAR_RIGHT)
    silent_since = t
    while loop.state is DriveState.ACTIVE:
        t = _tick(loop, hw, t, Twist(0.3, 0.0, 0.0))
        assert t - silent_since < 0.5
    # Feedback stale (0.1 s) trips first; in any case within status timeout + 2 cycles.
    assert t - silent_since <= robot_config.health.status_timeout_s + 0.02
    assert loop.health().reason.startswith("rear_right: stale (WheelFeedback: ")
    assert all(
        c.velocity_radps == 0.0 and c.mode is CommandMode.HOLD for c in commands(hw.sent[-5:])
    )


@pytest.mark.parametrize("receiver_timeout_s", [0.25, 0.6])
def test_hung_receiver_faults_after_health_receiver_timeout(
    robot_config: RobotConfig, receiver_timeout_s: float
) -> None:
    cfg = robot_config.replace(
        health=dataclasses.replace(robot_config.health, receiver_timeout_s=receiver_timeout_s)
    )
    hw = FakeHardware(cfg)
    loop = DriveLoop(cfg, hw, clock=lambda: hw.now, realtime=False)
    loop.request(Request.ARM)
    t = 0.0
    for _ in range(50):
        t = _tick(loop, hw, t)
    assert loop.state is DriveState.ACTIVE
    hw.heartbeat_stopped_at = t  # the boards' frames still look fresh: only the reader hangs
    stopped = t
    while loop.state is DriveState.ACTIVE:
        t = _tick(loop, hw, t)
        assert t - stopped < 2.0
    assert receiver_timeout_s < t - stopped <= receiver_timeout_s + 0.015
    assert loop.health().reason.startswith(
        "host: receive path dead (receive thread: no wake-up for "
    )


def test_exception_in_cycle_faults_and_commands_zero(robot_config: RobotConfig) -> None:
    hw = FakeHardware(robot_config)
    loop = DriveLoop(robot_config, hw, clock=lambda: hw.now, realtime=False)
    loop.request(Request.ARM)
    for i in range(10):
        hw.now = i * 0.01
        loop.run_cycle(hw.now)

    def broken() -> RxSnapshot:
        raise RuntimeError("boom")

    def boom(*_: object) -> None:
        raise RuntimeError("observer boom")

    loop._observers = (boom,)
    hw.now = 0.2
    loop.run_cycle(0.2)
    assert loop.health().loop.cycle_errors == 1  # the observer's error, counted
    original = loop._ctl.step
    loop._ctl.step = lambda *a, **k: (_ for _ in ()).throw(RuntimeError("bug"))  # type: ignore[method-assign]
    hw.sent.clear()
    assert loop.run_cycle(0.21) is None
    loop._ctl.step = original  # type: ignore[method-assign]
    assert loop.state is DriveState.FAULT
    assert [c.velocity_radps for c in commands(hw.sent)] == [0.0] * 4
    del broken


def test_exception_from_the_port_snapshot_faults_and_commands_zero(
    robot_config: RobotConfig,
) -> None:
    """Found by tools/campaign ("control cycle exception"): the snapshot was taken outside the
    cycle's guard, so an exception from the port escaped ``run_cycle`` and ended the loop
    thread; the health kept saying ACTIVE and only the boards' watchdogs stopped the wheels."""
    hw = FakeHardware(robot_config)
    loop = DriveLoop(robot_config, hw, clock=lambda: hw.now, realtime=False)
    loop.request(Request.ARM)
    for i in range(10):
        hw.now = i * 0.01
        loop.run_cycle(hw.now)
    assert loop.state is not DriveState.FAULT
    snapshot = hw.snapshot

    def broken() -> RxSnapshot:
        raise RuntimeError("port broke")

    hw.snapshot = broken  # type: ignore[method-assign]
    hw.sent.clear()
    hw.now = 0.1
    assert loop.run_cycle(0.1) is None
    hw.snapshot = snapshot  # type: ignore[method-assign]
    assert loop.state is DriveState.FAULT
    assert loop.health().reason.startswith(
        "host: control cycle failed (control cycle: RuntimeError: port broke"
    )
    assert [c.velocity_radps for c in commands(hw.sent)] == [0.0] * 4


def test_stop_sends_zero_then_disarm_then_closes(robot_config: RobotConfig) -> None:
    hw = FakeHardware(robot_config)
    loop = DriveLoop(robot_config, hw, clock=lambda: hw.now, sleep=lambda _s: None, realtime=False)
    loop.request(Request.ARM)
    for i in range(30):
        hw.now = i * 0.01
        loop.set_twist(Twist(0.5, 0.0, 0.0))
        loop.run_cycle(hw.now)
    hw.sent.clear()
    loop.stop()
    n = robot_config.control.shutdown_zero_cycles
    assert len(hw.sent) == 4 * n + 1
    assert all(c.velocity_radps == 0.0 for c in commands(hw.sent))
    last = hw.sent[-1]
    assert isinstance(last, BoardControl)
    assert last.action is BoardAction.DISARM
    assert hw.closed


@pytest.mark.integration
@pytest.mark.timing
def test_loop_thread_keeps_its_rate(robot_config: RobotConfig) -> None:
    hw = FakeHardware(robot_config)
    hw_clock = time.monotonic
    hw.now = hw_clock()

    def snapshot() -> RxSnapshot:
        hw.now = hw_clock()
        return FakeHardware.snapshot(hw)

    hw.snapshot = snapshot  # type: ignore[method-assign]
    loop = DriveLoop(robot_config, hw, realtime=False)
    started = time.monotonic()
    loop.start()
    time.sleep(0.5)
    periods = (time.monotonic() - started) * robot_config.control.loop_hz
    loop.stop()
    health = loop.health()
    # 100 Hz for about 0.5 s.  On a loaded machine cycles may be missed, but every period is
    # accounted for: run or counted as missed, and the loop never bursts to catch up.
    assert health.loop.cycles >= 20
    assert periods - 4 <= health.loop.cycles + health.loop.missed_cycles <= periods + 2
    assert health.loop.lateness_p50_s < 0.010


# -- the CAN port over python-can's virtual bus ---------------------------------------------------


@pytest.fixture
def channel() -> str:
    return f"test-loop-{next(_channels)}"


@pytest.fixture
def board_bus(channel: str) -> Iterator[can.BusABC]:
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    yield bus
    bus.shutdown()


def send(bus: can.BusABC, message: Message) -> None:
    arbitration_id, data = default_codec().encode(message)
    bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))


@pytest.mark.integration  # the port's reader thread
def test_can_port_receives_decodes_and_counts(
    robot_config: RobotConfig, channel: str, board_bus: can.BusABC
) -> None:
    cfg = robot_config.replace(can=robot_config.can.__class__("virtual", channel, 500_000))
    hw = CanDriveHardware.open(cfg)
    try:
        send(board_bus, WheelFeedback(2, -123456, 1.5, FeedbackFlags.ARMED, 0))
        send(
            board_bus,
            WheelStatus(2, BoardState.ARMED, FaultFlags(0), 24.0, 1.0, 35.0, MAJOR, 0, 0, 0),
        )
        assert wait_for(lambda: Wheel.REAR_LEFT in hw.snapshot().status)
        snap = hw.snapshot()
        assert snap.feedback[Wheel.REAR_LEFT].position_counts == -123456
        assert snap.feedback[Wheel.REAR_LEFT].velocity_radps == pytest.approx(1.5)
        # A bad CRC, a wrong length, an unknown id and a repeated counter: counted, dropped.
        arbitration_id, data = default_codec().encode(
            WheelFeedback(2, 99, 0.0, FeedbackFlags.ARMED, 1)
        )
        board_bus.send(
            can.Message(
                arbitration_id=arbitration_id,
                data=bytes([data[0] ^ 0xFF]) + data[1:],
                is_extended_id=False,
            )
        )
        board_bus.send(
            can.Message(arbitration_id=arbitration_id, data=data[:5], is_extended_id=False)
        )
        board_bus.send(can.Message(arbitration_id=0x7FF, data=b"\x00", is_extended_id=False))
        send(board_bus, WheelFeedback(2, 77, 0.0, FeedbackFlags.ARMED, 0))  # repeated counter 0
        board_bus.send(can.Message(arbitration_id=0x40, is_error_frame=True, is_extended_id=False))
        assert wait_for(lambda: hw.snapshot().stats.error_frames == 1)
        stats = hw.snapshot().stats
        assert stats.decode_errors.get("CrcError") == 1
        assert stats.decode_errors.get("FrameLengthError") == 1
        assert stats.counter_repeats == 1
        assert stats.bus_off
        assert hw.snapshot().feedback[Wheel.REAR_LEFT].position_counts == -123456
        # The unknown id never arrives: the bus filters only what the host needs.
        assert stats.decode_errors.get("UnknownFrameError") is None
        assert hw.reader_alive()
        # Sending: four commands arrive on the board side, decodable.
        hw.send([WheelCommand(n, 1.0, CommandMode.VELOCITY, 5) for n in range(4)])
        got = [board_bus.recv(timeout=1.0) for _ in range(4)]
        decoded = [default_codec().decode(m.arbitration_id, bytes(m.data)) for m in got if m]
        assert [d.node_id for d in decoded if isinstance(d, WheelCommand)] == [0, 1, 2, 3]
        assert hw.snapshot().stats.frames_sent == 4
    finally:
        hw.close()


@pytest.mark.integration  # the port's reader thread
def test_can_port_survives_a_failing_bus(robot_config: RobotConfig) -> None:
    class BrokenBus(can.BusABC):
        def __init__(self) -> None:
            super().__init__(channel="broken")

        def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
            raise can.CanOperationError("link down")

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            raise can.CanOperationError("[Errno 105] No buffer space available")

    hw = CanDriveHardware(BrokenBus(), robot_config)
    try:
        assert hw.send([WheelCommand(0, 0.0, CommandMode.HOLD, 0)]) == 0
        assert wait_for(lambda: hw.snapshot().stats.receive_errors >= 2)
        stats = hw.snapshot().stats
        assert stats.send_errors == 1
        assert "No buffer space" in (stats.last_error or "")
        assert hw.reader_alive()
        # The heartbeat keeps going while the link is down; staleness shows as stale boards.
        assert time.monotonic() - hw.snapshot().receiver_heartbeat_s < 0.2
    finally:
        hw.close()


@pytest.mark.integration  # the port's reader thread
def test_can_port_stamps_samples_with_the_bus_timestamp_when_plausible(
    robot_config: RobotConfig,
) -> None:
    """A feedback sample's time is the bus's receive time mapped onto the monotonic clock (the
    reader's own delay does not count); a missing or implausible one (another epoch, the
    future) falls back to the time of reading, counted."""
    codec = default_codec()
    wall_minus_mono = 5000.0
    now_mono = 100.0
    # (node, bus timestamp) -> expected stamp on the monotonic clock
    cases = [
        (0, wall_minus_mono + now_mono - 0.25, now_mono - 0.25),  # kernel stamp 0.25 s ago
        (1, 0.0, now_mono),  # no timestamp
        (2, 12.5, now_mono),  # a device clock of its own epoch
        (3, wall_minus_mono + now_mono + 1.0, now_mono),  # from the future
    ]
    pending: list[can.Message] = []
    for node, timestamp, _ in cases:
        arbitration_id, data = codec.encode(WheelFeedback(node, 10, 0.0, FeedbackFlags.ARMED, 0))
        pending.append(
            can.Message(
                timestamp=timestamp, arbitration_id=arbitration_id, data=data, is_extended_id=False
            )
        )

    class ScriptedBus(can.BusABC):
        def __init__(self) -> None:
            super().__init__(channel="scripted")

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            if pending:
                return pending.pop(0), False
            time.sleep(0.001)
            return None, False

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            pass

    hw = CanDriveHardware(
        ScriptedBus(),
        robot_config,
        clock=lambda: now_mono,
        wall_clock=lambda: wall_minus_mono + now_mono,
    )
    try:
        assert wait_for(lambda: len(hw.snapshot().feedback) == 4)
        snap = hw.snapshot()
        wheel_of = {robot_config.wheels[w].node_id: w for w in WHEEL_ORDER}
        for node, _, expected in cases:
            sample = snap.feedback[wheel_of[node]]
            assert sample.sample_s == pytest.approx(expected), node
            assert sample.stamp_s == now_mono  # staleness counts from the reading
            assert (sample.bus_stamp_s is None) == (expected == now_mono)
        assert snap.stats.reader_stamped_frames == 3
    finally:
        hw.close()


def test_loop_lateness_shows_a_one_second_stall_in_full(robot_config: RobotConfig) -> None:
    """Issue 14 defect 2: a 1 s stall at 100 Hz gave 99 missed cycles but a lateness_max of
    1.38 ms: the lateness was recorded after the deadline had moved on.  The loop's own thread
    function, on a fake clock, with one cycle that takes a second."""
    hw = FakeHardware(robot_config)
    clock = [0.0]
    cycles = [0]

    def sleep(seconds: float) -> None:
        clock[0] += seconds

    loop = DriveLoop(robot_config, hw, clock=lambda: clock[0], sleep=sleep, realtime=False)
    run_cycle = loop.run_cycle

    def timed_cycle(now_s: float) -> object:
        hw.now = now_s
        cycles[0] += 1
        if cycles[0] == 10:
            clock[0] += 1.0  # this cycle stalls for a second
        if cycles[0] == 30:
            loop._running.clear()
        return run_cycle(now_s)

    loop.run_cycle = timed_cycle  # type: ignore[method-assign]
    loop._running.set()
    loop._main()
    stats = loop.health().loop
    # The cycle after the stall was due 10 ms after the stalled one began: it woke 0.99 s
    # late, 99 periods (as the issue saw), and its lateness says so.
    assert stats.missed_cycles == 99
    assert stats.lateness_max_s == pytest.approx(0.99)


def test_each_cycle_names_the_deadline_it_was_asked_for(robot_config: RobotConfig) -> None:
    """``cycle_deadline_s`` is the deadline a cycle was scheduled for, before a late cycle
    re-aligns the schedule (tools/bench_loop.py measures lateness against it): on a fake clock,
    the cycle after a 1 s stall reads the deadline 10 ms after the stalled one, not a re-aligned
    one, and the cycle after that is back on the re-aligned grid."""
    hw = FakeHardware(robot_config)
    clock = [0.0]
    seen: list[tuple[float, float]] = []

    def sleep(seconds: float) -> None:
        clock[0] += seconds

    loop = DriveLoop(robot_config, hw, clock=lambda: clock[0], sleep=sleep, realtime=False)
    run_cycle = loop.run_cycle

    def timed_cycle(now_s: float) -> object:
        hw.now = now_s
        seen.append((now_s, loop.cycle_deadline_s))
        if len(seen) == 3:
            clock[0] += 1.0  # this cycle stalls for a second
        if len(seen) == 6:
            loop._running.clear()
        return run_cycle(now_s)

    loop.run_cycle = timed_cycle  # type: ignore[method-assign]
    loop._running.set()
    loop._main()
    period = 1.0 / robot_config.control.loop_hz
    starts = [s for s, _ in seen]
    deadlines = [d for _, d in seen]
    assert deadlines[:4] == pytest.approx([0.0, period, 2 * period, 3 * period])
    assert starts[3] - deadlines[3] == pytest.approx(1.0 - period)  # 0.99 s late, in full
    # Re-aligned: 99 deadlines skipped, the next one is a period after the late cycle's slot.
    assert deadlines[4] == pytest.approx(3 * period + 99 * period + period)
    assert starts[4] - deadlines[4] < period
