"""The control loop against the simulated firmware over python-can's virtual bus.

Real threads and real time, so every bound is generous; what is checked is behaviour.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace

import can
import pytest

from firmware_proto.codec import default_codec
from firmware_proto.messages import BoardAction, BoardControl, CommandMode, WheelCommand
from mecanum_drive.bus.can_port import CanDriveHardware
from mecanum_drive.command.drive_state import DriveState, Request
from mecanum_drive.config import CanConfig, RobotConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import Wheel
from mecanum_drive.errors import SetpointError
from mecanum_drive.runtime.loop import DriveLoop
from mecanum_drive.sim.faults import SilenceFrames
from mecanum_drive.sim.robot import SimulatedRobot
from mecanum_drive.sim.runner import SimRunner
from tests.helpers import wait_for

pytestmark = pytest.mark.integration
_channels = itertools.count()


@dataclass
class Rig:
    cfg: RobotConfig
    loop: DriveLoop
    sim: SimRunner
    sniffer: can.BusABC
    frames: list[can.Message]

    def truth_speeds(self) -> list[float]:
        return [w.speed_radps for w in self.sim.truth().wheels]

    def arm(self) -> None:
        self.loop.request(Request.ARM)
        assert wait_for(lambda: self.loop.state is DriveState.ACTIVE, 2.0), (
            self.loop.health().reason
        )


class Feeder:
    """A client re-sending a setpoint at 20 Hz, as the jog tool and the daemon's clients do."""

    def __init__(self, loop: DriveLoop) -> None:
        self.loop = loop
        self.twist: Twist | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            if self.twist is not None:
                self.loop.set_twist(self.twist)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def tolerant(robot_config: RobotConfig, channel: str) -> RobotConfig:
    """The default config on a virtual channel, with the boards' own command timeout at 0.3 s.

    These tests share a 2-core machine with the simulator's 1 kHz thread; a loop starved for
    more than 100 ms (the default) would rightly trip a board's watchdog, which is not what
    they test (tests/sim/test_sim_board.py does).
    """
    return robot_config.replace(
        can=CanConfig("virtual", channel, 500_000),
        firmware=replace(robot_config.firmware, command_timeout_s=0.3),
    )


@pytest.fixture
def rig(robot_config: RobotConfig) -> Iterator[Rig]:
    cfg = tolerant(robot_config, f"drive-it-{next(_channels)}")
    channel = cfg.can.channel
    sim = SimRunner.open(
        SimulatedRobot(cfg), interface="virtual", channel=channel, receive_own_messages=False
    )
    sim.start()
    sniffer = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    frames: list[can.Message] = []
    hw = CanDriveHardware.open(cfg)
    loop = DriveLoop(cfg, hw, realtime=False)
    loop.start()
    rig = Rig(cfg, loop, sim, sniffer, frames)
    try:
        yield rig
    finally:
        loop.stop()
        sim.stop()
        sniffer.shutdown()


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        out.append(msg)
    return out


def test_robot_reaches_the_commanded_twist(rig: Rig) -> None:
    rig.arm()
    feeder = Feeder(rig.loop)
    try:
        feeder.twist = Twist(0.3, -0.2, 0.4)
        # vx needs 0.3 s at 1 m/s^2; give it 1.5 s.
        time.sleep(1.5)
        truth = rig.sim.truth().twist
        assert truth.vx == pytest.approx(0.3, abs=0.02)
        assert truth.vy == pytest.approx(-0.2, abs=0.02)
        assert truth.wz == pytest.approx(0.4, abs=0.04)
        assert rig.loop.state is DriveState.ACTIVE
    finally:
        feeder.close()


def test_setpoints_stop_wheels_stop_within_timeout_plus_deceleration(rig: Rig) -> None:
    rig.arm()
    feeder = Feeder(rig.loop)
    feeder.twist = Twist(0.5, 0.0, 0.0)
    time.sleep(1.0)
    assert min(abs(s) for s in rig.truth_speeds()) > 5.0
    feeder.close()  # the client goes quiet
    stopped_at = time.monotonic()
    # cmd_timeout 0.5 s + 0.5 m/s / 2 m/s^2 = 0.75 s, plus the motor's 30 ms lag: allow 1.5 s.
    assert wait_for(lambda: max(abs(s) for s in rig.truth_speeds()) < 0.05, 3.0)
    elapsed = time.monotonic() - stopped_at
    assert 0.5 <= elapsed <= 1.5, elapsed
    # The drive is still ACTIVE (a timeout is not a fault) and the boards are not in fault.
    assert rig.loop.state is DriveState.ACTIVE
    assert rig.loop.health().setpoints.timeouts == 1


