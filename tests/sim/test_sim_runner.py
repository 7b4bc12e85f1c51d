"""The simulator in real time on python-can's virtual bus, seen from a host bus (integration).

Every wait is bounded; frames are hand-written (tests/sim/test_sim_frames.py).
"""

from __future__ import annotations

import dataclasses
import itertools
import time
import uuid
from collections.abc import Callable, Iterator

import can
import pytest
from test_sim_frames import (
    ARM,
    ARMED,
    BAD_COMMAND_FRAMES,
    CLEAR_FAULTS,
    COMMAND_TIMEOUT,
    ESTOP,
    FAULT,
    IDLE,
    Status,
    board_control,
    estop,
    is_feedback,
    is_status,
    parse_feedback,
    parse_status,
    wheel_command,
)

from firmware_proto.messages import BoardState, FaultFlags
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import DriveError
from mecanum_drive.sim.faults import SilenceFrames
from mecanum_drive.sim.firmware import Frame
from mecanum_drive.sim.robot import SimulatedRobot
from mecanum_drive.sim.runner import SimRunner
from mecanum_drive.sim.scenario import parse_scenario
from tests.helpers import wait_for

pytestmark = pytest.mark.integration

WAIT_S = 3.0


@pytest.fixture
def channel() -> str:
    return f"sim-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def host(channel: str) -> Iterator[can.BusABC]:
    with can.Bus(interface="virtual", channel=channel) as bus:
        yield bus


@pytest.fixture
def runner(robot_config: RobotConfig, channel: str) -> Iterator[SimRunner]:
    robot = SimulatedRobot(robot_config)
    with SimRunner.open(robot, interface="virtual", channel=channel) as sim:
        yield sim


def is_running(sim: SimRunner) -> bool:
    return sim.running


def send(bus: can.BusABC, frame: tuple[int, bytes]) -> None:
    bus.send(can.Message(arbitration_id=frame[0], data=frame[1], is_extended_id=False))


def wait_for_frame(
    bus: can.BusABC,
    predicate: Callable[[can.Message], bool],
    timeout_s: float = WAIT_S,
    *,
    between: Callable[[], None] | None = None,
) -> can.Message:
    """The first frame satisfying ``predicate`` within ``timeout_s`` (fails the test if none)."""

    def matching() -> can.Message | None:
        msg = bus.recv(0.01)
        return msg if msg is not None and predicate(msg) else None

    found = wait_for(matching, timeout_s, what="a matching frame", poll_s=0.0, alive=between)
    assert found is not None
    return found


def status_of(node: int, check: Callable[[Status], bool]) -> Callable[[can.Message], bool]:
    def predicate(msg: can.Message) -> bool:
        if msg.arbitration_id != 0x30 + node:
            return False
        return check(parse_status(msg.arbitration_id, bytes(msg.data)))

    return predicate


class Driver:
    """Sends a WheelCommand to every board every 10 ms while the test waits for frames."""

    def __init__(self, bus: can.BusABC, cfg: RobotConfig, speed_radps: float) -> None:
        self.bus = bus
        self.cfg = cfg
        self.speed = speed_radps
        self.counter = 0
        self.next_s = time.monotonic()

    def __call__(self) -> None:
        if time.monotonic() >= self.next_s:
            self.next_s += 0.01
            for wheel in WHEEL_ORDER:
                send(
                    self.bus,
                    wheel_command(self.cfg.wheels[wheel].node_id, self.speed, self.counter),
                )
            self.counter = (self.counter + 1) % 16


def test_runner_feedback_and_status_arrive_at_their_rates(
    runner: SimRunner, host: can.BusABC, robot_config: RobotConfig
) -> None:
    wait_for_frame(host, lambda m: is_feedback(m.arbitration_id))
    counts: dict[int, int] = {}
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        msg = host.recv(0.05)
        if msg is not None:
            counts[msg.arbitration_id] = counts.get(msg.arbitration_id, 0) + 1
    for wheel in WHEEL_ORDER:
        node = robot_config.wheels[wheel].node_id
        assert 90 <= counts.get(0x40 + node, 0) <= 110  # 100 Hz feedback
        assert 8 <= counts.get(0x30 + node, 0) <= 12  # 10 Hz status
    assert runner.running
    runner.check()


