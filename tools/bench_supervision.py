#!/usr/bin/env python3
"""Benchmark of the fault detection (not a test): how soon a silent board is declared, and how
soon every wheel is at rest, with the windowed supervision and without it, in the same run.

Each trial arms the drive against the simulated boards on python-can's virtual bus (the control
loop, the receive thread and the boards' thread in this process, real time), drives at 0.4 m/s
for a second (wheels at about 5.2 rad/s), then silences one board (all its frames) and measures,
from the simulator's own record of the silence:

* **detected**: until the control cycle that entered FAULT (the loop's clock);
* **at rest**: until every wheel's true speed (the simulator's ground truth, polled every 2 ms)
  is below 0.1 rad/s.

Two configurations, trials interleaved so that both see the same machine load:

* **windowed**: config/robot.yaml (``supervision.*``: a silent board is INVALID after
  ``(1 + tolerance + miss_budget)`` feedback periods, 35 ms);
* **baseline**: the same with the windowed rules out of reach (``miss_budget`` 1000), so the
  absolute limits alone decide, as before issue 14 (``health.feedback_timeout_s`` 0.2 s).

Usage: ``python tools/bench_supervision.py [--trials N] [--json FILE]``.  Compare within one run:
the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import statistics
import sys
import threading
import time
from pathlib import Path
from typing import Any

from mecanum_drive.bus.can_port import CanDriveHardware
from mecanum_drive.bus.port import RxSnapshot
from mecanum_drive.command.controller import CycleResult
from mecanum_drive.command.drive_state import DriveState, Request
from mecanum_drive.config import CanConfig, RobotConfig, load_config
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.runtime.loop import DriveLoop
from mecanum_drive.sim.faults import SilenceFrames
from mecanum_drive.sim.robot import SimulatedRobot
from mecanum_drive.sim.runner import SimRunner

REST_RADPS = 0.1
_channels = itertools.count()


def baseline(cfg: RobotConfig) -> RobotConfig:
    """``cfg`` with the windowed supervision's deadline and window out of reach."""
    sup = cfg.supervision
    far = {"miss_budget": 1000, "max_window_errors": 1000, "window_frames": 1001}
    return cfg.replace(
        supervision=dataclasses.replace(
            sup,
            feedback=dataclasses.replace(sup.feedback, **far),
            status=dataclasses.replace(sup.status, **far),
        )
    )


class FaultWatch:
    """A cycle observer: the loop's time of the cycle that entered FAULT."""

    def __init__(self) -> None:
        self.at_s: float | None = None

    def __call__(self, now_s: float, result: CycleResult, snap: RxSnapshot) -> None:
        del snap
        if self.at_s is None and result.state.state is DriveState.FAULT:
            self.at_s = now_s


def trial(cfg: RobotConfig, wheel_index: int) -> dict[str, Any]:
    """One silent board; returns what was measured (None where it did not happen)."""
    channel = f"bench-supervision-{next(_channels)}"
    cfg = cfg.replace(can=CanConfig("virtual", channel, 500_000))
    sim = SimRunner.open(
        SimulatedRobot(cfg), interface="virtual", channel=channel, receive_own_messages=False
    )
    sim.start()
    watch = FaultWatch()
    loop = DriveLoop(cfg, CanDriveHardware.open(cfg), observers=(watch,), realtime=False)
    loop.start()
    stop = threading.Event()

    def feed() -> None:
        while not stop.wait(0.05):
            loop.set_twist(Twist(0.4, 0.0, 0.0))

    feeder = threading.Thread(target=feed, daemon=True)
    try:
        loop.request(Request.ARM)
        deadline = time.monotonic() + 5.0
        while loop.state is not DriveState.ACTIVE:
            if time.monotonic() > deadline:
                return {"error": f"did not arm: {loop.health().reason}"}
            time.sleep(0.01)
        feeder.start()
        time.sleep(1.0)
        if loop.state is not DriveState.ACTIVE:
            return {"error": f"faulted before the silence: {loop.health().reason}"}
        wheel = WHEEL_ORDER[wheel_index % len(WHEEL_ORDER)]
        with sim.locked() as robot:
            robot.inject(SilenceFrames(wheel, "all"))
            silenced_s = robot.fault_log[-1].time_s
        rest_s = None
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            truth = sim.truth()
            if max(abs(w.speed_radps) for w in truth.wheels) < REST_RADPS:
                rest_s = truth.time_s - silenced_s
                break
            time.sleep(0.002)
        while watch.at_s is None and time.monotonic() < deadline:
            time.sleep(0.01)
        health = loop.health()
        return {
            "wheel": wheel.value,
            "detected_s": None if watch.at_s is None else watch.at_s - silenced_s,
            "rest_s": rest_s,
            "reason": health.reason,
            "missed_cycles": health.loop.missed_cycles,
        }
    finally:
        stop.set()
        if feeder.is_alive():
            feeder.join()
        loop.stop()
        sim.stop()


def summary(trials: list[dict[str, Any]], key: str) -> dict[str, float | None]:
    values = [t[key] for t in trials if t.get(key) is not None]
    if not values:
        return {"n": 0, "mean": None, "p50": None, "max": None}
    return {
        "n": len(values),
        "mean": statistics.fmean(values),
        "p50": statistics.median(values),
        "max": max(values),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=8, help="trials per configuration")
    parser.add_argument("--json", type=Path, default=Path("out/bench_supervision.json"))
    args = parser.parse_args(argv)
    windowed = load_config()
    configs = {"windowed": windowed, "baseline": baseline(windowed)}
    results: dict[str, list[dict[str, Any]]] = {name: [] for name in configs}
    for i in range(args.trials):
        for name, cfg in configs.items():
            results[name].append(trial(cfg, i))
        print(f"... trial {i + 1}/{args.trials}", file=sys.stderr)
    period_ms = windowed.firmware.feedback_period_s * 1e3
    sup = windowed.supervision.feedback
    bound_ms = (3 + sup.miss_budget) * period_ms
    header = (
        f"{'config':<9} {'n':>3} {'detected mean':>14} {'p50':>7} {'max':>7}   "
        f"{'at rest mean':>13} {'p50':>7} {'max':>7}   reason (first trial)"
    )
    print(header)
    print("-" * len(header))
    out: dict[str, Any] = {
        "feedback_period_s": windowed.firmware.feedback_period_s,
        "bound_detected_s": bound_ms / 1e3,
        "rest_radps": REST_RADPS,
        "configs": {},
    }
    for name, trials in results.items():
        detected, rest = summary(trials, "detected_s"), summary(trials, "rest_s")
        errors = [t["error"] for t in trials if "error" in t]
        out["configs"][name] = {
            "detected_s": detected,
            "rest_s": rest,
            "errors": errors,
            "trials": trials,
        }

        def ms(value: float | None) -> str:
            return "-" if value is None else f"{value * 1e3:6.0f}m"

        reason = next((t["reason"] for t in trials if "reason" in t), "-")
        print(
            f"{name:<9} {detected['n']:>3} {ms(detected['mean']):>14} {ms(detected['p50']):>7} "
            f"{ms(detected['max']):>7}   {ms(rest['mean']):>13} {ms(rest['p50']):>7} "
            f"{ms(rest['max']):>7}   {reason[:60]}"
        )
        for error in errors:
            print(f"          ! {error}")
    print(
        f"(ms after the silence began; bound for detection: (3 + miss_budget) x "
        f"{period_ms:g} ms = {bound_ms:g} ms; at rest: every wheel below {REST_RADPS} rad/s)"
    )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
