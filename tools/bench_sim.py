#!/usr/bin/env python3
"""Simulator timing benchmark: four boards at 1 kHz feedback on one core, over the virtual bus.

Not a test: it prints a table and writes JSON (``--json FILE``, default ``out/bench_sim.json``).
The whole process (simulator thread and receiver thread) is pinned to one CPU.  Two runs, same
robot, same bus, same receiver, measured one after the other:

* ``runner``: :class:`mecanum_drive.sim.runner.SimRunner`, absolute deadlines on a 1 kHz grid,
  woken early for a frame due sooner.
* ``naive``: the baseline, a loop that steps the robot, sends, then sleeps one period
  (``time.sleep(0.001)``); it drifts by its own run time and the sleep's lateness.

A receiver on a second virtual-bus handle counts every feedback frame per board.  Per board:
achieved rate (frames over the span between the first and last), and the inter-frame interval
of the send timestamps (python-can's virtual bus stamps each frame when it is sent) at p50, p99
and max, plus the receiver-side max (what a host thread on the same core sees).  Also the CPU
time of the process per second of run.

Usage: ``.venv/bin/python tools/bench_sim.py [--duration S] [--cpu N] [--jitter-s S]
[--config FILE] [--json FILE]``
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import can
import numpy as np

from mecanum_drive.config import RobotConfig, load_config
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.sim.robot import SimulatedRobot
from mecanum_drive.sim.runner import SimRunner

REPO = Path(__file__).resolve().parent.parent
FEEDBACK_PERIOD_S = 0.001


class Receiver:
    """Counts feedback frames per arbitration id: send timestamp and receive time of each."""

    def __init__(self, bus: can.BusABC, ids: set[int]) -> None:
        self.bus = bus
        self.ids = ids
        self.sent: dict[int, list[float]] = {i: [] for i in ids}
        self.received: dict[int, list[float]] = {i: [] for i in ids}
        self.other = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-receiver", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def _run(self) -> None:
        monotonic = time.monotonic
        while not self._stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is None:
                continue
            if msg.arbitration_id in self.ids:
                self.sent[msg.arbitration_id].append(msg.timestamp)
                self.received[msg.arbitration_id].append(monotonic())
            else:
                self.other += 1


def naive_loop(robot: SimulatedRobot, bus: can.BusABC, stop: threading.Event) -> None:
    """The baseline: step, send, sleep one period (what a first attempt looks like)."""
    robot.start(time.monotonic())
    while not stop.is_set():
        while (msg := bus.recv(0.0)) is not None:
            robot.receive(time.monotonic(), msg.arbitration_id, bytes(msg.data))
        for arbitration_id, data in robot.step(time.monotonic(), coalesce=True):
            bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))
        time.sleep(FEEDBACK_PERIOD_S)


def interval_stats(times: list[float]) -> dict[str, float]:
    if len(times) < 3:
        return {"frames": float(len(times))}
    t = np.asarray(times)
    dt = np.diff(t) * 1e3
    return {
        "frames": float(len(times)),
        "rate_hz": (len(times) - 1) / float(t[-1] - t[0]),
        "p50_ms": float(np.percentile(dt, 50)),
        "p99_ms": float(np.percentile(dt, 99)),
        "max_ms": float(dt.max()),
        "min_ms": float(dt.min()),
    }


def run_once(cfg: RobotConfig, mode: str, duration_s: float) -> dict[str, Any]:
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    ids = {0x40 + c.node_id for _, c in cfg.wheels.items()}
    robot = SimulatedRobot(cfg)
    with (
        can.Bus(interface="virtual", channel=channel) as host,
        can.Bus(interface="virtual", channel=channel) as sim_bus,
    ):
        receiver = Receiver(host, ids)
        receiver.start()
        cpu0, wall0 = time.process_time(), time.monotonic()
        runner_stats: dict[str, Any] = {}
        if mode == "runner":
            with SimRunner(robot, sim_bus) as runner:
                time.sleep(duration_s)
                stats = runner.stats
            runner_stats = dataclasses.asdict(stats)
        else:
            stop = threading.Event()
            thread = threading.Thread(target=naive_loop, args=(robot, sim_bus, stop), daemon=True)
            thread.start()
            time.sleep(duration_s)
            stop.set()
            thread.join(2.0)
        cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
        time.sleep(0.05)
        receiver.stop()
    boards = {}
    for wheel, wcfg in cfg.wheels.items():
        fid = 0x40 + wcfg.node_id
        row = interval_stats(receiver.sent[fid])
        received = interval_stats(receiver.received[fid])
        row["recv_max_ms"] = received.get("max_ms", float("nan"))
        boards[wheel.value] = row
    return {"boards": boards, "cpu_fraction": cpu, "runner": runner_stats}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--duration", type=float, default=5.0, help="seconds per run (5)")
    parser.add_argument(
        "--cpu", type=int, default=None, help="CPU to pin to (default: the last allowed one)"
    )
    parser.add_argument(
        "--jitter-s",
        type=float,
        default=0.0,
        help="sim.feedback_jitter_s for both runs (default 0: measure the runner itself)",
    )
    parser.add_argument("--config", type=Path, default=REPO / "config" / "robot.yaml")
    parser.add_argument("--json", type=Path, default=REPO / "out" / "bench_sim.json")
    args = parser.parse_args(argv)

    allowed = sorted(os.sched_getaffinity(0))
    cpu = allowed[-1] if args.cpu is None else args.cpu
    os.sched_setaffinity(0, {cpu})  # threads started from here on inherit it

    base = load_config(args.config)
    cfg = base.replace(
        firmware=dataclasses.replace(base.firmware, feedback_period_s=FEEDBACK_PERIOD_S),
        sim=dataclasses.replace(base.sim, feedback_jitter_s=args.jitter_s),
    )
    results = {mode: run_once(cfg, mode, args.duration) for mode in ("runner", "naive")}

    header = (
        f"{'mode':<8} {'board':<12} {'frames':>7} {'rate_hz':>9} {'p50_ms':>7} {'p99_ms':>7} "
        f"{'max_ms':>7} {'recv_max':>8}"
    )
    print(
        f"four boards, feedback every {FEEDBACK_PERIOD_S * 1e3:g} ms, {args.duration:g} s per "
        f"run, pinned to CPU {cpu} of {os.cpu_count()}, jitter {args.jitter_s * 1e3:g} ms"
    )
    print(header)
    print("-" * len(header))
    for mode, result in results.items():
        for wheel in WHEEL_ORDER:
            r = result["boards"][wheel.value]
            print(
                f"{mode:<8} {wheel.value:<12} {int(r['frames']):>7} {r.get('rate_hz', 0):>9.1f} "
                f"{r.get('p50_ms', 0):>7.3f} {r.get('p99_ms', 0):>7.3f} {r.get('max_ms', 0):>7.3f} "
                f"{r['recv_max_ms']:>8.3f}"
            )
        extra = ""
        if result["runner"]:
            s = result["runner"]
            extra = (
                f", overruns {s['overruns']}, max lateness {s['max_lateness_s'] * 1e3:.2f} ms, "
                f"superseded {s['superseded_frames']}, send errors {s['send_errors']}"
            )
        print(f"{mode:<8} CPU {result['cpu_fraction'] * 100:.0f} % of one core{extra}")
    payload = {
        "benchmark": "bench_sim",
        "feedback_period_s": FEEDBACK_PERIOD_S,
        "duration_s": args.duration,
        "feedback_jitter_s": args.jitter_s,
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "python_can": can.__version__,
        "platform": platform.platform(),
        "results": results,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(payload, indent=2), encoding="utf-8")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