def test_runner_arm_drive_and_command_timeout(
    runner: SimRunner, host: can.BusABC, robot_config: RobotConfig
) -> None:
    wait_for_frame(host, lambda m: is_status(m.arbitration_id))
    send(host, board_control(ARM, 0, None))
    drive = Driver(host, robot_config, 6.0)
    node = robot_config.wheels[Wheel.FRONT_RIGHT].node_id

    def moving(msg: can.Message) -> bool:
        if msg.arbitration_id != 0x40 + node:
            return False
        fb = parse_feedback(msg.arbitration_id, bytes(msg.data))
        return fb.armed and abs(fb.velocity_radps - 6.0) < 0.05

    wait_for_frame(host, moving, between=drive)
    # +6 rad/s in every board's sign: the mirrored left motors roll their wheels backwards, the
    # right ones forwards, so the robot turns counter-clockwise on the spot.
    pose = runner.truth().pose
    assert pose.theta > 0.01
    assert abs(pose.x) < 1e-3
    # The host stops sending: every board times out within command_timeout_s (+ a status period).
    wait_for_frame(
        host, status_of(node, lambda s: s.state == FAULT and s.faults == COMMAND_TIMEOUT)
    )
    with runner.locked() as robot:
        assert all(robot.board(w).faults & 0x08 for w in WHEEL_ORDER)


def test_runner_late_thread_takes_commands_at_their_bus_time(
    runner: SimRunner, host: can.BusABC, robot_config: RobotConfig
) -> None:
    # The runner's thread is held off for longer than the boards' command timeout (0.1 s) while
    # the host keeps commanding every 10 ms.  A board sees those commands when they were on the
    # bus (virtual: stamped when sent), so its watchdog must not trip; timed when the late
    # thread read them, every board saw a 0.15 s gap and latched COMMAND_TIMEOUT.
    node = robot_config.wheels[Wheel.FRONT_LEFT].node_id
    wait_for_frame(host, lambda m: is_status(m.arbitration_id))
    send(host, board_control(ARM, 0, None))
    drive = Driver(host, robot_config, 2.0)
    wait_for_frame(host, status_of(node, lambda s: s.state == ARMED), between=drive)

    def keep_driving(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            drive()
            time.sleep(0.001)

    with runner.locked():  # the runner waits for this lock: its thread is stalled
        keep_driving(1.5 * robot_config.firmware.command_timeout_s)
    keep_driving(0.3)
    with runner.locked() as robot:
        faults = {w: robot.board(w).faults for w in WHEEL_ORDER}
        armed = {w: robot.board(w).state is BoardState.ARMED for w in WHEEL_ORDER}
    assert faults == dict.fromkeys(WHEEL_ORDER, FaultFlags(0))
    assert all(armed.values()), armed
    assert runner.stats.frames_timed_on_receipt == 0


def test_runner_estop_latches_until_clear_faults(
    runner: SimRunner, host: can.BusABC, robot_config: RobotConfig
) -> None:
    node = robot_config.wheels[Wheel.REAR_LEFT].node_id
    wait_for_frame(host, lambda m: is_status(m.arbitration_id))
    send(host, board_control(ARM, 0, None))
    send(host, estop(0))
    wait_for_frame(host, status_of(node, lambda s: s.state == FAULT and s.faults == ESTOP))
    send(host, board_control(ARM, 1, None))  # ignored in FAULT
    time.sleep(0.15)
    wait_for_frame(host, status_of(node, lambda s: s.faults == ESTOP))
    send(host, board_control(CLEAR_FAULTS, 2, None))
    wait_for_frame(host, status_of(node, lambda s: s.state == IDLE and s.faults == 0))


def test_runner_fault_injection_silences_a_board_on_the_bus(
    runner: SimRunner, host: can.BusABC, robot_config: RobotConfig
) -> None:
    node = robot_config.wheels[Wheel.FRONT_LEFT].node_id
    wait_for_frame(host, lambda m: m.arbitration_id == 0x40 + node)
    with runner.locked() as robot:
        robot.inject(SilenceFrames(Wheel.FRONT_LEFT, frames="feedback", duration_s=0.3))
    # Drain what was already queued, then 0.2 s without front_left feedback but with the others.
    time.sleep(0.02)
    while host.recv(0.0) is not None:
        pass
    seen: set[int] = set()
    end = time.monotonic() + 0.2
    while time.monotonic() < end:
        msg = host.recv(0.01)
        if msg is not None:
            seen.add(msg.arbitration_id)
    assert 0x40 + node not in seen
    others = {0x40 + robot_config.wheels[w].node_id for w in WHEEL_ORDER if w != Wheel.FRONT_LEFT}
    assert others <= seen
    wait_for_frame(host, lambda m: m.arbitration_id == 0x40 + node, timeout_s=1.0)  # it comes back


def test_runner_stop_closes_the_bus_it_opened(robot_config: RobotConfig, channel: str) -> None:
    sim = SimRunner.open(SimulatedRobot(robot_config), interface="virtual", channel=channel)
    sim.start()
    assert is_running(sim)
    sim.stop()
    assert not is_running(sim)
    sim.stop()  # idempotent
    # (the autouse fixture fails this test if the bus were left open)


def test_runner_does_not_close_a_bus_it_was_given(robot_config: RobotConfig, channel: str) -> None:
    with can.Bus(interface="virtual", channel=channel) as bus:
        with SimRunner(SimulatedRobot(robot_config), bus):
            pass
        bus.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))  # still open


