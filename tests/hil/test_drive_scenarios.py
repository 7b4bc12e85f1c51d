"""The whole bridge on a real vcan bus: simulated boards, daemon and client, three processes.

``mecanum-drive sim`` (the four boards, with ``--truth-log`` and a ``--scenario``),
``mecanum-drive run`` (the daemon) and this test (a :class:`~mecanum_drive.api.client.DriveClient`
on the daemon's socket, plus raw socketcan frames of its own) each run in their own process and
talk only over vcan and the socket; ``mecanum-drive monitor --once`` is a fourth process.

Cost is the constraint: under the emulated guest each child spends 30-60 s importing numpy (the
daemon also scipy and filterpy), so the simulator and the daemon start ONCE for this module and
the scenarios run in sequence against them, in file order, each restoring the state it needs
(``clear_faults`` + ``arm``) first.  Both run with :data:`drive_rig.GUEST_OVERRIDES` (10 Hz
loop, 10 Hz feedback, timeouts of many periods: the guest runs 10-50x slower than a host, the
simulator needs most of a CPU there, and a stall must not look like a fault; the docstring of
GUEST_OVERRIDES says why each value), the simulator with a 20 Hz tick (``--tick-hz``; frames
still leave at their own times).  The simulator starts with a scenario file (``front_left``
latches OVER_TEMPERATURE once, at once: the first scenario must see it block the arm and clear
it); the silent board is made silent when the test wants it, through the simulator's control
socket (``--control``).  The SIGKILL scenario kills the daemon, so it runs last.

Bounds are generous (behaviour, not timing): the guest's scheduling decides when frames move.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import shutil
import signal
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
from drive_rig import (
    REST_SPEED_RADPS,
    WHEELS,
    Rig,
    StartupScenario,
    TruthLog,
    TruthRecord,
    relative_pose,
    simulator_args,
    wrap,
    write_guest_config,
)
from hil_process import LoggedProcess, stop_process

from firmware_proto.crc import frame_crc
from mecanum_drive.api.client import DriveClientError
from mecanum_drive.config import load_config
from tests.helpers import wait_for

pytestmark = pytest.mark.vcan

#: The board made silent through the control socket, and for how long: longer than the
#: guest's health.status_timeout_s (8 s) and feedback_timeout_s (6 s).
SILENT_WHEEL = "rear_right"
SILENCE_S = 12.0
#: The scenario file's fault: a one-off latch, 1 s after the simulation starts (before the daemon
#: is ready: it imports for tens of seconds).
STARTUP_FAULT = StartupScenario("front_left", "over_temperature", 1.0)
#: Simulator tick in the guest, Hz (default 1000: the guest spends most of a CPU on it).  The
#: runner wakes at each board's event anyway (every 25 ms at the guest's rates); the tick only
#: bounds its sleep, and each empty wake-up costs it a receive call and its bookkeeping (100 Hz
#: against 20 Hz: 16 % more of the simulator's CPU, measured on a host, 2026-12-17).
SIM_TICK_HZ = 20
#: SIGTERM, then SIGKILL after this long, for the rig's children at its teardown, s.
CHILD_STOP_GRACE_S = 10.0
#: The monitor's listening time, s.
MONITOR_LISTEN_S = 5.0
#: A wheel faster than this is turning (0.2 m/s is 2.6 rad/s on the wheel), rad/s.
MOVING_RADPS = 0.5
#: Odometry tolerance against the ground truth: a floor plus a share of the path, or of the
#: angle turned.  Generous: in the guest the simulator falls behind at times, so feedback
#: leaves late and in bursts (the daemon times samples by the kernel's receive stamp, which
#: cannot know that), and a turn then looks like a slipping wheel to the filter.  Measured in
#: the guest: square 0.015-0.075 m / 0.09-0.21 rad, strafe 0.02 m (docs/hil.md); on a host
#: the same square is within a few millimetres and 0.04 rad; accuracy is measured there
#: (docs/odometry.md).
ODOM_POS_FLOOR_M = 0.1
ODOM_POS_PER_M = 0.1
ODOM_HEADING_FLOOR_RAD = 0.1
ODOM_HEADING_PER_RAD = 0.05


@pytest.fixture(scope="module")
def rig(
    vcan_channel: str,
    start_module_process: Callable[..., LoggedProcess],
    tmp_path_factory: pytest.TempPathFactory,
    board_implementation: str,
    request: pytest.FixtureRequest,
) -> Iterator[Rig]:
    """The simulator and the daemon on vcan, started side by side (their imports overlap), and
    a client connected to the daemon; the boards' firmware is ``board_implementation``'s
    (``python``: ``mecanum-drive sim``; ``c``: ``board_host``, built by ``c_board_host``)."""
    _expect_quiet_bus(vcan_channel)
    directory = tmp_path_factory.mktemp(f"drive-{board_implementation}")
    config = write_guest_config(directory / "guest.yaml")
    scenario = STARTUP_FAULT.write(directory / "startup.yaml")
    truth_path = directory / "truth.jsonl"
    # The sockets in a short directory of their own: AF_UNIX paths have 107 bytes at most, and
    # a --basetemp may be long or on a file system without sockets (9p in the VM).
    socket_dir = Path(tempfile.mkdtemp(prefix="mecanum-hil-"))
    socket_path = socket_dir / "drive.sock"
    control_path = socket_dir / "sim.sock"
    bus = ["--config", config, "--interface", "socketcan", "--channel", vcan_channel]
    sim_args, sim_module = simulator_args(
        board_implementation,
        config_path=config,
        channel=vcan_channel,
        truth_path=truth_path,
        truth_rate_hz=10,
        startup=STARTUP_FAULT,
        scenario_path=scenario,
        control_path=control_path,
        tick_hz=SIM_TICK_HZ,
        board_host=(
            request.getfixturevalue("c_board_host") if board_implementation == "c" else None
        ),
    )
    sim = start_module_process(sim_args, module=sim_module, label="sim")
    # MECANUM_HIL_RECORD=1 (with --basetemp under .hil/run, which the VM writes back): the
    # daemon records the bus, for a failure that the test's own output does not explain.
    record = (
        ["--record", str(directory / "bus.log")] if os.environ.get("MECANUM_HIL_RECORD") else []
    )
    daemon = start_module_process(
        ["--log-level", "info", "run", *bus, "--socket", socket_path, *record], label="daemon"
    )
    rig = Rig(
        sim=sim,
        daemon=daemon,
        truth=TruthLog(truth_path),
        socket_path=socket_path,
        control_path=control_path,
        config_path=config,
        channel=vcan_channel,
        progress_path=directory / "progress.log",
        start_child=start_module_process,
    )
    try:
        t0 = time.monotonic()
        rig.wait_ready()
        rig.note(f"simulator and daemon ready {time.monotonic() - t0:.1f} s after their start")
        yield rig
    finally:
        rig.close()
        # This rig's children go with it, not at the end of the module: the module runs once
        # per board implementation, and a simulator left running would talk on the same ids as
        # the next implementation's boards (two WheelStatus streams per board: every scenario
        # of the second implementation then fails on the first one's frames).
        for child in (rig.monitor, rig.daemon, rig.sim):
            if child is not None:
                stop_process(child, CHILD_STOP_GRACE_S)
        shutil.rmtree(socket_dir, ignore_errors=True)


def _expect_quiet_bus(channel: str, listen_s: float = 1.0) -> None:
    """Fail unless nothing is sent on ``channel`` for ``listen_s``: a rig needs the bus to
    itself (a child of an earlier module or implementation still running would answer for its
    boards)."""
    with can.Bus(interface="socketcan", channel=channel) as bus:
        frame = bus.recv(listen_s)
    assert frame is None, (
        f"{channel} is not quiet before the rig starts: {frame} (a simulator or daemon of an "
        "earlier module still running?)"
    )


@pytest.fixture(autouse=True)
def _load_report(rig: Rig) -> Iterator[None]:
    """After each scenario, note how the children keep up (loop lateness, simulator overruns)."""
    yield
    if rig.client is None or rig.daemon.poll() is not None:
        return
    with contextlib.suppress(DriveClientError):
        loop = rig.health()["loop"]
        rig.note(
            f"daemon loop: {loop['cycles']} cycles, {loop['missed_cycles']} missed, lateness "
            f"p99 {loop['lateness_p99_s']} s max {loop['lateness_max_s']} s, cpu p50 "
            f"{loop['cpu_p50_s']} s; simulator: {rig.sim_progress()}"
        )


def odometry_pose(data: dict[str, Any]) -> tuple[float, float, float]:
    pose = data["pose"]
    return (float(pose["x"]), float(pose["y"]), float(pose["theta"]))


def truth_pose(record: TruthRecord) -> tuple[float, float, float]:
    return (record.x, record.y, record.theta)


def at_rest_snapshot(rig: Rig) -> tuple[TruthRecord, tuple[float, float, float]]:
    """Command zero, wait until the wheels and the odometry's estimate are at rest; return the
    ground truth and the odometry pose then."""
    rest = rig.halt()
    odom = rig.odometry_after(rest.t + 0.2, at_rest=True)
    truth = rig.truth_after(float(odom["stamp_s"]))
    rig.note(
        f"at rest: the odometry's estimate {float(odom['stamp_s']) - rest.t:.2f} s after the "
        f"wheels; odometry counters {odom['counters']}"
    )
    return truth, odometry_pose(odom)


def compare_odometry(
    rig: Rig,
    label: str,
    truth0: TruthRecord,
    odom0: tuple[float, float, float],
    truth1: TruthRecord,
    odom1: tuple[float, float, float],
    turned_rad: float,
) -> tuple[float, float, float]:
    """Check the odometry's motion between two rests against the ground truth's; return the
    true motion (``start^-1 * end``: x, y, theta in the start pose's frame)."""
    true_rel = relative_pose(truth_pose(truth0), truth_pose(truth1))
    odom_rel = relative_pose(odom0, odom1)
    distance = truth1.distance_m - truth0.distance_m
    pos_err = math.hypot(true_rel[0] - odom_rel[0], true_rel[1] - odom_rel[1])
    heading_err = abs(
        math.atan2(math.sin(true_rel[2] - odom_rel[2]), math.cos(true_rel[2] - odom_rel[2]))
    )
    pos_tol = ODOM_POS_FLOOR_M + ODOM_POS_PER_M * distance
    heading_tol = ODOM_HEADING_FLOOR_RAD + ODOM_HEADING_PER_RAD * turned_rad
    rig.note(
        f"{label}: path {distance:.3f} m; truth moved ({true_rel[0]:+.3f}, {true_rel[1]:+.3f}, "
        f"{true_rel[2]:+.3f}), odometry ({odom_rel[0]:+.3f}, {odom_rel[1]:+.3f}, "
        f"{odom_rel[2]:+.3f}); error {pos_err:.4f} m (tol {pos_tol:.3f}), "
        f"{heading_err:.4f} rad (tol {heading_tol:.3f})"
    )
    load = f"(simulator: {rig.sim_progress()}; sent/s vs nominal {rig.sim_send_rate()})"
    assert pos_err <= pos_tol, f"{label}: odometry position off by {pos_err:.3f} m {load}"
    assert heading_err <= heading_tol, f"{label}: heading off by {heading_err:.3f} rad {load}"
    return true_rel


def test_scenario_file_fault_blocks_arming_until_cleared(rig: Rig) -> None:
    """The simulator's scenario file latches OVER_TEMPERATURE on front_left (before the daemon
    is ready): an arm is held back naming the board and the fault, and nothing moves; after
    clear_faults the drive arms.  Runs first (the latch is a one-off)."""
    client = rig.drive_client
    wait_for(
        lambda: any(
            f["event"] == "start" and f["wheel"] == STARTUP_FAULT.wheel for f in rig.sim_faults()
        ),
        60.0,
        what="the scenario's fault in the simulator's fault log",
        alive=rig.check_alive,
        poll_s=0.1,
    )
    assert rig.health()["state"] == "DISABLED"
    t_arm = time.monotonic()
    client.arm()
    last: dict[str, Any] = {}

    def held_back() -> bool:
        last.update(rig.health())
        reason = str(last.get("reason"))
        return "arm" in reason and "front_left: fault OVER_TEMPERATURE" in reason

    wait_for(
        held_back,
        30.0,
        what="the arm held back by front_left's fault",
        alive=rig.check_alive,
        detail=lambda: f"last health: {last.get('state')}: {last.get('reason')}",
        poll_s=0.1,
    )
    rig.note(f"arm held back: {last['state']}: {last['reason']}")
    assert last["state"] == "DISABLED", last["reason"]
    board = next(b for b in last["boards"] if b["wheel"] == STARTUP_FAULT.wheel)
    assert "OVER_TEMPERATURE" in board["faults"], board
    rig.drive(0.2, 0.0, 0.0, 1.0)  # a twist while not armed moves nothing
    assert all(r.max_speed_radps < REST_SPEED_RADPS for r in rig.truth.since(t_arm))
    client.clear_faults()
    rig.activate()
    health = rig.health()
    assert all(not b["faults"] for b in health["boards"]), health["boards"]
    rig.halt()


def test_drive_square_odometry_matches_ground_truth(rig: Rig) -> None:
    """Four legs forward, each followed by a quarter turn left: the odometry's pose change
    matches the simulator's ground truth (ODOM_* tolerances)."""
    rig.activate()
    truth0, odom0 = at_rest_snapshot(rig)
    for _ in range(4):
        rig.drive(0.15, 0.0, 0.0, 2.0)
        rig.drive(0.0, 0.0, 0.5, 3.2)
    truth1, odom1 = at_rest_snapshot(rig)
    assert rig.health()["state"] == "ACTIVE"
    # What the ground truth did: a path with four left turns.  How far each turn went depends
    # on when the commands got through, so the shape is checked loosely, by the truth itself.
    path = [r for r in rig.truth.records if truth0.t <= r.t <= truth1.t]
    turned = sum(abs(wrap(b.theta - a.theta)) for a, b in itertools.pairwise(path))
    distance = truth1.distance_m - truth0.distance_m
    rig.note(f"square: the truth turned {turned:.2f} rad in all (4 x pi/2 = 6.28 commanded)")
    assert distance > 0.8, f"the robot travelled only {distance:.3f} m"
    assert turned > math.pi, f"the robot turned only {turned:.2f} rad"
    compare_odometry(rig, "square", truth0, odom0, truth1, odom1, turned_rad=turned)


def test_strafe_odometry_matches_ground_truth(rig: Rig) -> None:
    """A pure sideways move (mecanum strafe to the left): the truth moves along +y only, and
    the odometry follows it."""
    rig.activate()
    truth0, odom0 = at_rest_snapshot(rig)
    rig.drive(0.0, 0.2, 0.0, 3.0)
    truth1, odom1 = at_rest_snapshot(rig)
    true_rel = compare_odometry(rig, "strafe", truth0, odom0, truth1, odom1, turned_rad=0.0)
    assert true_rel[1] > 0.4, f"strafed only {true_rel[1]:.3f} m to the left"
    assert abs(true_rel[0]) < 0.2 * true_rel[1]
    assert abs(true_rel[2]) < 0.1


def test_setpoints_stop_then_wheels_stop(rig: Rig) -> None:
    """The client stops sending while the robot moves: the daemon's setpoint watchdog
    (control.cmd_timeout_s) brings the wheels to rest by itself, and the drive stays ACTIVE
    (the boards keep getting commands; none of them times out)."""
    rig.activate()
    timeouts_before = rig.health()["setpoints"]["timeouts"]
    rig.drive(0.2, 0.0, 0.0, 2.0)
    last_setpoint = time.monotonic()
    moving = rig.truth_after(last_setpoint)
    assert moving.max_speed_radps > MOVING_RADPS, f"not moving: {moving.describe()}"
    rest = rig.wait_rest(last_setpoint, timeout_s=30.0)
    health = rig.health()
    rig.note(f"wheels at rest {rest.t - last_setpoint:.2f} s after the last setpoint")
    assert health["state"] == "ACTIVE", health["reason"]
    assert health["setpoints"]["timeouts"] > timeouts_before
    assert all(w.state == "ARMED" and not w.faults for w in rest.wheels.values()), rest.describe()


def test_estop_latches_until_cleared(rig: Rig) -> None:
    """E-stop while driving: every board stops and latches ESTOP; arming is refused until
    clear_faults; after it the drive arms and moves again."""
    client = rig.drive_client
    rig.activate()
    rig.drive(0.2, 0.0, 0.0, 1.5)
    t_estop = time.monotonic()
    client.estop()
    rig.wait_state("ESTOP", timeout_s=20.0)
    rest = rig.wait_rest(t_estop)
    latched = wait_for(
        lambda: next(
            (
                r
                for r in rig.truth.since(t_estop)
                if all(w.state == "FAULT" and "ESTOP" in w.faults for w in r.wheels.values())
            ),
            None,
        ),
        30.0,
        what="every board in FAULT with ESTOP",
        alive=rig.check_alive,
        poll_s=0.1,
    )
    rig.note(f"e-stop: at rest after {rest.t - t_estop:.2f} s; {latched.describe()}")
    # Latched: an arm is refused and a twist moves nothing.
    client.arm()
    t_refused = time.monotonic()
    rig.drive(0.2, 0.0, 0.0, 1.5)
    health = rig.health()
    assert health["state"] == "ESTOP"
    assert "clear faults first" in health["reason"], health["reason"]
    assert all(r.max_speed_radps < REST_SPEED_RADPS for r in rig.truth.since(t_refused))
    # Cleared: the boards go back to IDLE without faults, and the drive works again.
    t_clear = time.monotonic()
    client.clear_faults()
    rig.wait_state("DISABLED", timeout_s=20.0)
    wait_for(
        lambda: any(
            all(w.state == "IDLE" and not w.faults for w in r.wheels.values())
            for r in rig.truth.since(t_clear)
        ),
        30.0,
        what="every board IDLE without faults",
        alive=rig.check_alive,
        poll_s=0.1,
    )
    rig.activate()
    rig.drive(0.2, 0.0, 0.0, 1.5)
    moving = rig.truth_after(time.monotonic())
    assert moving.max_speed_radps > MOVING_RADPS, (
        f"not moving after clear + arm: {moving.describe()}"
    )
    rig.halt()


def _feedback_with_bad_crc(node: int, counter: int) -> can.Message:
    frame_id = 0x040 + node
    data = bytearray(8)
    data[1] = counter & 0x0F
    data[0] = frame_crc(frame_id, bytes(data)) ^ 0xA5
    return can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False)


