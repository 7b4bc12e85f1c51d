"""The README's main job: the daemon on the embedded default, driven through its socket API.

Starts ``mecanum-drive run --simulate`` as a subprocess (a socket in a temporary directory),
drives a short scripted course through :class:`mecanum_drive.api.client.DriveClient` (forward,
strafe, rotate, diagonal, arc, stop: about 20 s), and prints the daemon's odometry against the
simulator's ground truth (the ``truth`` topic, offered only with ``--simulate``) after every
leg, then a final error table.  Writes a PNG plot of both tracks (``out/demo_track.png``, if
matplotlib is installed: the ``plot`` extra) and ends the daemon with SIGTERM.

Exit status 0 only if the daemon started, drove the course, stopped cleanly (exit 0), and the
odometry stayed within the bounds below; 1 otherwise.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mecanum_drive.api.client import DriveClient, DriveClientError
from mecanum_drive.config import default_config_path

#: Final position error allowed: this much plus a fraction of the path length (m, -).
MAX_POSITION_ERROR_M = 0.05
MAX_POSITION_ERROR_FRACTION = 0.02
#: Final heading error allowed, degrees.
MAX_HEADING_ERROR_DEG = 3.0
#: The course counts as driven when the true path is at least this fraction of the nominal one
#: (the acceleration ramps and the arc's curvature take a little off).
MIN_PATH_FRACTION = 0.8
#: See :func:`_demo_config`.
DEMO_COMMAND_TIMEOUT_S = 0.25
DEMO_FEEDBACK_TIMEOUT_S = 0.5
DEMO_STATUS_TIMEOUT_S = 1.0
#: How often the demo re-sends its twist and reads events, Hz.
SEND_HZ = 20.0
STARTUP_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 10.0


@dataclass(frozen=True, slots=True)
class Leg:
    """One leg of the course: a constant body twist (m/s, m/s, rad/s) for ``duration_s``."""

    name: str
    vx: float
    vy: float
    wz: float
    duration_s: float


COURSE: tuple[Leg, ...] = (
    Leg("forward", 0.4, 0.0, 0.0, 4.0),
    Leg("strafe left", 0.0, 0.3, 0.0, 4.0),
    Leg("rotate ccw", 0.0, 0.0, 0.8, 3.0),
    Leg("diagonal", 0.3, -0.3, 0.0, 4.0),
    Leg("arc", 0.3, 0.1, 0.4, 3.0),
    Leg("stop", 0.0, 0.0, 0.0, 1.5),
)


@dataclass(slots=True)
class Sample:
    """One telemetry tick: time since the course started, odometry pose, true pose."""

    t_s: float
    odom: tuple[float, float, float]
    truth: tuple[float, float, float]


def _pose(data: dict[str, Any]) -> tuple[float, float, float]:
    pose = data["pose"]
    return (float(pose["x"]), float(pose["y"]), float(pose["theta"]))


def _truth_at(data: dict[str, Any], stamp_s: float) -> tuple[float, float, float]:
    """The true pose moved to ``stamp_s`` with its twist: the odometry's estimate refers to its
    latest wheel measurement (a few ms old), so both are compared at the same instant."""
    x, y, theta = _pose(data)
    twist = data["twist"]
    dt = stamp_s - float(data["stamp_s"])
    vx, vy, wz = float(twist["vx"]), float(twist["vy"]), float(twist["wz"])
    cos_t, sin_t = math.cos(theta), math.sin(theta)
    return (
        x + (vx * cos_t - vy * sin_t) * dt,
        y + (vx * sin_t + vy * cos_t) * dt,
        theta + wz * dt,
    )


def _errors(
    odom: tuple[float, float, float], truth: tuple[float, float, float]
) -> tuple[float, float]:
    """Position error (m) and heading error (degrees, wrapped)."""
    d_pos = math.hypot(odom[0] - truth[0], odom[1] - truth[1])
    d_th = math.remainder(odom[2] - truth[2], math.tau)
    return d_pos, math.degrees(abs(d_th))


def _start_daemon(config: Path, socket_path: Path, log_file: IO[str]) -> subprocess.Popen[bytes]:
    cmd = [
        sys.executable,
        "-m",
        "mecanum_drive",
        "--log-level",
        "info",
        "run",
        "--simulate",
        "--config",
        str(config),
        "--socket",
        str(socket_path),
    ]
    print(f"starting: {' '.join(cmd[1:])}")
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log_file)


def _connect(proc: subprocess.Popen[bytes], socket_path: Path) -> DriveClient:
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"the daemon exited with status {proc.returncode} during start-up")
        if socket_path.exists():
            try:
                client = DriveClient(socket_path, timeout_s=2.0, name="demo")
                client.hello()
                return client
            except DriveClientError:
                pass
        if time.monotonic() > deadline:
            raise RuntimeError(f"the daemon did not answer within {STARTUP_TIMEOUT_S:g} s")
        time.sleep(0.05)


def _drive(client: DriveClient) -> list[Sample]:
    """Drive the course; return the telemetry samples and print one row per leg."""
    client.arm()
    client.wait_state("ACTIVE", timeout_s=5.0)
    client.subscribe(SEND_HZ, ["odometry", "truth"])
    samples: list[Sample] = []
    header = (
        f"{'leg':<12} {'odom x':>8} {'odom y':>8} {'odom th':>8} | {'true x':>8} {'true y':>8} "
        f"{'true th':>8} | {'err m':>7} {'err deg':>7}"
    )
    print(header)
    print("-" * len(header))
    odom: tuple[float, float, float] | None = None
    odom_stamp = 0.0
    start = time.monotonic()
    period = 1.0 / SEND_HZ
    for leg in COURSE:
        leg_end = time.monotonic() + leg.duration_s
        next_send = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= leg_end:
                break
            if now >= next_send:
                client.set_twist(leg.vx, leg.vy, leg.wz)
                next_send += period
            for event in client.poll(max(0.0, min(next_send, leg_end) - time.monotonic())):
                if event["topic"] == "odometry":
                    odom = _pose(event["data"])
                    odom_stamp = float(event["data"]["stamp_s"])
                elif event["topic"] == "truth" and odom is not None:
                    truth = _truth_at(event["data"], odom_stamp)
                    samples.append(Sample(time.monotonic() - start, odom, truth))
        if samples:
            odom_pose, true_pose = samples[-1].odom, samples[-1].truth
            pos, deg = _errors(odom_pose, true_pose)
            print(
                f"{leg.name:<12} {odom_pose[0]:8.3f} {odom_pose[1]:8.3f} "
                f"{math.degrees(odom_pose[2]):8.2f} | {true_pose[0]:8.3f} {true_pose[1]:8.3f} "
                f"{math.degrees(true_pose[2]):8.2f} | "
                f"{pos:7.4f} {deg:7.3f}"
            )
    client.set_twist(0.0, 0.0, 0.0)
    return samples


def _plot(samples: Sequence[Sample], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed (pip install 'mecanum-drive[plot]'): no plot written")
        return False
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, (ax_xy, ax_err) = plt.subplots(1, 2, figsize=(12, 5.5))
    ax_xy.plot(
        [s.truth[0] for s in samples],
        [s.truth[1] for s in samples],
        label="ground truth (simulator)",
        lw=3,
        alpha=0.5,
    )
    ax_xy.plot(
        [s.odom[0] for s in samples],
        [s.odom[1] for s in samples],
        "--",
        label="odometry (daemon)",
        lw=1.5,
    )
    ax_xy.set_xlabel("x (m)")
    ax_xy.set_ylabel("y (m)")
    ax_xy.set_title("Track in odom (REP-105)")
    ax_xy.axis("equal")
    ax_xy.grid(True, alpha=0.3)
    ax_xy.legend()
    ts = [s.t_s for s in samples]
    ax_err.plot(
        ts, [1000.0 * _errors(s.odom, s.truth)[0] for s in samples], label="position error (mm)"
    )
    ax_err.plot(ts, [_errors(s.odom, s.truth)[1] for s in samples], label="heading error (deg)")
    ax_err.set_xlabel("time (s)")
    ax_err.set_title("Odometry error against ground truth")
    ax_err.grid(True, alpha=0.3)
    ax_err.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _stop_daemon(proc: subprocess.Popen[bytes]) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            print(f"the daemon did not stop within {STOP_TIMEOUT_S:g} s of SIGTERM: killed")
            return -1
    return proc.returncode


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, default=default_config_path(), help="robot YAML")
    parser.add_argument(
        "--out", type=Path, default=Path("out"), help="plot directory (default: out)"
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="mecanum-demo-") as tmp:
        socket_path = Path(tmp) / "drive.sock"
        log_path = Path(tmp) / "daemon.log"
        config = _demo_config(args.config, Path(tmp) / "robot.yaml")
        with log_path.open("w", encoding="utf-8") as log_file:
            proc = _start_daemon(config, socket_path, log_file)
            try:
                samples, health = _run_course(proc, socket_path)
            except (RuntimeError, DriveClientError) as exc:
                _stop_daemon(proc)
                print(f"demo failed: {exc}", file=sys.stderr)
                print(log_path.read_text(encoding="utf-8")[-4000:], file=sys.stderr)
                return 1
            except BaseException:
                # Ctrl-C, a closed stdout (demo | head), a bug: never leave the daemon behind.
                _stop_daemon(proc)
                raise
            status = _stop_daemon(proc)
        daemon_log = log_path.read_text(encoding="utf-8")
        if status != 0:
            print(f"the daemon exited with status {status} (expected 0)", file=sys.stderr)
            print(daemon_log[-4000:], file=sys.stderr)
            return 1
    result = _report(samples, health, args.out / "demo_track.png")
    if result != 0:
        # What the daemon saw, for whoever has to find out why (its warnings name the cause).
        print("the daemon's last log lines:", file=sys.stderr)
        print("\n".join(daemon_log.splitlines()[-40:]), file=sys.stderr)
        print(f"link: {health.get('link')}", file=sys.stderr)
        print(f"simulated boards' thread: {health.get('sim')}", file=sys.stderr)
    return result


def _run_course(
    proc: subprocess.Popen[bytes], socket_path: Path
) -> tuple[list[Sample], dict[str, Any]]:
    with _connect(proc, socket_path) as client:
        info = client.hello()
        print(
            f"daemon: {info['server']}, API v{info['api_version']}, robot {info['robot_name']!r}, "
            f"loop {info['loop_hz']:g} Hz, simulate={info['simulate']}"
        )
        print(
            f"demo settings: board command timeout >= {DEMO_COMMAND_TIMEOUT_S:g} s, host "
            f"feedback/status staleness >= {DEMO_FEEDBACK_TIMEOUT_S:g}/{DEMO_STATUS_TIMEOUT_S:g} s "
            "(defaults 0.1 s, 0.2/0.35 s: one process runs host and simulated boards here)"
        )
        samples = _drive(client)
        health = client.health()
        client.disarm()
    return samples, health


def _report(samples: Sequence[Sample], health: dict[str, Any], plot_path: Path) -> int:
    if not samples:
        print("no telemetry received", file=sys.stderr)
        return 1
    last = samples[-1]
    distance = sum(
        math.hypot(b.truth[0] - a.truth[0], b.truth[1] - a.truth[1])
        for a, b in itertools.pairwise(samples)
    )
    final_pos, final_deg = _errors(last.odom, last.truth)
    max_pos = max(_errors(s.odom, s.truth)[0] for s in samples)
    max_deg = max(_errors(s.odom, s.truth)[1] for s in samples)
    pos_bound = MAX_POSITION_ERROR_M + MAX_POSITION_ERROR_FRACTION * distance
    loop = health["loop"]
    print()
    print(f"{'error (odometry - truth)':<28} {'final':>10} {'max':>10} {'bound':>10}")
    print(f"{'position (m)':<28} {final_pos:10.4f} {max_pos:10.4f} {pos_bound:10.4f}")
    print(f"{'heading (deg)':<28} {final_deg:10.3f} {max_deg:10.3f} {MAX_HEADING_ERROR_DEG:10.3f}")
    relative = 100.0 * final_pos / max(distance, 1e-9)
    late_ms = 1000.0 * (loop["lateness_p99_s"] or 0.0)
    print(
        f"path length {distance:.2f} m (final error {relative:.2f} % of it); {len(samples)} "
        f"samples; control loop: {loop['cycles']} cycles, {loop['missed_cycles']} missed, "
        f"lateness p99 {late_ms:.2f} ms"
    )
    if _plot(samples, plot_path):
        print(f"plot: {plot_path}")
    # The course must really have been driven: a drive that faulted part-way (and so stopped)
    # would otherwise "pass" with a tiny, accurate track.
    nominal = _nominal_path_m()
    drove = distance >= MIN_PATH_FRACTION * nominal and health["state"] == "ACTIVE"
    if not drove:
        print(
            f"FAIL: the course was not driven: {distance:.2f} m of a nominal {nominal:.2f} m; "
            f"drive state {health['state']} ({health['reason']})"
        )
        return 1
    ok = final_pos <= pos_bound and final_deg <= MAX_HEADING_ERROR_DEG
    print("PASS: odometry within bounds" if ok else "FAIL: odometry outside bounds")
    return 0 if ok else 1


def _demo_config(source: Path, target: Path) -> Path:
    """The configuration with the simulated boards' command timeout at least
    :data:`DEMO_COMMAND_TIMEOUT_S` and the host's staleness limits at least
    :data:`DEMO_FEEDBACK_TIMEOUT_S` / :data:`DEMO_STATUS_TIMEOUT_S`: the demo runs the host and
    the simulated boards in one process on whatever machine it is given, and on a busy, shared
    machine the simulated boards' thread has been seen to send nothing for 0.2-0.35 s (the
    default limits, which would rightly fault a real board) while the control loop kept its
    time.  The demo shows driving and odometry; fault detection has tests of its own.
    Everything else is the given file."""
    import yaml

    data = yaml.safe_load(source.read_text(encoding="utf-8"))
    firmware = data.setdefault("firmware", {}) or {}
    firmware["command_timeout_s"] = max(
        float(firmware.get("command_timeout_s", 0.1)), DEMO_COMMAND_TIMEOUT_S
    )
    data["firmware"] = firmware
    health = data.setdefault("health", {}) or {}
    health["feedback_timeout_s"] = max(
        float(health.get("feedback_timeout_s", 0.2)), DEMO_FEEDBACK_TIMEOUT_S
    )
    health["status_timeout_s"] = max(
        float(health.get("status_timeout_s", 0.35)), DEMO_STATUS_TIMEOUT_S
    )
    data["health"] = health
    target.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return target


def _nominal_path_m() -> float:
    """Path length of the course if every leg ran at its full speed (no ramps)."""
    return sum(math.hypot(leg.vx, leg.vy) * leg.duration_s for leg in COURSE)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
