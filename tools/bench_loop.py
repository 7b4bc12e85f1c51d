#!/usr/bin/env python3
"""Benchmark of the control loop (not a test): timing and CPU per cycle, each loop measured
against the deadlines it asked for.

For each loop rate and feedback period, in the same run, on the same bus, against the same
simulated boards (four WheelCommand frames out and four WheelFeedback frames in per feedback
period):

* **ours**: the drive as the daemon runs it: :func:`mecanum_drive.runtime.drive.wire_drive`
  (the control loop with the odometry feed as its observer, the CAN port's receive thread), the
  daemon's GIL switch interval (``SWITCH_INTERVAL_S``) and the configured real-time options
  (``control.realtime_priority``, ``lock_memory``, ``gc_freeze``; ``--realtime-priority N``
  sets the first), armed and driving a changing twist.
* **naive**: a loop that sleeps one period and sends four WheelCommand frames packed by hand with
  ``struct`` and the CRC (no state machine, no limiter, no kinematics, no odometry), and a
  thread that reads the feedback, as a quick script would.
* **raw** (SocketCAN only): the naive loop's work on a raw ``AF_CAN`` socket with ``struct``, on
  absolute deadlines, draining the socket without blocking each cycle: what the kernel path costs
  without python-can.

The boards run in a child process (``python -m mecanum_drive sim``) by default, so they do not
take this process's CPU or its GIL (real boards are not in the host): on python-can's
``udp_multicast`` interface on loopback, a group of this run's own, or on ``--interface
socketcan --channel vcan0``.  ``--boards thread`` runs them in this process on python-can's
``virtual`` bus, as the benchmark did before (for comparison only).

Measured per loop:

* **lateness** against the loop's own requested deadlines.  Ours: the loop sleeps to absolute
  deadlines ``d += period`` and, when a cycle starts more than a period late, skips the missed
  ones (``runtime/loop.py``); each cycle's start is measured against the deadline it was asked
  for (``DriveLoop.cycle_deadline_s``, read by a cycle observer).  Raw: the same rule.
  Naive: ``time.sleep(period)`` asks for a wake-up one period after the call; its lateness is
  against that, so its drift is not lateness but shows as missed cycles.
* **missed cycles per 10,000**, one count per loop: cycles its schedule skipped (ours and raw:
  the skips of the rule above; for ours the loop's own ``missed_cycles`` counter over the same
  window is printed next to it and must agree); naive: cycles a fixed schedule at the nominal
  rate would have run in the window, less those it ran.
* **CPU per cycle** of all the loop's threads (ours: the control thread and the receive thread,
  each also on its own; naive: its loop and reader threads; raw: its one thread).
* the bus's worst-case load at that configuration (``firmware_proto.busload``).

With ``--baseline-rev [REV]`` a fourth row, **before**, measures ours as it was at ``REV``
(without a value: ``git merge-base HEAD main``, the code this branch started from) in the same
run: ``REV`` is checked out into a temporary ``git worktree``, and a child interpreter with that
tree first on ``sys.path`` runs this script's ``run_ours`` (``--ours-child``) against the same
boards' process, with the same configuration and duration, right before ours; the table and the
JSON give ours / before for CPU per cycle and missed cycles per rate.  ``--repeats N`` runs
before and ours N times each, alternating, so a slow phase of the machine does not fall on one
of them only.

Compare ratios within one run only: the machine is shared and noisy.

Usage::

    python tools/bench_loop.py                               # 100, 500, 1000 Hz, 1 ms feedback
    python tools/bench_loop.py --rates 50,100,250,500,1000 --feedback-ms 10,1 --duration 10
    python tools/bench_loop.py --interface socketcan --channel vcan0   # with the raw socket
    python tools/bench_loop.py --rates 100,1000 --baseline-rev --repeats 2  # before vs ours
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

# The tree whose mecanum_drive is measured: this one, or a baseline's (``--ours-child``).
sys.path.insert(0, os.environ.get("BENCH_LOOP_TREE") or str(Path(__file__).resolve().parent.parent))

from firmware_proto.busload import worst_case_bus_load
from firmware_proto.crc import frame_crc
from mecanum_drive.bus.can_port import CanDriveHardware
from mecanum_drive.command.drive_state import DriveState, Request
from mecanum_drive.config import CanConfig, RobotConfig, load_config
from mecanum_drive.config.loader import default_config_path
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.daemon.app import SWITCH_INTERVAL_S
from mecanum_drive.runtime.drive import wire_drive
from mecanum_drive.sim.robot import SimulatedRobot
from mecanum_drive.sim.runner import SimRunner

REPO_ROOT = Path(__file__).resolve().parent.parent
#: WheelCommand by hand: CRC, counter | mode << 4, int16 speed (0.001 rad/s), little-endian.
COMMAND = struct.Struct("<BBh")
WHEEL_COMMAND_BASE_ID = 0x20  # the DBC's WheelCommand (32) and WheelStatus (48) + node id
WHEEL_STATUS_BASE_ID = 0x30
#: struct can_frame: id (u32), dlc (u8), 3 pad bytes, 8 data bytes.
CAN_FRAME = struct.Struct("=IB3x8s")


def thread_cpu_s(thread: threading.Thread | None) -> float:
    """CPU seconds used so far by a thread (Linux); 0 for none."""
    if thread is None or thread.ident is None:
        return 0.0
    return time.clock_gettime(time.pthread_getcpuclockid(thread.ident))


def schedule_lateness(starts_s: np.ndarray, period_s: float) -> tuple[np.ndarray, int]:
    """Each cycle's start against the deadline the loop asked for, and the cycles it skipped.

    The rule of ``DriveLoop._main``: the first deadline is the first start; after each cycle
    ``d += period``; a start more than a period late skips ``int(late / period)`` deadlines.
    """
    late = np.empty(starts_s.size)
    missed = 0
    deadline = float(starts_s[0]) if starts_s.size else 0.0
    for i, start in enumerate(starts_s.tolist()):
        lateness = start - deadline
        late[i] = lateness
        if lateness > period_s:
            skipped = int(lateness / period_s)
            missed += skipped
            deadline += skipped * period_s
        deadline += period_s
    return late, missed


def stats(lateness_s: np.ndarray, cycles: int, missed: int, cpu_s: float) -> dict[str, Any]:
    """The common figures of one loop's window."""
    p50, p99, p999 = (
        np.percentile(lateness_s, [50, 99, 99.9]) if lateness_s.size else [math.nan] * 3
    )
    return {
        "cycles": cycles,
        "missed": missed,
        "missed_per_10k": missed / max(cycles + missed, 1) * 10_000,
        "lateness_p50_us": float(p50) * 1e6,
        "lateness_p99_us": float(p99) * 1e6,
        "lateness_p999_us": float(p999) * 1e6,
        "lateness_max_us": float(np.max(lateness_s)) * 1e6 if lateness_s.size else math.nan,
        "cpu_per_cycle_us": cpu_s / max(cycles, 1) * 1e6,
    }