def _status_too_short(node: int) -> can.Message:
    return can.Message(arbitration_id=0x030 + node, data=bytes(7), is_extended_id=False)


def _command_with_bad_crc(node: int) -> can.Message:
    frame_id = 0x020 + node
    data = bytearray(4)
    data[1] = 0x01  # HOLD, counter 1
    data[0] = frame_crc(frame_id, bytes(data)) ^ 0x5A
    return can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False)


def test_corrupted_frames_are_counted_and_ignored(
    rig: Rig, open_bus: Callable[..., can.BusABC]
) -> None:
    """While the robot drives, this process puts corrupted frames on the bus: feedback with a
    bad CRC and a too-short status (to the daemon), commands with a bad CRC (to a board).  The
    daemon counts each in ``link.decode_errors`` by kind, the board in its ``RejectedFrames``;
    within the supervision's error budget nothing else happens: the drive stays ACTIVE and the
    wheels keep turning.

    A refused frame is a sequence error of its stream (docs/control.md, "Supervision"): more
    than ``max_window_errors`` among a stream's last ``window_frames`` arrivals is a FAULT (a
    CRC storm, which the campaign covers).  So each corrupted frame of a stream here follows
    the previous one by a whole window of that stream's frames: at most one per window.
    """
    bus = open_bus()
    supervision = load_config(rig.config_path).supervision
    firmware = load_config(rig.config_path).firmware
    feedback_window_s = supervision.feedback.window_frames * firmware.feedback_period_s
    status_window_s = supervision.status.window_frames * firmware.status_period_s
    rig.activate()
    rig.drive(0.15, 0.0, 0.0, 1.0)
    before = rig.health()
    rejected_before = {b["wheel"]: b["rejected_frames"] for b in before["boards"]}
    # Each stream's corrupted frames one window apart, interleaved (five feedback of board 1,
    # three statuses of board 2), and two bad commands apart (never three in a row, which
    # latches the board).
    schedule = sorted(
        [(k * feedback_window_s, _feedback_with_bad_crc(1, k)) for k in range(5)]
        + [(k * status_window_s, _status_too_short(2)) for k in range(3)]
        + [(0.5 + k * 0.5, _command_with_bad_crc(0)) for k in range(2)],
        key=lambda item: item[0],
    )
    t_start = time.monotonic()
    for at_s, frame in schedule:
        rig.drive(0.15, 0.0, 0.0, max(0.0, t_start + at_s - time.monotonic()))
        bus.send(frame)
    rig.drive(0.15, 0.0, 0.0, 1.0)
    moving = rig.truth_after(time.monotonic())
    last: dict[str, Any] = {}

    def counted() -> bool:
        last.update(rig.health())
        errors = last["link"]["decode_errors"]
        board = next(b for b in last["boards"] if b["wheel"] == "front_left")
        return (
            errors.get("CrcError", 0) - before["link"]["decode_errors"].get("CrcError", 0) >= 5
            and board["rejected_frames"] is not None
            and (board["rejected_frames"] - rejected_before["front_left"]) % 256 >= 2
        )

    rig.drive(0.15, 0.0, 0.0, 0.5)
    wait_for(
        counted,
        30.0,
        what="the corrupted frames to be counted",
        alive=rig.check_alive,
        detail=lambda: f"health link {last.get('link')}",
        poll_s=0.1,
    )
    health = dict(last)
    rig.halt()
    errors_before = before["link"]["decode_errors"]
    errors = health["link"]["decode_errors"]
    delta = {
        k: errors.get(k, 0) - errors_before.get(k, 0) for k in set(errors) | set(errors_before)
    }
    rig.note(
        f"decode errors counted: {delta}; rejected frames by front_left: "
        f"{rejected_before['front_left']} -> {[b['rejected_frames'] for b in health['boards']]}"
    )
    assert {k: v for k, v in delta.items() if v} == {"CrcError": 5, "FrameLengthError": 3}
    assert health["link"]["counter_repeats"] == before["link"]["counter_repeats"]
    rejected = {b["wheel"]: b["rejected_frames"] for b in health["boards"]}
    assert (rejected["front_left"] - rejected_before["front_left"]) % 256 == 2
    assert all(rejected[w] == rejected_before[w] for w in WHEELS if w != "front_left")
    assert health["state"] == "ACTIVE", health["reason"]
    assert all(not b["faults"] for b in health["boards"])
    assert moving.max_speed_radps > MOVING_RADPS, f"the wheels stopped: {moving.describe()}"