class _BrokenBus(can.BusABC):
    """A bus whose receive fails with something that is not a CanError."""

    def __init__(self) -> None:
        super().__init__(channel="broken")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        raise RuntimeError("driver exploded")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass


def test_runner_check_reports_a_dead_thread(robot_config: RobotConfig) -> None:
    bus = _BrokenBus()
    try:
        sim = SimRunner(SimulatedRobot(robot_config), bus)
        sim.start()
        deadline = time.monotonic() + WAIT_S
        while sim.running and time.monotonic() < deadline:
            time.sleep(0.01)
        with pytest.raises(DriveError, match="driver exploded"):
            sim.check()
        sim.stop()
    finally:
        bus.shutdown()


def test_runner_survives_garbage_frames(
    runner: SimRunner, host: can.BusABC, robot_config: RobotConfig
) -> None:
    for frame in [(0x21, b""), (0x7FF, b"\xff" * 8), (0x10, b"\x00")]:
        send(host, frame)
    host.send(can.Message(arbitration_id=0x21, data=b"\x00" * 4, is_extended_id=True))
    time.sleep(0.05)
    runner.check()
    assert runner.running
    wait_for_frame(host, lambda m: is_status(m.arbitration_id))
    assert runner.stats.frames_received >= 3


def test_runner_counts_bad_crc_and_stale_counters_then_latches(
    runner: SimRunner, host: can.BusABC, robot_config: RobotConfig
) -> None:
    node = robot_config.wheels[Wheel.FRONT_RIGHT].node_id
    wait_for_frame(host, lambda m: is_status(m.arbitration_id))
    # In IDLE (no watchdog to race with): commands are checked and counted all the same.
    good = wheel_command(node, 1.0, counter=5)
    send(host, good)
    send(host, (good[0], bytes([good[1][0] ^ 0x10]) + good[1][1:]))  # bad CRC
    send(host, good)  # stale: counter 5 again
    wait_for_frame(host, status_of(node, lambda s: s.rejected_frames == 2 and s.faults == 0))
    send(host, good)  # the third rejected frame in a row
    wait_for_frame(
        host, status_of(node, lambda s: s.state == FAULT and s.faults == BAD_COMMAND_FRAMES)
    )


def test_runner_scenario_reboot_is_seen_on_the_bus(
    robot_config: RobotConfig, channel: str, host: can.BusABC
) -> None:
    node = robot_config.wheels[Wheel.REAR_RIGHT].node_id
    robot = SimulatedRobot(robot_config)
    robot.load_scenario(
        parse_scenario(
            {"events": [{"at_s": 0.3, "fault": "reboot", "wheel": "rear_right", "downtime_s": 0.2}]}
        )
    )
    with SimRunner.open(robot, interface="virtual", channel=channel) as sim:
        send(host, board_control(ARM, 0, node))
        wait_for_frame(host, status_of(node, lambda s: s.state == ARMED))
        before = time.monotonic()
        # After the reboot: a status with counter 0 in IDLE, having been silent for the downtime.
        wait_for_frame(host, status_of(node, lambda s: s.counter == 0 and s.state == IDLE))
        assert time.monotonic() - before > 0.1
        assert [r.event for r in robot.fault_log] == ["start"]
        sim.check()


class _SlowRobot(SimulatedRobot):
    """A robot whose every step takes 3 ms: the 1 kHz loop is always behind its deadline."""

    def step(self, now_s: float, *, coalesce: bool = False) -> list[Frame]:
        time.sleep(0.003)
        return super().step(now_s, coalesce=coalesce)