def bench_config(
    base: RobotConfig,
    hz: float,
    feedback_s: float,
    interface: str,
    channel: str,
    realtime_priority: int | None,
    strict_supervision: bool = False,
) -> RobotConfig:
    """``base`` at ``hz`` with feedback every ``feedback_s``, on 1 Mbit/s.

    Unless ``strict_supervision``, the feedback supervision lets a stream be late for about
    50 ms (the default, 1.5 periods plus 2 misses, is 3.5 ms at 1 ms feedback, and on a shared
    machine the boards' process is not run that often): this is a benchmark of the cycle's
    cost and timing, not of fault detection, and a FAULT would end the window.
    """
    if not strict_supervision:
        feedback = replace(
            base.supervision.feedback,
            tolerance=0.9,
            miss_budget=max(2, round(0.05 / feedback_s)),
            max_counter_delta=14,
            max_window_errors=8,
        )
        base = base.replace(supervision=replace(base.supervision, feedback=feedback))
    return base.replace(
        can=CanConfig(interface, channel, 1_000_000),
        control=replace(base.control, loop_hz=hz, realtime_priority=realtime_priority or None),
        firmware=replace(base.firmware, feedback_period_s=feedback_s),
    )


def config_file(cfg: RobotConfig, folder: Path) -> Path:
    """The default config file with this run's rates, for the boards' process."""
    data = yaml.safe_load(default_config_path().read_text(encoding="utf-8"))
    # The boards do not use the host's rate, and config/rules.py refuses a worst-case bus load
    # over 80 % (1 kHz with 1 ms feedback is 92.7 % at 1 Mbit/s): the file the boards' process
    # reads keeps the lowest rate; the host's configuration (built in this process) has the
    # benchmark's, and the table prints the load.
    data["control"]["loop_hz"] = 50.0
    data["firmware"]["feedback_period_s"] = cfg.firmware.feedback_period_s
    data["can"].update(interface=cfg.can.interface, channel=cfg.can.channel, bitrate=1_000_000)
    path = folder / f"bench-{int(cfg.control.loop_hz)}-{cfg.firmware.feedback_period_s}.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


