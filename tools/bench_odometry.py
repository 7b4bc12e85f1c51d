#!/usr/bin/env python3
"""Odometry benchmark: the daemon's odometry against plain dead reckoning, through the simulator.

Not a test: it prints a table and writes JSON (``--json``, default ``out/bench_odometry.json``).
Everything runs through the real host path, in lock-step: the simulated boards
(:class:`mecanum_drive.sim.robot.SimulatedRobot`, the physical traction model of docs/sim.md) on
python-can's ``virtual`` bus, the daemon's wiring (:func:`mecanum_drive.runtime.drive.wire_drive`:
the control loop with the odometry feed) on the CAN port
(:class:`mecanum_drive.bus.can_port.CanDriveHardware` and its receive thread).  One simulated
clock drives both sides: each control cycle the robot is stepped 1 ms at a time and its frames
go on the bus stamped with their time, the port's thread takes them all (the bench waits for
it before the clock moves on: the thread reads the clock for each frame), then the loop runs
its cycle at that time and its commands reach the boards.  The same seed gives the same run (to
1e-4 or better; docs/odometry.md says where it once was not bit for bit).

The course (about 63 s: straight, strafes, rotations in place, diagonals, a figure-eight, a
holonomic arc) is the twist handed to the loop, which limits it as in the daemon.  Cases, same
seed and course: ``clean``; ``slip`` (one wheel at a time on a slippery patch, traction
0.25-0.5); ``skid`` (``sim.lateral_skid`` 0.12; the host's ``geometry.lateral_scale`` set to 0.88
where the configuration has that key, else the host uncorrected, as the JSON says);
``slip+skid`` (both: the issue's 60 s course target); ``slip+imu`` (slip with
``firmware.imu_period_s`` 0.01); ``strafe+skid`` (a pure strafe leg,
12 s at 0.5 m/s to the left, with the skid).  A slip is a wheel on a patch with little traction
whose drive over-runs its command (``Slip.spin`` 0.3-0.5): without the spin a slipping wheel
held at its command does not slide (docs/sim.md, "Traction").  Dead reckoning,
from the same run's frames: each cycle the four wheels' newest encoder counts, their deltas
through the host's forward kinematics, integrated on the arc (no filter, no gate).  Errors are
against the simulator's truth at the estimate's own time.

EKF step time: the clean run's cycles (the loop's snapshots) are replayed into a fresh odometry
feed, timing each call (``Odometry.update`` plus the snapshot the daemon publishes): median and
p99, so a changed filter can be compared against this one on the same recording.

With ``--sim-truth-config PATH`` the simulated robot is built from that file (its true
geometry and radius scales) while the host believes ``--config``: the check of a calibration
(docs/calibration.md) runs the benchmark before and after applying ``mecanum-drive calibrate``'s
patch to the host's file.

Usage: ``.venv/bin/python tools/bench_odometry.py [--config PATH] [--sim-truth-config PATH]
[--seed N] [--json PATH] [--quick] [--case NAME]``
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np
from can.interfaces.virtual import VirtualBus

from firmware_proto.messages import position_delta_counts
from mecanum_drive.bus.can_port import CanDriveHardware
from mecanum_drive.bus.port import RxSnapshot
from mecanum_drive.command.controller import CycleResult
from mecanum_drive.command.drive_state import Request
from mecanum_drive.config import RobotConfig, load_config
from mecanum_drive.core.kinematics import kinematics_from_config
from mecanum_drive.core.se2 import Pose2D, Twist, integrate, wrap_angle
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.odometry.estimator import Odometry
from mecanum_drive.odometry.feed import OdometryFeed
from mecanum_drive.runtime.drive import wire_drive
from mecanum_drive.sim.faults import Slip
from mecanum_drive.sim.robot import SimulatedRobot

SIM_STEP_S = 1e-3
ARM_AT_S = 0.3
#: The course starts once the drive is active (arming takes a few status periods).
COURSE_START_S = 1.0

_FIGURE_EIGHT_S = 2.0 * math.pi * 1.0 / 0.5  # one circle of radius 1 m at 0.5 m/s
# (name, duration s, target twist vx m/s, vy m/s, wz rad/s)
Leg = tuple[str, float, tuple[float, float, float]]
COURSE: tuple[Leg, ...] = (
    ("forward", 4.0, (0.8, 0.0, 0.0)),
    ("stop", 1.0, (0.0, 0.0, 0.0)),
    ("strafe left", 4.0, (0.0, 0.6, 0.0)),
    ("rotate ccw", 4.2, (0.0, 0.0, 1.5)),
    ("diagonal", 4.0, (0.5, 0.5, 0.0)),
    ("backward", 3.0, (-0.6, 0.0, 0.0)),
    ("strafe right", 3.0, (0.0, -0.6, 0.0)),
    ("rotate cw", 3.0, (0.0, 0.0, -1.5)),
    ("diagonal back", 4.0, (-0.5, -0.4, 0.0)),
    ("figure-eight ccw", _FIGURE_EIGHT_S, (0.5, 0.0, 0.5)),
    ("figure-eight cw", _FIGURE_EIGHT_S, (0.5, 0.0, -0.5)),
    ("holonomic arc", 5.0, (0.4, 0.3, 0.6)),
    ("stop", 2.0, (0.0, 0.0, 0.0)),
)
#: One way only: there and back would cancel a scale error at the end.
STRAFE_COURSE: tuple[Leg, ...] = (
    ("strafe left", 12.0, (0.0, 0.5, 0.0)),
    ("stop", 2.0, (0.0, 0.0, 0.0)),
)
QUICK_COURSE: tuple[Leg, ...] = (
    ("forward", 1.0, (0.5, 0.0, 0.0)),
    ("strafe left", 1.0, (0.0, 0.4, 0.0)),
    ("rotate ccw", 1.0, (0.0, 0.0, 1.0)),
    ("stop", 0.5, (0.0, 0.0, 0.0)),
)
QUICK_STRAFE: tuple[Leg, ...] = (
    ("strafe left", 2.0, (0.0, 0.5, 0.0)),
    ("stop", 0.5, (0.0, 0.0, 0.0)),
)
# (wheel, leg name, offset into the leg s, duration s, traction, spin: how far its drive
# over-runs the command on the patch; without spin a slipping wheel does not slide)
SLIPS: tuple[tuple[Wheel, str, float, float, float, float], ...] = (
    (Wheel.FRONT_LEFT, "forward", 1.0, 2.5, 0.5, 0.3),
    (Wheel.REAR_RIGHT, "strafe left", 1.0, 2.0, 0.4, 0.4),
    (Wheel.FRONT_RIGHT, "figure-eight ccw", 3.0, 3.0, 0.25, 0.5),
    (Wheel.REAR_LEFT, "diagonal back", 0.8, 2.5, 0.25, 0.3),
    (Wheel.REAR_LEFT, "forward", 0.2, 0.6, 0.25, 0.3),  # (the quick course's)
)
LATERAL_SKID = 0.12
IMU_PERIOD_S = 0.01


@dataclass(frozen=True, slots=True)
class Case:
    """One run: its course and what differs from the configuration."""

    name: str
    course: tuple[Leg, ...]
    slip: bool = False
    skid: bool = False
    imu: bool = False


def cases(quick: bool) -> tuple[Case, ...]:
    course = QUICK_COURSE if quick else COURSE
    strafe = QUICK_STRAFE if quick else STRAFE_COURSE
    return (
        Case("clean", course),
        Case("slip", course, slip=True),
        Case("skid", course, skid=True),
        Case("slip+skid", course, slip=True, skid=True),
        Case("slip+imu", course, slip=True, imu=True),
        Case("strafe+skid", strafe, skid=True),
    )


def leg_starts(course: Sequence[Leg]) -> tuple[dict[str, float], float]:
    """Each leg's first start time on the robot's clock, and the end of the course, s."""
    starts: dict[str, float] = {}
    t = COURSE_START_S
    for name, duration, _ in course:
        starts.setdefault(name, t)
        t += duration
    return starts, t


def dict_durations(course: Sequence[Leg]) -> dict[str, float]:
    """Each leg's (first) duration, s."""
    out: dict[str, float] = {}
    for name, duration, _ in course:
        out.setdefault(name, duration)
    return out