def test_silenced_board_faults_and_all_wheels_go_to_zero(rig: Rig) -> None:
    rig.arm()
    feeder = Feeder(rig.loop)
    try:
        feeder.twist = Twist(0.4, 0.0, 0.0)
        time.sleep(1.0)
        with rig.sim.locked() as robot:
            robot.inject(SilenceFrames(Wheel.REAR_LEFT, "all"))
        silenced = time.monotonic()
        assert wait_for(lambda: rig.loop.state is DriveState.FAULT, 1.0)
        # Within the status timeout plus two cycles (generous: plus scheduling slack).
        assert time.monotonic() - silenced <= rig.cfg.health.status_timeout_s + 0.02 + 0.1
        assert "rear_left" in rig.loop.health().reason
        drain(rig.sniffer)
        time.sleep(0.1)
        cmds = [
            default_codec().decode(m.arbitration_id, bytes(m.data))
            for m in drain(rig.sniffer)
            if 0x20 <= m.arbitration_id < 0x30
        ]
        assert cmds, "no commands on the bus after the fault"
        assert all(
            isinstance(c, WheelCommand) and c.velocity_radps == 0.0 and c.mode is CommandMode.HOLD
            for c in cmds
        )
        # Every wheel (the silent one too: it still listens) comes to rest.
        assert wait_for(lambda: max(abs(s) for s in rig.truth_speeds()) < 0.05, 2.0)
    finally:
        feeder.close()


def test_silent_board_detected_by_the_windowed_supervision_in_real_time(
    robot_config: RobotConfig,
) -> None:
    """Issue 14: a silent board within (3 + miss_budget) feedback periods on an exact clock
    (tests/runtime/test_loop_faults.py); here in real time, threads and the virtual bus, on a
    machine others load too: well before the absolute limit (0.2 s), named by the windowed
    rule, and every wheel at rest soon after (the simulator's truth)."""
    cfg = tolerant(robot_config, f"drive-it-{next(_channels)}")
    sim = SimRunner.open(
        SimulatedRobot(cfg),
        interface="virtual",
        channel=cfg.can.channel,
        receive_own_messages=False,
    )
    sim.start()
    entered: list[float] = []

    def watch(now_s: float, result: object, snap: object) -> None:
        del snap
        if not entered and result.state.state is DriveState.FAULT:  # type: ignore[attr-defined]
            entered.append(now_s)

    loop = DriveLoop(cfg, CanDriveHardware.open(cfg), observers=(watch,), realtime=False)
    loop.start()
    feeder = Feeder(loop)
    try:
        loop.request(Request.ARM)
        assert wait_for(lambda: loop.state is DriveState.ACTIVE, 2.0), loop.health().reason
        feeder.twist = Twist(0.4, 0.0, 0.0)
        time.sleep(1.0)
        with sim.locked() as robot:
            robot.inject(SilenceFrames(Wheel.FRONT_RIGHT, "all"))
            silenced = robot.fault_log[-1].time_s
        assert wait_for(lambda: entered, 1.0)
        rest = wait_for(
            lambda: max(abs(w.speed_radps) for w in sim.truth().wheels) < 0.1 and time.monotonic(),
            2.0,
        )
        detected = entered[0] - silenced
        print(f"silent board: FAULT after {detected:.3f} s, at rest after {rest - silenced:.3f} s")
        cause = loop.cause
        assert cause is not None
        assert (cause.source, cause.rule, cause.message) == (
            "front_right",
            "deadline missed",
            "WheelFeedback",
        ), cause
        assert detected < 0.1
        assert rest - silenced < 0.3
    finally:
        feeder.close()
        loop.stop()
        sim.stop()


def test_estop_stops_at_once_and_latches(rig: Rig) -> None:
    rig.arm()
    feeder = Feeder(rig.loop)
    try:
        feeder.twist = Twist(0.5, 0.0, 0.0)
        time.sleep(1.0)
        rig.loop.request(Request.ESTOP)
        assert wait_for(lambda: rig.loop.state is DriveState.ESTOP, 0.5)
        # The boards stop immediately (target zero at once; the motor lag is 30 ms).
        assert wait_for(lambda: max(abs(s) for s in rig.truth_speeds()) < 0.05, 0.5)
        boards = rig.sim.truth().wheels
        assert all(w.state.name == "FAULT" for w in boards)
        rig.loop.request(Request.ARM)
        time.sleep(0.3)
        assert rig.loop.state is DriveState.ESTOP
        rig.loop.request(Request.CLEAR_FAULTS)
        rig.loop.request(Request.ARM)
        assert wait_for(lambda: rig.loop.state is DriveState.ACTIVE, 2.0), rig.loop.health().reason
    finally:
        feeder.close()


def test_nan_setpoints_never_produce_a_frame(rig: Rig) -> None:
    rig.arm()
    drain(rig.sniffer)
    for bad in (math.nan, math.inf, -math.inf):
        for field in ("vx", "vy", "wz"):
            with pytest.raises(SetpointError):
                rig.loop.set_twist(replace(Twist(0.1, 0.1, 0.1), **{field: bad}))
    time.sleep(0.2)
    frames = drain(rig.sniffer)
    cmds = [
        default_codec().decode(m.arbitration_id, bytes(m.data))
        for m in frames
        if 0x20 <= m.arbitration_id < 0x30
    ]
    assert len(cmds) >= 40
    assert all(isinstance(c, WheelCommand) and c.velocity_radps == 0.0 for c in cmds)
    assert rig.loop.health().setpoints.rejected == 9