class Boards:
    """The simulated boards, in a child process (default) or a thread of this one."""

    def __init__(self, cfg: RobotConfig, mode: str, folder: Path) -> None:
        self.mode = mode
        self.proc: subprocess.Popen[bytes] | None = None
        self.runner: SimRunner | None = None
        if mode == "thread":
            self.runner = SimRunner.open(
                SimulatedRobot(cfg),
                interface=cfg.can.interface,
                channel=cfg.can.channel,
                receive_own_messages=False,
            )
            self.runner.start()
            return
        self.log = (folder / "sim.log").open("ab")
        self.proc = subprocess.Popen(
            [
                *(sys.executable, "-m", "mecanum_drive", "--log-level", "warning", "sim"),
                *("--config", str(config_file(cfg, folder))),
            ],
            stdout=self.log,
            stderr=self.log,
            cwd=REPO_ROOT,
        )
        self._wait_for_status(cfg, folder)

    def _wait_for_status(self, cfg: RobotConfig, folder: Path, timeout_s: float = 20.0) -> None:
        """Until each of the four boards has sent a WheelStatus (the process imports and opens
        its bus first: seconds on a loaded machine)."""
        import can

        status_ids = {WHEEL_STATUS_BASE_ID + cfg.wheels[w].node_id for w in WHEEL_ORDER}
        bus = can.Bus(interface=cfg.can.interface, channel=cfg.can.channel)
        try:
            end = time.monotonic() + timeout_s
            while status_ids and time.monotonic() < end:
                if self.proc is not None and self.proc.poll() is not None:
                    raise SystemExit(f"the boards' process exited: see {folder / 'sim.log'}")
                msg = bus.recv(timeout=0.1)
                if msg is not None:
                    status_ids.discard(msg.arbitration_id)
        finally:
            bus.shutdown()
        if status_ids:
            raise SystemExit(f"no WheelStatus from {sorted(status_ids)} in {timeout_s:.0f} s")

    def stop(self) -> None:
        if self.runner is not None:
            self.runner.stop()
        if self.proc is not None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
            self.log.close()


def run_ours(cfg: RobotConfig, duration_s: float) -> dict[str, Any]:
    """The drive as the daemon wires it, armed, driving a changing twist."""
    starts: list[float] = []
    deadlines: list[float] = []

    def observer(now_s: float, *_: object) -> None:
        starts.append(now_s)
        deadlines.append(loop.cycle_deadline_s)

    old_interval = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    hw = CanDriveHardware.open(cfg)
    drive = wire_drive(cfg, hw, realtime=True, observers=(observer,))
    loop = drive.loop
    try:
        drive.start()
        # The boards latch COMMAND_TIMEOUT once a previous measurement's drive stopped sending
        # (before, a repeat): cleared first, as an operator would, then armed.
        deadline = time.monotonic() + 6.0
        while loop.state is not DriveState.ACTIVE and time.monotonic() < deadline:
            loop.request(Request.CLEAR_FAULTS)
            time.sleep(0.3)  # until the boards' next WheelStatus shows it cleared
            loop.request(Request.ARM)
            tried = time.monotonic() + 1.0
            while loop.state is not DriveState.ACTIVE and time.monotonic() < tried:
                time.sleep(0.01)
        if loop.state is not DriveState.ACTIVE:
            return {"error": f"drive did not arm: {loop.health().reason}"}
        threads = (loop._thread, hw._thread)  # the benchmark needs the threads' CPU clocks
        time.sleep(0.5)  # past the arming transient
        health0 = loop.health()
        n0 = len(starts)
        cpu0_each = [thread_cpu_s(t) for t in threads]
        cpu0 = sum(cpu0_each)
        end = time.monotonic() + duration_s
        k = 0
        while time.monotonic() < end:
            k += 1
            loop.set_twist(
                Twist(0.3 * math.sin(k / 20), 0.2 * math.cos(k / 30), 0.5 * math.sin(k / 40))
            )
            time.sleep(0.05)  # a client at 20 Hz, as the jog tool and the ROS 2 node send
        cpu1_each = [thread_cpu_s(t) for t in threads]
        cpu1 = sum(cpu1_each)
        n1 = len(starts)
        health = loop.health()
    finally:
        drive.stop()
        sys.setswitchinterval(old_interval)
    times = np.array(starts[n0:n1])
    period = 1.0 / cfg.control.loop_hz
    # Against the deadline each cycle asked for (the loop's own, not a grid the benchmark
    # fits); the skips by the loop's rule, which its own counter must match.
    lateness = times - np.array(deadlines[n0:n1])
    missed = int(np.sum(np.where(lateness > period, np.floor(lateness / period), 0.0)))
    out = stats(lateness, times.size, missed, cpu1 - cpu0)
    out["achieved_hz"] = (times.size - 1) / (times[-1] - times[0])
    # The split: the control thread (cycle, odometry) and the receive thread.
    for key, c0, c1 in zip(
        ("cpu_loop_thread_us", "cpu_receive_thread_us"), cpu0_each, cpu1_each, strict=True
    ):
        out[key] = (c1 - c0) / max(times.size, 1) * 1e6
    out["missed_loop_counter"] = health.loop.missed_cycles - health0.loop.missed_cycles
    out["frames_received"] = health.link.frames_received - health0.link.frames_received
    out["state"] = health.state.value
    return out