def test_silent_board_faults_the_drive_and_stops_every_wheel(rig: Rig) -> None:
    """While the robot drives, rear_right goes silent (no feedback, no status) for SILENCE_S,
    injected through the simulator's control socket: the daemon goes to FAULT naming the board
    and zeroes every wheel; it stays in FAULT when the board talks again (recovery is
    explicit), and clear_faults + arm recover."""
    rig.activate()
    rig.drive(0.1, 0.0, 0.0, 1.0)
    (injected,) = rig.inject(
        fault="silence", wheel=SILENT_WHEEL, frames="all", duration_s=SILENCE_S
    )
    t_silent = time.monotonic()
    state = "ACTIVE"
    while state == "ACTIVE" and time.monotonic() < t_silent + SILENCE_S + 20.0:
        rig.drive(0.1, 0.0, 0.0, 0.5)
        state = rig.health()["state"]
    t_fault = time.monotonic()
    health = rig.wait_state("FAULT", timeout_s=5.0)
    rig.note(f"FAULT {t_fault - t_silent:+.2f} s after the silence began: {health['reason']}")
    assert SILENT_WHEEL in health["reason"], health["reason"]
    rest = rig.wait_rest(t_fault)
    rig.note(f"every wheel at rest {rest.t - t_fault:.2f} s after the fault: {rest.describe()}")
    # After the silence the board is back, and the drive is still in FAULT until cleared.
    wait_for(
        lambda: any(
            f["event"] == "end" and f["wheel"] == SILENT_WHEEL and f["t_s"] >= injected["at_s"]
            for f in rig.sim_faults()
        ),
        SILENCE_S + 60.0,
        what="the end of the silence in the simulator's fault log",
        alive=rig.check_alive,
        poll_s=0.1,
    )
    silent: dict[str, Any] = {}

    def board_back() -> bool:
        health.update(rig.health())
        silent.update(next(b for b in health["boards"] if b["wheel"] == SILENT_WHEEL))
        return silent["status_age_s"] is not None and silent["status_age_s"] < 2.0

    wait_for(
        board_back,
        30.0,
        what=f"fresh status from {SILENT_WHEEL}",
        alive=rig.check_alive,
        detail=lambda: str(silent),
        poll_s=0.1,
    )
    assert health["state"] == "FAULT", health["reason"]
    rig.activate()
    rig.halt()