def target_at(course: Sequence[Leg], t_s: float) -> Twist:
    t = COURSE_START_S
    for _, duration, (vx, vy, wz) in course:
        if t <= t_s < t + duration:
            return Twist(vx, vy, wz)
        t += duration
    return Twist(0.0, 0.0, 0.0)


class SimClock:
    """The one clock of both sides (seconds), set by the bench."""

    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


class LockstepBus(VirtualBus):
    """The host's end of the virtual bus; counts the frames its reader has finished with.

    A frame returned by ``recv`` has been handled once the reader asks for the next one, so the
    bench can wait until the port has taken everything it sent (:meth:`wait_handled`).
    """

    def __init__(self, channel: str) -> None:
        super().__init__(channel=channel)
        self._cond = threading.Condition()
        self._returned = 0
        self._handled = 0

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        with self._cond:
            self._handled = self._returned
            self._cond.notify_all()
        msg, filtered = super()._recv_internal(timeout)
        if msg is not None:
            with self._cond:
                self._returned += 1
        return msg, filtered

    def wait_handled(self, count: int, timeout_s: float = 5.0) -> None:
        with self._cond:
            if not self._cond.wait_for(lambda: self._handled >= count, timeout_s):
                raise RuntimeError(f"the port's reader handled {self._handled} of {count} frames")


