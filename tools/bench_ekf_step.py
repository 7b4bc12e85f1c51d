#!/usr/bin/env python3
"""EKF step cost, this tree against a baseline tree (default ``1ba0fc6``: before issue 15).

Not a test: it prints a table and writes ``out/bench_ekf_step.json``.  Until the odometry
benchmark (``tools/bench_odometry.py``) has an EKF-timing mode of its own, this measures what one
control cycle costs the odometry: the cycle's ``Odometry.update`` (plus ``update_yaw_rate`` with
an IMU) and ``snapshot()``, timed per cycle as this thread's CPU time (``thread_time_ns``: other
processes preempting it do not count on a shared machine), median and p99 over a fixed
sample stream (seeded; the same for both trees).  The stream: 100 Hz feedback of four exact
wheels (floor-quantized int32 counts) on a course of arcs and strafes with contact noise, one
wheel slipping for a second, and with ``--imu`` a 100 Hz yaw rate.  It also times
``add_pose`` 100 ms old (a roll-back and replay of 10 cycles) where the tree has it.

Each tree runs in a worker process of its own (``git archive REF mecanum_drive config`` for the
baseline), so both import their own ``mecanum_drive``; the workers run one after the other and
alternate ``--repeat`` times, and each row reports the best (lowest) median of its repeats.

Usage: ``.venv/bin/python tools/bench_ekf_step.py [--baseline REF] [--cycles N] [--repeat N]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def _worker(cycles: int, imu: bool) -> dict[str, Any]:
    """Run the stream through this interpreter's ``mecanum_drive`` (imported here)."""
    import dataclasses
    import gc
    import math
    import random
    import time

    import numpy as np

    from mecanum_drive.config import load_config
    from mecanum_drive.core.wheels import WHEEL_ORDER
    from mecanum_drive.odometry.encoders import to_int32
    from mecanum_drive.odometry.estimator import Odometry

    cfg = load_config()
    if imu:
        cfg = dataclasses.replace(
            cfg, firmware=dataclasses.replace(cfg.firmware, imu_period_s=0.01)
        )
    odom = Odometry.from_config(cfg)
    jac = odom.kinematics.inverse_jacobian
    cpr = [c.counts_per_wheel_rad for _, c in cfg.wheels.items()]
    sign = [c.direction for _, c in cfg.wheels.items()]
    rng = random.Random(0)
    dt = 0.01
    angle = [0.0] * 4
    offset = [(1 << 31) - 50_000 * (i + 1) for i in range(4)]

    def twist(t: float) -> tuple[float, float, float]:
        phase = int(t // 3.0) % 4
        return ((0.5, 0.0, 0.4), (0.0, 0.3, 0.0), (0.3, -0.2, -0.6), (0.0, 0.0, 1.2))[phase]

    stream = []
    for k in range(cycles + 1):
        t = k * dt
        tw = twist(t)
        omega = jac @ np.array(tw)
        for i in range(4):
            extra = 4.0 if (i == 2 and 5.0 < t < 6.0) else 0.0
            angle[i] += (float(omega[i]) + extra + rng.gauss(0.0, 0.2)) * dt
        counts = [to_int32(math.floor(sign[i] * angle[i] * cpr[i]) + offset[i]) for i in range(4)]
        stream.append((t, counts, tw[2] + rng.gauss(0.0, 0.002)))
    times_ns: list[int] = []
    gc.collect()
    gc.disable()
    try:
        for t, counts, rate in stream:
            samples = {w: (counts[i], 0.0, t) for i, w in enumerate(WHEEL_ORDER)}
            start = time.thread_time_ns()
            if imu:
                odom.update_yaw_rate(t - 0.005, rate)
            odom.update(t, samples)
            odom.snapshot()
            times_ns.append(time.thread_time_ns() - start)
    finally:
        gc.enable()
    steady = sorted(times_ns[10:])
    result: dict[str, Any] = {
        "median_us": statistics.median(steady) / 1000.0,
        "p99_us": steady[int(0.99 * (len(steady) - 1))] / 1000.0,
        "state_dim": int(odom.state.shape[0]),
        "pose_replay_us": None,
    }
    if hasattr(odom, "add_pose"):
        replay = []
        for _ in range(20):
            now = odom.time_s
            assert now is not None
            pose = odom.pose
            start = time.thread_time_ns()
            odom.add_pose(now - 0.1, pose, np.diag((1e-2, 1e-2, 1e-2)))
            replay.append(time.thread_time_ns() - start)
        result["pose_replay_us"] = statistics.median(replay) / 1000.0
    return result


def _baseline_tree(ref: str, into: Path) -> Path:
    """``git archive REF mecanum_drive config`` unpacked into ``into``."""
    archive = subprocess.run(
        ["git", "archive", ref, "mecanum_drive", "config"],
        cwd=REPO,
        check=True,
        capture_output=True,
    ).stdout
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(into, filter="data")
    return into


def _run_worker(tree: Path, cycles: int, imu: bool) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--worker", "--cycles", str(cycles)]
        + (["--imu"] if imu else []),
        cwd=tree,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    result: dict[str, Any] = json.loads(out)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--baseline",
        default="1ba0fc6",
        help="git ref of the baseline tree (default: 1ba0fc6, main before issue 15's filter)",
    )
    parser.add_argument("--cycles", type=int, default=3000, help="control cycles per run")
    parser.add_argument("--repeat", type=int, default=3, help="runs per tree and mode")
    parser.add_argument("--imu", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, default=REPO / "out" / "bench_ekf_step.json")
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(_worker(args.cycles, args.imu)))
        return 0
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        trees = {args.baseline: _baseline_tree(args.baseline, Path(tmp)), "this tree": REPO}
        for imu in (False, True):
            runs: dict[str, list[dict[str, Any]]] = {name: [] for name in trees}
            for _ in range(args.repeat):
                for name, tree in trees.items():  # alternate: load drifts hit both alike
                    runs[name].append(_run_worker(tree, args.cycles, imu))
            for name, results in runs.items():
                best = min(results, key=lambda r: r["median_us"])
                rows.append({"tree": name, "imu": imu, **best})
    print(
        f"{'tree':<12} {'imu':<5} {'states':>6} {'median us':>10} {'p99 us':>8} {'replay us':>10}"
    )
    for row in rows:
        replay = "-" if row["pose_replay_us"] is None else f"{row['pose_replay_us']:.0f}"
        print(
            f"{row['tree']:<12} {row['imu']!s:<5} {row['state_dim']:>6} "
            f"{row['median_us']:>10.1f} {row['p99_us']:>8.1f} {replay:>10}"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"cycles": args.cycles, "rows": rows}, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