def test_runner_that_cannot_keep_up_still_receives(
    robot_config: RobotConfig, channel: str, host: can.BusABC
) -> None:
    node = robot_config.wheels[Wheel.FRONT_LEFT].node_id
    with SimRunner.open(_SlowRobot(robot_config), interface="virtual", channel=channel) as sim:
        wait_for_frame(host, lambda m: is_status(m.arbitration_id))
        counter = [0]

        def keep_sending() -> None:
            send(host, board_control(ARM, counter[0], node))
            counter[0] = (counter[0] + 1) % 16

        wait_for_frame(host, status_of(node, lambda s: s.state == ARMED), between=keep_sending)
        assert sim.stats.overruns > 0  # it really was behind
        assert sim.stats.frames_received > 0


class _BusyBus(can.BusABC):
    """A bus on which a host frame is always waiting: every receive returns one at once.
    ``sent`` holds each sent frame with its send time (monotonic)."""

    def __init__(self, frame: tuple[int, bytes]) -> None:
        super().__init__(channel="busy")
        self._frame = frame
        self.sent: list[tuple[float, can.Message]] = []

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        time.sleep(0.0002)
        msg = can.Message(arbitration_id=self._frame[0], data=self._frame[1], is_extended_id=False)
        return msg, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((time.monotonic(), msg))


@pytest.mark.timing
def test_runner_sends_on_time_while_host_frames_keep_arriving(robot_config: RobotConfig) -> None:
    # Each received frame catches the boards up to its arrival time, and with it the frames due
    # by then.  Those must leave at once.  Before the fix the runner sent only when it woke for
    # a board's event without a frame in between; on a busy bus the frames left in bursts, late
    # by up to 0.36 s under load (in-process daemons went "status stale (0.358 s > 0.35 s)").
    node = robot_config.wheels[Wheel.FRONT_LEFT].node_id
    period_s = robot_config.firmware.feedback_period_s
    bus = _BusyBus(wheel_command(node, 0.0, 0))
    try:
        with SimRunner(SimulatedRobot(robot_config), bus):
            time.sleep(0.5)
    finally:
        bus.shutdown()
    feedback = [t for t, m in bus.sent if m.arbitration_id == 0x40 + node]
    assert len(feedback) >= 0.8 * 0.5 / period_s
    gaps = sorted(b - a for a, b in itertools.pairwise(feedback))
    # Each frame leaves within a few ms of its slot: no burst of frames held back.
    assert gaps[-1] < 2.0 * period_s, gaps[-5:]
    assert gaps[len(gaps) // 10] > 0.5 * period_s, gaps[:5]


def test_runner_that_stays_late_still_drains_the_bus(
    robot_config: RobotConfig, channel: str, host: can.BusABC, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A runner that cannot keep up (each turn of its loop takes 15 ms against a 1 ms tick, as
    # in an emulated HIL guest) must still take what the bus holds, up to its late-read limit
    # per turn.  Before the fix a frame that found a board's event due ended the reads, and a
    # late runner always finds one due: it took one frame per turn, its socket overflowed, and
    # the boards lost most commands (in the VM the sim read 12 % of them; the strafe did not
    # move and a board's command watchdog fired).
    step = SimulatedRobot.step

    def slow_step(self: SimulatedRobot, now_s: float, *, coalesce: bool = False) -> list[Frame]:
        time.sleep(0.015)
        return step(self, now_s, coalesce=coalesce)

    monkeypatch.setattr(SimulatedRobot, "step", slow_step)
    # Feedback every 2 ms per board: some board's event falls between almost any two frames.
    cfg = robot_config.replace(
        firmware=dataclasses.replace(robot_config.firmware, feedback_period_s=0.002)
    )
    node = cfg.wheels[Wheel.FRONT_LEFT].node_id
    sent = 300
    with SimRunner.open(SimulatedRobot(cfg), interface="virtual", channel=channel) as sim:
        for i in range(sent):
            send(host, wheel_command(node, 0.0, i % 16))
            time.sleep(0.001)
        # 300 frames in about 0.3 s: a runner taking one frame per 15 ms turn needs 4.5 s.
        wait_for(lambda: sim.stats.frames_received >= sent, 1.0)
        received = sim.stats.frames_received
        assert sim.stats.overruns > 0  # it really was late
    assert received >= sent, f"{received} of {sent} frames taken"