def command_frame(node: int, counter: int) -> tuple[int, bytes]:
    frame_id = WHEEL_COMMAND_BASE_ID + node
    body = COMMAND.pack(0, counter, 0)
    return frame_id, bytes([frame_crc(frame_id, body)]) + body[1:]


def run_naive(cfg: RobotConfig, duration_s: float) -> dict[str, Any]:
    """sleep(period), four hand-packed sends; a reader thread."""
    import can

    bus = can.Bus(interface=cfg.can.interface, channel=cfg.can.channel, receive_own_messages=False)
    period = 1.0 / cfg.control.loop_hz
    asked: list[float] = []  # the wake-up each sleep asked for
    woke: list[float] = []
    stop = threading.Event()

    def naive() -> None:
        counter = 0
        while not stop.is_set():
            asked.append(time.monotonic() + period)
            time.sleep(period)
            woke.append(time.monotonic())
            for node in range(4):
                frame_id, data = command_frame(node, counter)
                bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
            counter = (counter + 1) & 0xF

    def drain() -> None:  # receive the feedback too, as any host must
        while not stop.is_set():
            bus.recv(timeout=0.01)

    worker = threading.Thread(target=naive, daemon=True)
    reader = threading.Thread(target=drain, daemon=True)
    worker.start()
    reader.start()
    time.sleep(0.5)
    cpu0 = thread_cpu_s(worker) + thread_cpu_s(reader)
    n0 = len(woke)
    time.sleep(duration_s)
    cpu1 = thread_cpu_s(worker) + thread_cpu_s(reader)
    n1 = len(woke)
    stop.set()
    worker.join()
    reader.join()
    bus.shutdown()
    times = np.array(woke[n0:n1])
    lateness = times - np.array(asked[n0:n1])
    nominal = (times[-1] - times[0]) / period + 1
    missed = max(0, round(nominal) - times.size)
    out = stats(lateness, times.size, missed, cpu1 - cpu0)
    out["achieved_hz"] = (times.size - 1) / (times[-1] - times[0])
    return out


def run_raw(cfg: RobotConfig, duration_s: float) -> dict[str, Any]:
    """A raw AF_CAN socket: absolute deadlines, struct sends, a non-blocking drain per cycle."""
    period = 1.0 / cfg.control.loop_hz
    sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    sock.bind((cfg.can.channel,))
    sock.setblocking(False)
    frames = []
    for counter in range(16):
        for node in range(4):
            frame_id, data = command_frame(node, counter)
            frames.append(CAN_FRAME.pack(frame_id, len(data), data))
    starts: list[float] = []
    received = 0
    stop = threading.Event()

    def work() -> None:
        nonlocal received
        deadline = time.monotonic()
        counter = 0
        while not stop.is_set():
            now = time.monotonic()
            if now < deadline:
                time.sleep(deadline - now)
                now = time.monotonic()
            starts.append(now)
            late = now - deadline
            if late > period:
                deadline += int(late / period) * period
            while True:
                try:
                    sock.recv(16)
                except BlockingIOError:
                    break
                received += 1
            for node in range(4):
                sock.send(frames[counter * 4 + node])
            counter = (counter + 1) & 0xF
            deadline += period

    worker = threading.Thread(target=work, daemon=True)
    worker.start()
    time.sleep(0.5)
    cpu0 = thread_cpu_s(worker)
    n0 = len(starts)
    time.sleep(duration_s)
    cpu1 = thread_cpu_s(worker)
    n1 = len(starts)
    stop.set()
    worker.join()
    sock.close()
    times = np.array(starts[n0:n1])
    lateness, missed = schedule_lateness(times, period)
    out = stats(lateness, times.size, missed, cpu1 - cpu0)
    out["achieved_hz"] = (times.size - 1) / (times[-1] - times[0])
    out["frames_received"] = received
    return out