@dataclass
class Track:
    """One estimator's poses against the truth at the same times."""

    pos_err_m: list[float] = field(default_factory=list)
    yaw_err_rad: list[float] = field(default_factory=list)

    def add(self, est: Pose2D, truth: Pose2D) -> None:
        self.pos_err_m.append(math.hypot(est.x - truth.x, est.y - truth.y))
        self.yaw_err_rad.append(wrap_angle(est.theta - truth.theta))

    def summary(self, path_m: float) -> dict[str, float]:
        pos = np.array(self.pos_err_m)
        return {
            "final_pos_err_m": float(pos[-1]),
            "final_pos_err_pct": float(100.0 * pos[-1] / path_m),
            "max_pos_err_m": float(pos.max()),
            "max_pos_err_pct": float(100.0 * pos.max() / path_m),
            "final_heading_err_deg": float(abs(math.degrees(self.yaw_err_rad[-1]))),
            "max_heading_err_deg": float(np.max(np.abs(np.degrees(self.yaw_err_rad)))),
        }


class TruthHistory:
    """The truth at every simulator step, for the pose at an estimate's own time."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.poses: list[Pose2D] = []
        self.twists: list[Twist] = []

    def add(self, t_s: float, pose: Pose2D, twist: Twist) -> None:
        self.times.append(t_s)
        self.poses.append(pose)
        self.twists.append(twist)

    def at(self, t_s: float) -> Pose2D:
        i = max(0, int(np.searchsorted(self.times, t_s, side="right")) - 1)
        return integrate(self.poses[i], self.twists[i], max(0.0, t_s - self.times[i]))


def host_corrects_skid(cfg: RobotConfig) -> bool:
    """True where the host's kinematics have ``geometry.lateral_scale`` (the calibration's)."""
    return any(f.name == "lateral_scale" for f in dataclasses.fields(cfg.geometry))


def configure(cfg: RobotConfig, case: Case) -> RobotConfig:
    """The case's configuration: the skid in the simulator and, where the host has the key, its
    calibrated correction ``geometry.lateral_scale = 1 - skid``; the IMU."""
    sim, firmware, geometry = cfg.sim, cfg.firmware, cfg.geometry
    if case.skid:
        sim = dataclasses.replace(sim, lateral_skid=LATERAL_SKID)
        if host_corrects_skid(cfg):
            # (By name: the key comes with the calibration's branch.)
            geometry = dataclasses.replace(geometry, **{"lateral_scale": 1.0 - LATERAL_SKID})
    if case.imu:
        firmware = dataclasses.replace(firmware, imu_period_s=IMU_PERIOD_S)
    return cfg.replace(sim=sim, firmware=firmware, geometry=geometry)


def run_case(
    base: RobotConfig,
    case: Case,
    seed: int,
    record: list[tuple[float, CycleResult, RxSnapshot]],
    truth_base: RobotConfig | None = None,
) -> dict[str, Any]:
    """One lock-step run: the EKF and dead reckoning against the truth.

    :param truth_base: the simulated robot's own configuration (its true geometry and radius
        scales), default ``base``: the host believes ``base``.
    """
    cfg = configure(base, case)
    robot = SimulatedRobot(configure(truth_base or base, case), seed=seed)
    starts, end_s = leg_starts(case.course)
    slip_windows: list[tuple[float, float, Wheel]] = []
    if case.slip:
        for wheel, leg, offset, duration, traction, spin in SLIPS:
            if leg in starts and (offset + duration <= dict_durations(case.course)[leg]):
                at_s = starts[leg] + offset
                slip = Slip(wheel, ground_fraction=traction, duration_s=duration, spin=spin)
                robot.schedule(slip, at_s)
                slip_windows.append((at_s, at_s + duration, wheel))
    channel = f"bench-odometry-{case.name}-{seed}-{time.monotonic_ns()}"
    clock = SimClock()
    sim_bus = VirtualBus(channel=channel, preserve_timestamps=True)
    host_bus = LockstepBus(channel)
    hardware = CanDriveHardware(host_bus, cfg, clock=clock, wall_clock=clock)

    def recorder(now_s: float, result: CycleResult, snap: RxSnapshot) -> None:
        record.append((now_s, result, snap))

    drive = wire_drive(cfg, hardware, clock=clock, realtime=False, observers=(recorder,))
    loop = drive.loop
    kin = kinematics_from_config(cfg)
    rad_per_count = [
        cfg.wheels[w].direction / cfg.wheels[w].counts_per_wheel_rad for w in WHEEL_ORDER
    ]
    truth = TruthHistory()
    ekf_track, dr_track = Track(), Track()
    dr_pose = Pose2D.origin()
    dr_counts: list[int] | None = None
    sent = 0
    slip_cycles = named_cycles = 0
    period_s = loop.period_s
    robot.start(0.0)
    truth.add(0.0, robot.pose, Twist(0.0, 0.0, 0.0))
    n_cycles = round((end_s + 0.5) / period_s)
    sub = max(1, round(period_s / SIM_STEP_S))
    try:
        for k in range(1, n_cycles + 1):
            t_cycle = round(k * period_s, 9)
            for j in range(1, sub + 1):
                t = round(((k - 1) * sub + j) * (period_s / sub), 9) if j < sub else t_cycle
                clock.now_s = t
                frames = robot.step(t)
                for frame in frames:
                    sim_bus.send(
                        can.Message(
                            arbitration_id=frame.arbitration_id,
                            data=frame.data,
                            is_extended_id=False,
                            timestamp=t,
                        )
                    )
                    sent += 1
                if frames:
                    # The reader reads the clock for each frame (its receipt time, and the
                    # bus stamp's mapping): the clock stays at ``t`` until it has them all.
                    host_bus.wait_handled(sent)
                now = robot.truth()
                truth.add(t, now.pose, now.twist)
            clock.now_s = t_cycle
            host_bus.wait_handled(sent)
            if k * period_s >= ARM_AT_S and loop.state.name == "DISABLED":
                loop.request(Request.ARM)
            loop.set_twist(target_at(case.course, t_cycle))
            loop.run_cycle(t_cycle)
            while (msg := sim_bus.recv(timeout=0.0)) is not None:
                robot.receive(t_cycle, msg.arbitration_id, bytes(msg.data))
            snap = drive.odometry.snapshot()
            if snap.initialized:
                ekf_track.add(snap.pose, truth.at(snap.stamp_s))
            rx = hardware.snapshot()
            if len(rx.feedback) == len(WHEEL_ORDER):
                fb = [rx.feedback[w] for w in WHEEL_ORDER]
                counts = [s.position_counts for s in fb]
                if dr_counts is not None:
                    delta = [
                        position_delta_counts(c, c0) * g
                        for c, c0, g in zip(counts, dr_counts, rad_per_count, strict=True)
                    ]
                    dx, dy, dth = (float(v) for v in kin.forward_array(np.array(delta)))
                    dr_pose = integrate(dr_pose, Twist(dx, dy, dth), 1.0)
                dr_counts = counts
                dr_track.add(dr_pose, truth.at(statistics.fmean(s.sample_s for s in fb)))
            for t0, t1, wheel in slip_windows:
                if t0 + 0.2 <= t_cycle < t1:  # (a settling time for the gate's window)
                    slip_cycles += 1
                    named_cycles += snap.suspected_slip_wheel is wheel
    finally:
        hardware.close()
        sim_bus.shutdown()
    final = robot.truth()
    path_m = final.distance_m
    ekf = ekf_track.summary(path_m)
    dr = dr_track.summary(path_m)
    counters = drive.odometry.snapshot().counters
    return {
        "case": case.name,
        "duration_s": end_s,
        "path_m": path_m,
        "state": loop.state.name,
        "ekf": ekf,
        "dead_reckoning": dr,
        "ekf_over_dr_final": ekf["final_pos_err_m"] / max(dr["final_pos_err_m"], 1e-12),
        "ekf_over_dr_max": ekf["max_pos_err_m"] / max(dr["max_pos_err_m"], 1e-12),
        "slip_cycles": slip_cycles,
        "slip_named_fraction": named_cycles / slip_cycles if slip_cycles else None,
        "counters": dataclasses.asdict(counters) if dataclasses.is_dataclass(counters) else {},
    }


def time_feed(
    cfg: RobotConfig, record: Sequence[tuple[float, CycleResult, RxSnapshot]]
) -> dict[str, Any]:
    """Replay the recorded cycles into a fresh feed; each call's CPU time (best of 3 runs)."""
    best: list[float] | None = None
    for _ in range(3):
        feed = OdometryFeed(Odometry.from_config(cfg))
        times_us = []
        for now_s, result, snap in record:
            c0 = time.thread_time_ns()
            feed(now_s, result, snap)
            times_us.append((time.thread_time_ns() - c0) / 1000.0)
        if best is None or statistics.median(times_us) < statistics.median(best):
            best = times_us
    assert best is not None
    arr = np.array(best)
    return {
        "cycles": len(best),
        "median_us": float(np.median(arr)),
        "p99_us": float(np.percentile(arr, 99)),
        "note": "CPU time of OdometryFeed.__call__ (Odometry.update, IMU, snapshot) per cycle",
    }


