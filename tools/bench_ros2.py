#!/usr/bin/env python3
"""Benchmark of the ROS 2 node (not a test): command latency and the node's CPU share.

One run, one daemon (``run --simulate``, every frame recorded to a candump log), one node
(``mecanum-drive ros2``), and this script's own rclpy node, all on a loopback ROS graph of
their own (a random ``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``):

* **latency**: a twist step sent at time t, alternately as a ``cmd_vel`` TwistStamped through
  the node (**ros2**) and as a ``set_twist`` straight to the socket API (**api**, the
  baseline); each step has its own vx, so the first WheelCommand frame for front_right carrying
  its wheel speed (in the recording, stamped when the control loop handed it to the bus) is the
  matching frame.  The limiter's acceleration limits are off in this run's configuration, so a
  step reaches the wheels in the next control cycle: the latency includes up to one control
  period (10 ms at 100 Hz) whatever the path; compare the two columns.
* **cpu**: the node's CPU time (user + system, all threads, from /proc) over a window of
  odometry and joint states at 50 Hz (``publish_rate`` 50, ``daemon.telemetry_hz`` 50), idle
  and with ``cmd_vel`` at 20 Hz; next to it, the baseline of a plain API client receiving the
  same two topics at the same rate and decoding them (``json``), in the same run.

Prints a table, writes JSON (default ``out/bench_ros2.json``).  Needs the ``ros2`` extra.
Compare within one run only: the machine is shared.

Usage: ``python tools/bench_ros2.py [--steps 200] [--cpu-window 10] [--json FILE]``
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO_ROOT))

from firmware_proto.codec import default_codec  # noqa: E402
from firmware_proto.messages import WheelCommand  # noqa: E402
from mecanum_drive.api.client import DriveClient  # noqa: E402
from mecanum_drive.bus.recording import read_recording  # noqa: E402

#: vx of step k: distinct per step (0.002 m/s apart = 0.026 rad/s of wheel, 26 LSB).
VX0_MPS, VX_STEP_MPS = 0.05, 0.002


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _wait(check: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not check():
        if time.monotonic() > deadline:
            raise SystemExit(f"timed out waiting for {what}")
        time.sleep(0.05)


_BASELINE = """
import json, sys, time
from mecanum_drive.api.client import DriveClient
with DriveClient(sys.argv[1], name="bench-baseline") as c:
    c.subscribe(float(sys.argv[2]), ["odometry", "health"])
    end = time.monotonic() + float(sys.argv[3])
    n = 0
    while time.monotonic() < end:
        for e in c.poll(0.1):
            json.dumps(e["data"])  # touch the data once, as a consumer would
            n += 1
    print(n)
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200, help="twist steps, both paths")
    parser.add_argument("--cpu-window", type=float, default=10.0, help="s per CPU window")
    parser.add_argument("--json", type=Path, default=REPO_ROOT / "out" / "bench_ros2.json")
    args = parser.parse_args()

    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.node import Node

    tmp = Path(tempfile.mkdtemp(prefix="bench-ros2-"))
    cfg = yaml.safe_load((REPO_ROOT / "config" / "robot.yaml").read_text())
    cfg["daemon"]["telemetry_hz"] = 50.0
    for axis in ("vx", "vy", "wz"):  # steps reach the wheels in one cycle
        for key in list(cfg["limits"][axis]):
            if not key.startswith("velocity"):
                cfg["limits"][axis][key] = None
    config = tmp / "robot.yaml"
    config.write_text(yaml.safe_dump(cfg))
    token = uuid.uuid4().hex[:8]
    namespace = f"/bench_{token}"
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(random.randint(1, 101)),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_LOG_DIR": str(tmp / "ros_log"),
    }
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    sock, log_file = tmp / "d.sock", tmp / "bench.log"
    base = [sys.executable, "-m", "mecanum_drive", "--log-level", "warning"]
    daemon = subprocess.Popen(
        [*base, "run", "--simulate", "--config", str(config), "--socket", str(sock),
         "--record", str(log_file)],
        stderr=(tmp / "daemon.err").open("wb"), cwd=REPO_ROOT, env=env,
    )  # fmt: skip
    _wait(sock.exists, 30.0, "the daemon")
    time.sleep(0.5)
    node = subprocess.Popen(
        [*base, "ros2", "--config", str(config), "--socket", str(sock), "--ros-args",
         "-r", f"__ns:={namespace}", "-p", "publish_rate:=50.0", "-p", "disarm_on_exit:=false"],
        stderr=(tmp / "node.err").open("wb"), cwd=REPO_ROOT, env=env,
    )  # fmt: skip
    context = rclpy.Context()
    rclpy.init(context=context)
    me = Node(f"bench_{token}", context=context)
    pub = me.create_publisher(TwistStamped, f"{namespace}/cmd_vel", 10)
    _wait(lambda: pub.get_subscription_count() > 0, 30.0, "the node's cmd_vel subscription")
    time.sleep(1.0)  # discovery settles

    def publish(vx: float) -> None:
        msg = TwistStamped()
        stamp = me.get_clock().now().nanoseconds
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.twist.linear.x = vx
        pub.publish(msg)

    results: dict[str, Any] = {"steps": args.steps}
    with DriveClient(sock, timeout_s=2.0, name="bench") as client:
        client.arm()
        client.wait_state("ACTIVE")
        # -- CPU: odometry at 50 Hz, idle, then with cmd_vel at 20 Hz; the baseline client ------
        windows: dict[str, float] = {}
        c0, t0 = _cpu_s(node.pid), time.monotonic()
        time.sleep(args.cpu_window)
        windows["node, 50 Hz odom + joint_states, no cmd_vel"] = (_cpu_s(node.pid) - c0) / (
            time.monotonic() - t0
        )
        c0, t0 = _cpu_s(node.pid), time.monotonic()
        while time.monotonic() - t0 < args.cpu_window:
            publish(0.0)
            time.sleep(0.05)
        windows["node, 50 Hz odom + joint_states, cmd_vel 20 Hz"] = (_cpu_s(node.pid) - c0) / (
            time.monotonic() - t0
        )
        baseline = subprocess.Popen(
            [sys.executable, "-c", _BASELINE, str(sock), "50", str(args.cpu_window)],
            stdout=subprocess.PIPE, cwd=REPO_ROOT, env={**env, "PYTHONPATH": str(REPO_ROOT)},
        )  # fmt: skip
        c0, t0 = _cpu_s(baseline.pid), time.monotonic()
        time.sleep(args.cpu_window - 0.2)
        windows["baseline: API client, same topics and rate, json only"] = (
            _cpu_s(baseline.pid) - c0
        ) / (time.monotonic() - t0)
        baseline.wait()
        results["cpu_share_of_one_core"] = windows
        # -- latency: interleaved steps, a random phase against the control loop ---------------
        sent: list[tuple[str, float, float]] = []
        rng = random.Random(1)
        for k in range(args.steps):
            vx = VX0_MPS + VX_STEP_MPS * k
            path = "ros2" if k % 2 == 0 else "api"
            t = time.time()
            if path == "ros2":
                publish(vx)
            else:
                client.set_twist(vx, 0.0, 0.0)
            sent.append((path, vx, t))
            time.sleep(0.06 + rng.uniform(0.0, 0.02))
        client.set_twist(0.0, 0.0, 0.0)
        client.disarm()
    node.send_signal(signal.SIGTERM)
    node.wait(15.0)
    daemon.send_signal(signal.SIGTERM)
    daemon.wait(15.0)
    me.destroy_node()
    rclpy.shutdown(context=context)

    # -- match each step with its first WheelCommand for front_right ------------------------------
    codec = default_codec()
    wheel = cfg["wheels"]["front_right"]
    radius = cfg["geometry"]["wheel_radius_m"] * wheel["radius_scale"]
    commands = []
    for frame in read_recording(log_file):
        if frame.is_rx:
            continue
        msg = codec.decode(frame.arbitration_id, bytes(frame.data))
        if isinstance(msg, WheelCommand) and msg.node_id == wheel["node_id"]:
            commands.append((frame.timestamp, msg.velocity_radps * wheel["direction"]))
    latency: dict[str, list[float]] = {"ros2": [], "api": []}
    missed = {"ros2": 0, "api": 0}
    for path, vx, t in sent:
        expected = vx / radius
        match = next((ts for ts, v in commands if ts >= t and abs(v - expected) < 0.006), None)
        if match is None:
            missed[path] += 1
        else:
            latency[path].append(match - t)
    table = {}
    for path, values in latency.items():
        arr = np.array(values) * 1e3
        table[path] = {
            "n": len(values),
            "unmatched": missed[path],
            "p50_ms": float(np.percentile(arr, 50)) if len(arr) else None,
            "p99_ms": float(np.percentile(arr, 99)) if len(arr) else None,
            "max_ms": float(arr.max()) if len(arr) else None,
        }
    results["latency"] = table
    results["loop_hz"] = cfg["control"]["loop_hz"]

    print(f"cmd_vel -> WheelCommand (front_right), {args.steps} steps interleaved, loop 100 Hz")
    print(f"{'path':<6} {'n':>4} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}  unmatched")
    for path in ("ros2", "api"):
        row = table[path]
        print(
            f"{path:<6} {row['n']:>4} {row['p50_ms']:>8.2f} {row['p99_ms']:>8.2f} "
            f"{row['max_ms']:>8.2f}  {row['unmatched']}"
        )
    print("\nCPU share of one core over", f"{args.cpu_window:g} s windows")
    for name, share in windows.items():
        print(f"  {share * 100:6.1f} %  {name}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=1) + "\n")
    print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