def test_monitor_decodes_the_live_bus(rig: Rig) -> None:
    """``mecanum-drive monitor --once`` (a fourth process, listening MONITOR_LISTEN_S) prints a
    row per board for WheelFeedback, WheelStatus and WheelCommand, every one with frames and
    clean checks."""
    rig.activate()
    monitor = rig.start_monitor(MONITOR_LISTEN_S)
    status = monitor.wait(timeout=300.0)
    out = monitor.stdout_text()
    rig.note(out)
    assert status == 0, monitor.stderr_text()
    lines = out.splitlines()
    assert lines[0].startswith(f"bus socketcan:{rig.channel}:"), lines[0]
    assert " 0 refused by the codec" in lines[0]
    rows: dict[tuple[str, str], list[str]] = {}
    for line in lines[2:]:
        fields = line[2:].split()  # after the two-character fault mark
        if len(fields) >= 6:
            rows[(fields[0], fields[1])] = fields
    for name in ("WheelFeedback", "WheelStatus", "WheelCommand"):
        for node in ("0", "1", "2", "3"):
            assert (name, node) in rows, f"no {name} row for node {node} in:\n{out}"
            fields = rows[(name, node)]
            assert int(fields[6]) > 0, f"{name} node {node}: no frames"
            assert fields[7] in ("ok", "skip"), f"{name} node {node}: checks {fields[7:]}"