def print_table(results: Sequence[dict[str, Any]], timing: dict[str, Any] | None) -> None:
    head = (
        f"{'case':<12} {'path m':>7} {'est':<4} {'final m':>8} {'final %':>8} {'max m':>8}"
        f" {'max %':>7} {'head deg':>8} {'ekf/dr':>7}"
    )
    print(head)
    print("-" * len(head))
    for r in results:
        for key, label in (("ekf", "EKF"), ("dead_reckoning", "DR")):
            e = r[key]
            ratio = f"{r['ekf_over_dr_final']:7.3f}" if key == "ekf" else ""
            path = f"{r['path_m']:7.2f}" if key == "ekf" else ""
            print(
                f"{r['case'] if key == 'ekf' else '':<12} {path:>7} {label:<4}"
                f" {e['final_pos_err_m']:8.4f} {e['final_pos_err_pct']:8.3f}"
                f" {e['max_pos_err_m']:8.4f} {e['max_pos_err_pct']:7.3f}"
                f" {e['final_heading_err_deg']:8.3f} {ratio:>7}"
            )
        if r["slip_named_fraction"] is not None:
            named = 100.0 * r["slip_named_fraction"]
            print(f"{'':<12} slipping wheel named in {named:.0f} % of the slip cycles")
    if timing is not None:
        print(
            f"EKF step (feed call, CPU): median {timing['median_us']:.1f} us,"
            f" p99 {timing['p99_us']:.1f} us over {timing['cycles']} cycles"
        )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--json", "--out", dest="json", type=Path, default=Path("out/bench_odometry.json")
    )
    parser.add_argument("--quick", action="store_true", help="a few seconds per case (smoke)")
    parser.add_argument("--case", action="append", help="run only these cases (repeatable)")
    parser.add_argument(
        "--sim-truth-config",
        type=Path,
        default=None,
        help="the simulated robot's true configuration (geometry, radius scales), when it "
        "differs from the host's --config: e.g. to check a calibration's patch",
    )
    args = parser.parse_args(argv)
    cfg = load_config(args.config)
    truth_cfg = load_config(args.sim_truth_config) if args.sim_truth_config else None
    results = []
    timing = None
    for case in cases(args.quick):
        if args.case and case.name not in args.case:
            continue
        record: list[tuple[float, CycleResult, RxSnapshot]] = []
        t0 = time.perf_counter()
        results.append(run_case(cfg, case, args.seed, record, truth_cfg))
        results[-1]["wall_s"] = time.perf_counter() - t0
        if case.name == "clean":
            timing = time_feed(cfg, record)
    print_table(results, timing)
    out = {
        "seed": args.seed,
        "quick": args.quick,
        "config": str(args.config) if args.config else "embedded default",
        "sim_truth_config": str(args.sim_truth_config) if args.sim_truth_config else "= config",
        "host_lateral_scale": (
            1.0 - LATERAL_SKID if host_corrects_skid(cfg) else "absent: skid cases uncorrected"
        ),
        "cases": results,
        "ekf_step": timing,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