def test_shutdown_sends_zero_then_disarm(robot_config: RobotConfig) -> None:
    cfg = tolerant(robot_config, f"drive-it-{next(_channels)}")
    channel = cfg.can.channel
    sim = SimRunner.open(
        SimulatedRobot(cfg), interface="virtual", channel=channel, receive_own_messages=False
    )
    sim.start()
    sniffer = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        loop = DriveLoop(cfg, CanDriveHardware.open(cfg), realtime=False)
        loop.start()
        loop.request(Request.ARM)
        assert wait_for(lambda: loop.state is DriveState.ACTIVE, 2.0)
        for _ in range(20):
            loop.set_twist(Twist(0.4, 0.0, 0.0))
            time.sleep(0.05)
        drain(sniffer)
        loop.stop()
        host = [
            default_codec().decode(m.arbitration_id, bytes(m.data))
            for m in drain(sniffer)
            if m.arbitration_id < 0x30
        ]
        disarms = [
            i
            for i, m in enumerate(host)
            if isinstance(m, BoardControl) and m.action is BoardAction.DISARM
        ]
        assert disarms, host[-10:]
        before = [m for m in host[: disarms[0]] if isinstance(m, WheelCommand)]
        assert before[-4 * cfg.control.shutdown_zero_cycles :]
        assert all(
            c.velocity_radps == 0.0 and c.mode is CommandMode.HOLD
            for c in before[-4 * cfg.control.shutdown_zero_cycles :]
        )
        assert host[-1] == host[disarms[-1]]  # nothing after the disarm
        assert wait_for(lambda: all(w.state.name == "IDLE" for w in sim.truth().wheels), 1.0), [
            (w.state, w.faults) for w in sim.truth().wheels
        ]
    finally:
        sim.stop()
        sniffer.shutdown()


COURSE = (  # (duration s, twist): straight runs, strafes, rotations, diagonals, arcs
    (3.0, Twist(0.4, 0.0, 0.0)),
    (2.5, Twist(0.0, 0.3, 0.0)),
    (2.5, Twist(0.0, 0.0, 0.8)),
    (2.5, Twist(0.3, -0.3, 0.0)),
    (3.0, Twist(0.3, 0.0, 0.6)),
    (3.0, Twist(0.3, 0.0, -0.6)),
    (2.0, Twist(-0.3, 0.1, 0.0)),
    (1.5, Twist(0.0, 0.0, 0.0)),
)


@pytest.mark.slow
def test_odometry_in_the_loop_meets_the_clean_course_target(robot_config: RobotConfig) -> None:
    """Issue 6's clean-course target, through the real loop and simulated firmware: final
    position error below 0.5 % of the path length, heading error below 0.5 degrees."""
    from mecanum_drive.odometry.estimator import Odometry
    from mecanum_drive.odometry.feed import OdometryFeed

    cfg = tolerant(robot_config, f"drive-it-{next(_channels)}")
    sim = SimRunner.open(
        SimulatedRobot(cfg),
        interface="virtual",
        channel=cfg.can.channel,
        receive_own_messages=False,
    )
    sim.start()
    feed = OdometryFeed(Odometry.from_config(cfg))
    loop = DriveLoop(cfg, CanDriveHardware.open(cfg), observers=(feed,), realtime=False)
    loop.start()
    try:
        loop.request(Request.ARM)
        assert wait_for(lambda: loop.state is DriveState.ACTIVE, 2.0), loop.health().reason
        for duration_s, twist in COURSE:
            end = time.monotonic() + duration_s
            while time.monotonic() < end:
                loop.set_twist(twist)
                time.sleep(0.05)
        assert wait_for(lambda: abs(sim.truth().twist.vx) + abs(sim.truth().twist.wz) < 1e-3, 3.0)
        time.sleep(0.3)
        truth = sim.truth()
        odom = feed.snapshot()
        assert loop.state is DriveState.ACTIVE, loop.health().reason
    finally:
        loop.stop()
        sim.stop()
    path_m = truth.distance_m
    assert path_m > 3.0
    error_m = math.hypot(odom.pose.x - truth.pose.x, odom.pose.y - truth.pose.y)
    heading_deg = math.degrees(abs(math.remainder(odom.pose.theta - truth.pose.theta, math.tau)))
    print(
        f"path {path_m:.2f} m, position error {error_m * 100:.2f} cm "
        f"({100 * error_m / path_m:.3f} %), heading error {heading_deg:.3f} deg"
    )
    assert error_m / path_m < 0.005
    assert heading_deg < 0.5