def resolve_rev(rev: str) -> str:
    """The commit of ``rev`` (``merge-base``: of HEAD and main)."""
    if rev == "merge-base":
        cmd = ["git", "merge-base", "HEAD", "main"]
    else:
        cmd = ["git", "rev-parse", "--verify", f"{rev}^{{commit}}"]
    done = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"--baseline-rev {rev}: {done.stderr.strip()}")
    return done.stdout.strip()


@contextlib.contextmanager
def baseline_tree(commit: str, folder: Path) -> Iterator[Path]:
    """``commit`` checked out in a temporary ``git worktree`` (removed afterwards)."""
    path = folder / f"baseline-{commit[:12]}"
    subprocess.run(
        ["git", "worktree", "add", "--detach", "--quiet", str(path), commit],
        cwd=REPO_ROOT,
        check=True,
    )
    try:
        yield path
    finally:
        subprocess.run(
            ["git", "worktree", "remove", "--force", str(path)], cwd=REPO_ROOT, check=False
        )


def run_before(tree: Path, child_args: list[str], duration_s: float) -> dict[str, Any]:
    """``run_ours`` of the baseline ``tree``, in a child interpreter with it first on the path."""
    env = dict(os.environ, BENCH_LOOP_TREE=str(tree))
    done = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--ours-child", *child_args],
        env=env,
        cwd=tree,
        capture_output=True,
        text=True,
        timeout=duration_s + 120.0,
        check=False,
    )
    lines = done.stdout.strip().splitlines()
    if done.returncode != 0 or not lines:
        return {"error": f"baseline child failed ({done.returncode}): {done.stderr[-400:]}"}
    result: dict[str, Any] = json.loads(lines[-1])
    return result


def child_main(args: argparse.Namespace, cfg: RobotConfig) -> int:
    """``--ours-child``: one ``run_ours`` measurement, as JSON on stdout's last line."""
    import mecanum_drive

    out = run_ours(cfg, args.duration)
    out["tree"] = str(Path(mecanum_drive.__file__).resolve().parent.parent)
    print(json.dumps(out))
    return 0