def test_daemon_sigkill_board_watchdogs_stop_the_wheels(rig: Rig) -> None:
    """SIGKILL the daemon while driving: nobody sends commands, zero or DISARM any more; each
    board's own command watchdog (firmware.command_timeout_s) stops its wheel and latches
    COMMAND_TIMEOUT (the truth log shows speeds -> 0 and every board in FAULT).  Runs last: the
    daemon is gone afterwards."""
    rig.activate()
    rig.drive(0.2, 0.0, 0.0, 2.0)
    moving = rig.truth_after(time.monotonic())
    assert moving.max_speed_radps > MOVING_RADPS, f"not moving: {moving.describe()}"
    health = rig.health()
    assert health["state"] == "ACTIVE", health["reason"]
    t_kill = time.monotonic()
    os.kill(rig.daemon.pid, signal.SIGKILL)
    assert rig.daemon.wait(timeout=30.0) == -signal.SIGKILL
    rig.close()

    def sim_alive() -> None:
        if rig.sim.poll() is not None:
            pytest.fail(f"the simulator exited: {rig.sim.stderr_text()[-2000:]}")

    stopped = wait_for(
        lambda: next(
            (
                r
                for r in rig.truth.since(t_kill)
                if r.max_speed_radps < REST_SPEED_RADPS
                and all(
                    w.state == "FAULT" and "COMMAND_TIMEOUT" in w.faults for w in r.wheels.values()
                )
            ),
            None,
        ),
        30.0,
        what="every board at rest in FAULT with COMMAND_TIMEOUT",
        alive=sim_alive,
        detail=rig.truth_detail,
        poll_s=0.1,
    )
    rig.note(
        f"after SIGKILL: every board at rest in FAULT/COMMAND_TIMEOUT "
        f"{stopped.t - t_kill:.2f} s later"
    )
    # The watchdog, not anything else, stopped them: nothing faulted before the kill.
    before = [r for r in rig.truth.records if moving.t <= r.t < t_kill]
    assert all(w.state == "ARMED" for r in before for w in r.wheels.values())
