#!/usr/bin/env python3
"""Benchmark of the control loop (not a test): timing and CPU per cycle at 100, 500, 1000 Hz.

For each rate, in the same run and against the same simulated firmware on python-can's virtual
bus (four WheelCommand frames out and four WheelFeedback frames in per cycle):

* **ours**: :class:`mecanum_drive.runtime.loop.DriveLoop` (absolute deadlines, the full cycle:
  board views, state machine, watchdog, limiter, inverse kinematics, desaturation, codec, send),
  armed and driving a changing twist; receiving on its own thread.
* **naive**: a loop that sleeps one period and sends four zero-speed WheelCommand frames packed
  by hand with ``struct`` (plus the CRC, so the boards accept them; no state machine, no
  limiter, no kinematics), as a quick script would.

Reported: achieved rate, wake-up lateness against the ideal schedule (p50/p99/p99.9/max), missed
cycles per 10,000 (cycles the ideal schedule had that the loop did not run), and CPU time per
cycle (the loop thread, plus for ours the receive thread).  Compare ratios within one run only:
the machine is shared and noisy.

Usage: ``python tools/bench_loop.py [--duration S] [--rates 100,500,1000] [--json FILE]``
(with ``--interface socketcan --channel vcan0`` it runs on a real vcan instead).
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from firmware_proto.crc import frame_crc
from mecanum_drive.bus.can_port import CanDriveHardware
from mecanum_drive.command.drive_state import DriveState, Request
from mecanum_drive.config import CanConfig, RobotConfig, load_config
from mecanum_drive.core.se2 import Twist
from mecanum_drive.runtime.loop import DriveLoop
from mecanum_drive.sim.robot import SimulatedRobot
from mecanum_drive.sim.runner import SimRunner


def thread_cpu_s(thread: threading.Thread) -> float:
    """CPU seconds used so far by another thread (Linux)."""
    ident = thread.ident
    if ident is None:
        return math.nan
    return time.clock_gettime(time.pthread_getcpuclockid(ident))


def rate_config(base: RobotConfig, hz: float, channel: str, interface: str) -> RobotConfig:
    period = 1.0 / hz
    return base.replace(
        can=CanConfig(interface, channel, 1_000_000),
        control=replace(base.control, loop_hz=hz, gc_freeze=True),
        firmware=replace(base.firmware, feedback_period_s=max(period, 0.001)),
        health=replace(base.health, feedback_timeout_s=max(0.1, 10 * period)),
    )


def stats(lateness_s: np.ndarray, cycles: int, expected: float, cpu_s: float) -> dict[str, Any]:
    p50, p99, p999 = (
        np.percentile(lateness_s, [50, 99, 99.9]) if lateness_s.size else [math.nan] * 3
    )
    return {
        "cycles": cycles,
        "missed_per_10k": max(0.0, (expected - cycles) / expected * 10_000),
        "lateness_p50_us": float(p50) * 1e6,
        "lateness_p99_us": float(p99) * 1e6,
        "lateness_p999_us": float(p999) * 1e6,
        "lateness_max_us": float(np.max(lateness_s)) * 1e6 if lateness_s.size else math.nan,
        "cpu_per_cycle_us": cpu_s / max(cycles, 1) * 1e6,
    }


def run_ours(cfg: RobotConfig, duration_s: float) -> dict[str, Any]:
    hw = CanDriveHardware.open(cfg)
    wake: list[float] = []
    clock = time.monotonic

    def observer(now_s: float, *_: object) -> None:
        wake.append(now_s)

    loop = DriveLoop(cfg, hw, observers=(observer,), realtime=True)
    loop.start()
    loop.request(Request.ARM)
    deadline = clock() + 2.0
    while loop.state is not DriveState.ACTIVE and clock() < deadline:
        time.sleep(0.01)
    if loop.state is not DriveState.ACTIVE:
        loop.stop()
        raise SystemExit(f"drive did not arm: {loop.health().reason}")
    loop_thread = loop._thread  # the benchmark needs the threads' CPU clocks
    rx_thread = hw._thread
    assert loop_thread is not None
    start = clock()
    wake.clear()
    cpu0 = thread_cpu_s(loop_thread) + thread_cpu_s(rx_thread)
    health0 = loop.health()
    k = 0
    while clock() - start < duration_s:
        k += 1
        loop.set_twist(
            Twist(0.3 * math.sin(k / 20), 0.2 * math.cos(k / 30), 0.5 * math.sin(k / 40))
        )
        time.sleep(0.05)
    cpu1 = thread_cpu_s(loop_thread) + thread_cpu_s(rx_thread)
    health = loop.health()
    loop.stop()
    period = 1.0 / cfg.control.loop_hz
    times = np.array(wake)
    # Lateness against the loop's own ideal grid, anchored at its first cycle of the window.
    grid = times[0] + period * np.round((times - times[0]) / period)
    lateness = np.maximum(times - grid, 0.0)
    cycles = health.loop.cycles - health0.loop.cycles
    expected = (times[-1] - times[0]) / period + 1
    out = stats(lateness, cycles, expected, cpu1 - cpu0)
    out["achieved_hz"] = (times.size - 1) / (times[-1] - times[0])
    out["missed_counter"] = health.loop.missed_cycles - health0.loop.missed_cycles
    out["loop_thread_cpu_p50_us"] = health.loop.cpu_p50_s * 1e6
    out["frames_received"] = health.link.frames_received - health0.link.frames_received
    out["state"] = health.state.value
    return out


def run_naive(cfg: RobotConfig, duration_s: float) -> dict[str, Any]:
    import can

    bus = can.Bus(interface=cfg.can.interface, channel=cfg.can.channel, receive_own_messages=False)
    period = 1.0 / cfg.control.loop_hz
    # WheelCommand by hand: CRC, counter | mode << 4, int16 speed (0.001 rad/s), little-endian.
    pack = struct.Struct("<BBh").pack
    wake: list[float] = []
    stop = threading.Event()

    def naive() -> None:
        counter = 0
        while not stop.is_set():
            time.sleep(period)
            wake.append(time.monotonic())
            for node in range(4):
                frame_id = 0x20 + node
                body = pack(0, counter, 0)
                data = bytes([frame_crc(frame_id, body)]) + body[1:]
                bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
            counter = (counter + 1) & 0xF

    def drain() -> None:  # receive the feedback too, as any host must
        while not stop.is_set():
            bus.recv(timeout=0.01)

    worker = threading.Thread(target=naive, daemon=True)
    reader = threading.Thread(target=drain, daemon=True)
    worker.start()
    reader.start()
    time.sleep(0.2)
    cpu0 = thread_cpu_s(worker) + thread_cpu_s(reader)
    n0 = len(wake)
    time.sleep(duration_s)
    cpu1 = thread_cpu_s(worker) + thread_cpu_s(reader)
    n1 = len(wake)
    stop.set()
    worker.join()
    reader.join()
    bus.shutdown()
    times = np.array(wake[n0:n1])
    ideal = times[0] + period * np.arange(times.size)
    lateness = np.maximum(times - ideal, 0.0)  # against the schedule it was asked to keep
    expected = (times[-1] - times[0]) / period + 1
    out = stats(lateness, times.size, expected, cpu1 - cpu0)
    out["achieved_hz"] = (times.size - 1) / (times[-1] - times[0])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="seconds per measurement")
    parser.add_argument("--rates", default="100,500,1000", help="loop rates in Hz")
    parser.add_argument("--interface", default="virtual")
    parser.add_argument("--channel", default="bench-loop")
    parser.add_argument("--json", type=Path, default=Path("out/bench_loop.json"))
    args = parser.parse_args(argv)
    base = load_config()
    results: dict[str, Any] = {
        "interface": args.interface,
        "duration_s": args.duration,
        "rates": {},
    }
    rows = []
    for hz in (float(r) for r in args.rates.split(",")):
        channel = f"{args.channel}-{int(hz)}" if args.interface == "virtual" else args.channel
        cfg = rate_config(base, hz, channel, args.interface)
        sim = SimRunner.open(
            SimulatedRobot(cfg),
            interface=args.interface,
            channel=channel,
            receive_own_messages=False,
        )
        sim.start()
        try:
            naive = run_naive(cfg, args.duration)
            ours = run_ours(cfg, args.duration)
        finally:
            sim.stop()
        results["rates"][str(int(hz))] = {"ours": ours, "naive": naive}
        for name, r in (("ours", ours), ("naive", naive)):
            rows.append((int(hz), name, r))
        print(f"... {int(hz)} Hz done", file=sys.stderr)
    header = (
        f"{'Hz':>5} {'loop':<6} {'rate Hz':>8} {'late p50':>9} {'p99':>8} {'p99.9':>8} "
        f"{'max':>8} {'miss/10k':>9} {'CPU/cyc':>8}"
    )
    print(header)
    print("-" * len(header))
    for hz, name, r in rows:
        print(
            f"{hz:>5} {name:<6} {r['achieved_hz']:8.1f} {r['lateness_p50_us']:8.0f}u "
            f"{r['lateness_p99_us']:7.0f}u {r['lateness_p999_us']:7.0f}u "
            f"{r['lateness_max_us']:7.0f}u {r['missed_per_10k']:9.1f} "
            f"{r['cpu_per_cycle_us']:7.0f}u"
        )
    print("(lateness against the ideal schedule; CPU per cycle: loop thread + receive thread)")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=2))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