def mean_of(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The repeats of one loop: each figure's mean (the repeats are in the JSON as well)."""
    good = [r for r in results if "error" not in r]
    if not good:
        return results[0]
    out: dict[str, Any] = {}
    for key, value in good[0].items():
        if isinstance(value, int | float) and not isinstance(value, bool):
            out[key] = float(np.mean([r[key] for r in good]))
        else:
            out[key] = value
    # A repeat that left ACTIVE (or failed) shows in the row, not only in the JSON.
    bad = [r.get("state") or "error" for r in results if r.get("state") != "ACTIVE"]
    if bad:
        out["state"] = bad[0]
    out["repeats"] = results
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="seconds per measurement")
    parser.add_argument("--rates", default="100,500,1000", help="loop rates in Hz")
    parser.add_argument(
        "--feedback-ms", default="1", help="the boards' feedback periods in ms, e.g. 10,1"
    )
    parser.add_argument(
        "--boards",
        choices=("process", "thread"),
        default="process",
        help="the simulated boards in a child process (default) or a thread of this one",
    )
    parser.add_argument(
        "--interface",
        default=None,
        help="python-can interface (default: udp_multicast for --boards process, virtual for "
        "thread; socketcan for a vcan, which adds the raw AF_CAN loop)",
    )
    parser.add_argument("--channel", default=None, help="python-can channel (default: own one)")
    parser.add_argument(
        "--realtime-priority",
        type=int,
        default=0,
        help="control.realtime_priority for ours (0: the config's, none by default)",
    )
    parser.add_argument(
        "--strict-supervision",
        action="store_true",
        help="keep the config's feedback supervision (a stream late after 1.5 periods plus 2 "
        "misses) instead of the benchmark's 50 ms",
    )
    parser.add_argument(
        "--baseline-rev",
        nargs="?",
        const="merge-base",
        default=None,
        metavar="REV",
        help="also measure ours at REV, same run (no value: git merge-base HEAD main)",
    )
    parser.add_argument(
        "--repeats", type=int, default=1, help="before and ours this many times, alternating"
    )
    parser.add_argument("--ours-child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--json", type=Path, default=Path("out/bench_loop.json"))
    args = parser.parse_args(argv)
    interface = args.interface or ("udp_multicast" if args.boards == "process" else "virtual")
    if args.boards == "thread" and interface != "virtual":
        parser.error("--boards thread runs on python-can's virtual bus only")
    if args.boards == "process" and interface == "virtual":
        parser.error("python-can's virtual bus does not reach another process")
    if interface == "udp_multicast":
        default_channel = f"239.74.{os.getpid() % 200 + 10}.{os.getppid() % 200 + 10}"
    else:
        default_channel = f"bench-loop-{os.getpid()}"
    channel = args.channel or default_channel
    base = load_config()
    priority = args.realtime_priority or base.control.realtime_priority
    if args.ours_child:
        cfg = bench_config(
            base,
            float(args.rates),
            float(args.feedback_ms) / 1000.0,
            interface,
            channel,
            priority,
            strict_supervision=args.strict_supervision,
        )
        return child_main(args, cfg)
    baseline: str | None = resolve_rev(args.baseline_rev) if args.baseline_rev else None
    results: dict[str, Any] = {
        "interface": interface,
        "channel": channel,
        "boards": args.boards,
        "duration_s": args.duration,
        "switch_interval_s": SWITCH_INTERVAL_S,
        "realtime_priority": priority,
        "strict_supervision": args.strict_supervision,
        "baseline_rev": baseline,
        "head_rev": resolve_rev("HEAD"),
        "repeats": args.repeats,
        "runs": [],
    }
    # Ours (and before) first: each arms the boards and disarms them when it stops; the naive
    # loops' HOLD frames after them change nothing on a disarmed board (before them, their
    # counter sequence would meet ours on the same ids).
    rows: list[tuple[float, float, float, str, dict[str, Any]]] = []
    folder = Path(tempfile.mkdtemp(prefix="bench-loop-"))
    with contextlib.ExitStack() as stack:
        tree = stack.enter_context(baseline_tree(baseline, folder)) if baseline else None
        measure(args, base, interface, channel, priority, tree, results, rows, folder)
    print_table(args, interface, channel, baseline, results, rows)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.json}")
    return 0


def measure(
    args: argparse.Namespace,
    base: RobotConfig,
    interface: str,
    channel: str,
    priority: int | None,
    tree: Path | None,
    results: dict[str, Any],
    rows: list[tuple[float, float, float, str, dict[str, Any]]],
    folder: Path,
) -> None:
    """Every rate and feedback period: the boards' process, then each loop on it."""
    loops = ("ours", "naive", "raw") if interface == "socketcan" else ("ours", "naive")
    runners = {"ours": run_ours, "naive": run_naive, "raw": run_raw}
    for feedback_ms in (float(f) for f in args.feedback_ms.split(",")):
        for hz in (float(r) for r in args.rates.split(",")):
            cfg = bench_config(
                base,
                hz,
                feedback_ms / 1000.0,
                interface,
                channel,
                priority,
                strict_supervision=args.strict_supervision,
            )
            load = worst_case_bus_load(
                1_000_000, hz, 1000.0 / feedback_ms, 1.0 / cfg.firmware.status_period_s
            )
            boards = Boards(cfg, args.boards, folder)
            try:
                run: dict[str, Any] = {
                    "loop_hz": hz,
                    "feedback_ms": feedback_ms,
                    "bus_load_percent": load.percent,
                }
                child_args = [
                    *("--rates", f"{hz:g}", "--feedback-ms", f"{feedback_ms:g}"),
                    *("--duration", f"{args.duration:g}", "--interface", interface),
                    *("--channel", channel, "--realtime-priority", str(priority or 0)),
                    *(("--strict-supervision",) if args.strict_supervision else ()),
                ]
                before: list[dict[str, Any]] = []
                ours: list[dict[str, Any]] = []
                for _ in range(args.repeats):
                    if tree is not None:
                        before.append(run_before(tree, child_args, args.duration))
                    ours.append(run_ours(cfg, args.duration))
                if tree is not None:
                    run["before"] = mean_of(before)
                    rows.append((hz, feedback_ms, load.percent, "before", run["before"]))
                run["ours"] = mean_of(ours)
                rows.append((hz, feedback_ms, load.percent, "ours", run["ours"]))
                if tree is not None:
                    run["ours_over_before"] = ratios(run["ours"], run["before"])
                for name in loops[1:]:
                    run[name] = runners[name](cfg, args.duration)
                    rows.append((hz, feedback_ms, load.percent, name, run[name]))
            finally:
                boards.stop()
            results["runs"].append(run)
            print(f"... {hz:g} Hz, feedback {feedback_ms:g} ms done", file=sys.stderr)


def ratios(ours: dict[str, Any], before: dict[str, Any]) -> dict[str, float]:
    """Ours / before for CPU per cycle (all threads, the loop thread), missed cycles and
    lateness p99 (nan where undefined)."""
    out: dict[str, float] = {}
    for key in ("cpu_per_cycle_us", "cpu_loop_thread_us", "missed_per_10k", "lateness_p99_us"):
        a, b = ours.get(key), before.get(key)
        out[key] = a / b if isinstance(a, float) and isinstance(b, float) and b > 0 else math.nan
    return out


def print_table(
    args: argparse.Namespace,
    interface: str,
    channel: str,
    baseline: str | None,
    results: dict[str, Any],
    rows: list[tuple[float, float, float, str, dict[str, Any]]],
) -> None:
    """The table of every loop's figures, then ours / before per rate."""
    header = (
        f"{'Hz':>5} {'fb ms':>5} {'bus %':>5} {'loop':<6} {'rate Hz':>8} {'late p50':>9} "
        f"{'p99':>8} {'p99.9':>8} {'max':>9} {'miss/10k':>9} {'CPU/cyc':>8}"
    )
    print(header)
    print("-" * len(header))
    for hz, fb, busp, name, r in rows:
        if "error" in r:
            print(f"{hz:5.0f} {fb:5g} {busp:5.1f} {name:<6} {r['error']}")
            continue
        if r.get("state", "ACTIVE") != "ACTIVE":
            print(f"{hz:5.0f} {fb:5g} {busp:5.1f} {name:<6} left ACTIVE: {r['state']}")
        check = (
            f"  (loop's counter {r['missed_loop_counter']:g}; loop thread "
            f"{r['cpu_loop_thread_us']:.0f}u, receive thread {r['cpu_receive_thread_us']:.0f}u)"
            if name in ("ours", "before")
            else ""
        )
        print(
            f"{hz:5.0f} {fb:5g} {busp:5.1f} {name:<6} {r['achieved_hz']:8.1f} "
            f"{r['lateness_p50_us']:8.0f}u {r['lateness_p99_us']:7.0f}u "
            f"{r['lateness_p999_us']:7.0f}u {r['lateness_max_us']:8.0f}u "
            f"{r['missed_per_10k']:9.1f} {r['cpu_per_cycle_us']:7.0f}u{check}"
        )
    if baseline is not None:
        print(
            f"ours / before ({results['head_rev'][:12]} / {baseline[:12]}, mean of {args.repeats}):"
        )
        for run in results["runs"]:
            q = run.get("ours_over_before", {})
            print(
                f"  {run['loop_hz']:5.0f} Hz, fb {run['feedback_ms']:g} ms: "
                f"CPU/cycle {q.get('cpu_per_cycle_us', math.nan):.2f} "
                f"(loop thread {q.get('cpu_loop_thread_us', math.nan):.2f}), "
                f"missed {q.get('missed_per_10k', math.nan):.2f}, "
                f"lateness p99 {q.get('lateness_p99_us', math.nan):.2f}"
            )
    print(
        f"(boards: {args.boards}, bus: {interface} {channel}; lateness against each loop's own "
        "requested deadlines; CPU per cycle: all the loop's threads; bus: worst-case load at "
        "1 Mbit/s)"
    )


if __name__ == "__main__":
    sys.exit(main())
