#!/usr/bin/env python3
"""Odometry benchmark: accuracy, consistency and step cost of the EKF against dead reckoning.

Not a test: it prints a table and writes ``out/bench_odometry.json``.  A scripted course of more
than 60 s (straight runs, strafes, rotations in place, diagonals, a figure-eight, a holonomic
arc) is driven by a per-axis acceleration-limited twist; the ground truth is that twist
integrated exactly in SE(2) at 1 kHz.  The wheels and their boards are modelled here (a small
self-contained model; see ``--help`` and docs/odometry.md, "Benchmark"):

* wheel speed = inverse kinematics of the true twist + contact noise (white per 1 ms step, scaled
  so that its mean over one feedback period has ``odometry.wheel_speed_noise_radps``) + slip;
* a slipping wheel turns faster than the ground moves under it: its speed is divided by the
  fraction the ground follows;
* each board samples its encoder (``floor`` of the true angle in counts, int32, wrapping; the
  counters start near +2^31 so they wrap during the run) at ``firmware.feedback_period_s`` with
  its own phase and ``sim.feedback_jitter_s`` of jitter, reports its instantaneous speed with
  ``sim.velocity_noise_radps`` of noise, and 1 % of its frames are lost; the host timestamps a
  frame with ``odometry.stamp_noise_s`` of noise;
* the control loop runs at ``control.loop_hz`` and hands the odometry the latest sample of each
  wheel per cycle (None when nothing new arrived).

Runs (same seed, same course): ``clean``; ``slip`` (four slip events on different wheels and one
board reboot that resets its encoder to 0); ``slip+imu`` (the same with a 100 Hz yaw-rate IMU);
and ``clean`` again with ``backend="filterpy"`` for the step cost of filterpy's generic update.
The baseline, in the same runs, is ros2_controllers' mecanum odometry: the reported wheel speeds
through forward kinematics, integrated first-order (heading first, then the position with the
new heading) with the loop's dt.

Usage: ``.venv/bin/python tools/bench_odometry.py [--config PATH] [--seed N] [--out PATH]``
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2  # type: ignore[import-untyped]

from mecanum_drive.config import RobotConfig, load_config
from mecanum_drive.core.kinematics import MecanumKinematics
from mecanum_drive.core.se2 import Pose2D, Twist, integrate, wrap_angle
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.odometry.ekf import Backend
from mecanum_drive.odometry.encoders import to_int32
from mecanum_drive.odometry.estimator import Odometry, UpdateOutcome

SIM_DT_S = 1e-3
DROP_PROBABILITY = 0.01
IMU_PERIOD_S = 0.01
IMU_NOISE_RADPS = 0.005

# (name, duration s, target twist vx m/s, vy m/s, wz rad/s)
_FIGURE_EIGHT_S = 2.0 * math.pi * 1.0 / 0.5  # one circle of radius 1 m at 0.5 m/s
COURSE: tuple[tuple[str, float, tuple[float, float, float]], ...] = (
    ("rest", 1.0, (0.0, 0.0, 0.0)),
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

# (wheel, segment name, offset into the segment s, duration s, fraction the ground follows)
SLIP_EVENTS: tuple[tuple[Wheel, str, float, float, float], ...] = (
    (Wheel.FRONT_LEFT, "forward", 1.0, 2.5, 0.5),
    (Wheel.REAR_RIGHT, "strafe left", 1.0, 2.0, 0.6),
    (Wheel.FRONT_RIGHT, "figure-eight ccw", 3.0, 3.0, 0.6),
    (Wheel.REAR_LEFT, "diagonal back", 0.8, 2.5, 0.4),
)
# (wheel, segment name, offset s): the board reboots, its encoder restarts at 0.
REBOOTS: tuple[tuple[Wheel, str, float], ...] = ((Wheel.FRONT_RIGHT, "holonomic arc", 2.0),)


@dataclass
class Course:
    """The true motion, per 1 ms step."""

    twist: np.ndarray  # (N, 3) body twist held over step k
    pose: np.ndarray  # (N + 1, 3) true pose at the step boundaries
    segment_start_s: dict[str, float]
    duration_s: float
    path_length_m: float
    turned_rad: float


def _slew(current: float, target: float, rate: float, dt: float) -> float:
    step = rate * dt
    return current + max(-step, min(step, target - current))


def build_course(cfg: RobotConfig) -> Course:
    """Acceleration-limited twist through :data:`COURSE`, integrated exactly."""
    lim = cfg.limits
    acc = (
        lim.vx.acceleration_mps2 or 1.0,
        lim.vy.acceleration_mps2 or 1.0,
        lim.wz.acceleration_radps2 or 3.0,
    )
    twists: list[tuple[float, float, float]] = []
    starts: dict[str, float] = {}
    current = [0.0, 0.0, 0.0]
    t = 0.0
    for name, duration, target in COURSE:
        starts.setdefault(name, t)
        for _ in range(round(duration / SIM_DT_S)):
            current = [_slew(current[i], target[i], acc[i], SIM_DT_S) for i in range(3)]
            twists.append((current[0], current[1], current[2]))
        t += round(duration / SIM_DT_S) * SIM_DT_S
    twist = np.array(twists)
    poses = [Pose2D.origin()]
    for vx, vy, wz in twists:
        poses.append(integrate(poses[-1], Twist(vx, vy, wz), SIM_DT_S))
    pose = np.array([(p.x, p.y, p.theta) for p in poses])
    path = float(np.sum(np.hypot(twist[:, 0], twist[:, 1])) * SIM_DT_S)
    turned = float(np.sum(np.abs(twist[:, 2])) * SIM_DT_S)
    return Course(twist, pose, starts, len(twists) * SIM_DT_S, path, turned)


def true_pose_at(course: Course, t_s: float) -> tuple[float, float, float]:
    """The exact true pose at any time (the step's twist from its start)."""
    k = min(max(int(t_s / SIM_DT_S), 0), len(course.twist) - 1)
    x, y, th = course.pose[k]
    vx, vy, wz = course.twist[k]
    p = integrate(Pose2D(x, y, th), Twist(vx, vy, wz), t_s - k * SIM_DT_S)
    return (p.x, p.y, p.theta)


@dataclass
class BoardStream:
    """One board's feedback frames, in arrival order."""

    stamp_s: np.ndarray  # host timestamp (= arrival time)
    true_s: np.ndarray  # when the board sampled
    counts: list[int]
    velocity_radps: np.ndarray  # board sign


@dataclass
class Scenario:
    name: str
    slip: bool
    imu: bool
    backend: Backend = "numpy"


def simulate_boards(
    cfg: RobotConfig, course: Course, kin: MecanumKinematics, rng: np.random.Generator, slip: bool
) -> tuple[list[BoardStream], np.ndarray]:
    """Wheel motion and the four boards' feedback frames.  Returns streams and the per-step
    slip mask (N, 4)."""
    n = len(course.twist)
    period = cfg.firmware.feedback_period_s
    omega = course.twist @ kin.inverse_jacobian.T  # (N, 4), wheel sign
    slipping = np.zeros((n, 4), dtype=bool)
    if slip:
        for wheel, seg, offset, duration, fraction in SLIP_EVENTS:
            i = WHEEL_ORDER.index(wheel)
            k0 = round((course.segment_start_s[seg] + offset) / SIM_DT_S)
            k1 = k0 + round(duration / SIM_DT_S)
            omega[k0:k1, i] /= fraction
            slipping[k0:k1, i] = True
    sigma_step = cfg.odometry.wheel_speed_noise_radps * math.sqrt(period / SIM_DT_S)
    omega = omega + rng.normal(0.0, sigma_step, size=omega.shape)
    angle = np.vstack([np.zeros((1, 4)), np.cumsum(omega * SIM_DT_S, axis=0)])  # (N+1, 4)

    reboot_s = {WHEEL_ORDER.index(w): course.segment_start_s[s] + o for w, s, o in REBOOTS}
    streams = []
    for i, (_, wcfg) in enumerate(cfg.wheels.items()):
        cpr = wcfg.counts_per_wheel_rad
        sign = wcfg.direction
        phase = rng.uniform(0.0, period)
        nominal = np.arange(phase, course.duration_s - 1e-9, period)
        true_s = nominal + rng.normal(0.0, cfg.sim.feedback_jitter_s, size=nominal.shape)
        true_s = np.clip(true_s, 0.0, course.duration_s - 1e-9)
        keep = rng.uniform(size=true_s.shape) >= DROP_PROBABILITY
        true_s = true_s[keep]
        k = np.minimum((true_s / SIM_DT_S).astype(int), n - 1)
        theta = angle[k, i] + omega[k, i] * (true_s - k * SIM_DT_S)
        offset = (1 << 31) - 200_000 - 40_000 * i  # near +2^31: every counter wraps
        counts = []
        for t_s, th in zip(true_s.tolist(), theta.tolist(), strict=True):
            raw = math.floor(sign * th * cpr)
            if slip and i in reboot_s and t_s >= reboot_s[i]:
                k_r = min(int(reboot_s[i] / SIM_DT_S), n - 1)
                th_r = angle[k_r, i] + omega[k_r, i] * (reboot_s[i] - k_r * SIM_DT_S)
                raw -= math.floor(sign * th_r * cpr)  # counts 0 at the reboot
                counts.append(to_int32(raw))
            else:
                counts.append(to_int32(raw + offset))
        velocity = sign * omega[k, i] + rng.normal(0.0, cfg.sim.velocity_noise_radps, k.shape)
        stamp = true_s + rng.normal(0.0, cfg.odometry.stamp_noise_s, size=true_s.shape)
        order = np.argsort(stamp)
        streams.append(
            BoardStream(stamp[order], true_s[order], [counts[j] for j in order], velocity[order])
        )
    return streams, slipping


@dataclass
class ErrorTrack:
    """Errors of one estimator against the truth over the run."""

    pos_err_m: list[float] = field(default_factory=list)
    yaw_err_rad: list[float] = field(default_factory=list)

    def add(self, est: tuple[float, float, float], truth: tuple[float, float, float]) -> None:
        self.pos_err_m.append(math.hypot(est[0] - truth[0], est[1] - truth[1]))
        self.yaw_err_rad.append(wrap_angle(est[2] - truth[2]))

    def summary(self, path_m: float) -> dict[str, float]:
        pos = np.array(self.pos_err_m)
        yaw = np.degrees(np.array(self.yaw_err_rad))
        return {
            "final_pos_err_m": float(pos[-1]),
            "final_pos_err_pct": float(100.0 * pos[-1] / path_m),
            "rms_pos_err_pct": float(100.0 * math.sqrt(float(np.mean(pos**2))) / path_m),
            "max_pos_err_m": float(pos.max()),
            "final_yaw_err_deg": float(abs(yaw[-1])),
            "rms_yaw_err_deg": float(math.sqrt(float(np.mean(yaw**2)))),
        }


def run_scenario(cfg: RobotConfig, course: Course, scenario: Scenario, seed: int) -> dict[str, Any]:
    """One pass over the course: EKF and dead reckoning side by side."""
    rng = np.random.default_rng(seed)
    odom = Odometry.from_config(cfg, backend=scenario.backend)
    kin = odom.kinematics  # the same model the filter uses
    streams, slipping = simulate_boards(cfg, course, kin, rng, scenario.slip)
    period_loop = 1.0 / cfg.control.loop_hz
    ticks = np.arange(0.0005, course.duration_s, period_loop)
    next_idx = [0, 0, 0, 0]
    last_vel = [0.0, 0.0, 0.0, 0.0]
    signs = [wcfg.direction for _, wcfg in cfg.wheels.items()]
    imu_t = 0.0
    dr = [0.0, 0.0, 0.0]
    dr_last_t: float | None = None
    ekf_track, dr_track = ErrorTrack(), ErrorTrack()
    nees: list[float] = []
    step_ns: list[int] = []
    step_cpu_ns: list[int] = []
    outcomes: dict[str, int] = {}
    ident_total = ident_right = 0
    recorded: list[tuple[float, dict[Wheel, tuple[int, float, float] | None]]] = []
    for tick in ticks.tolist():
        samples: dict[Wheel, tuple[int, float, float] | None] = {}
        for i, wheel in enumerate(WHEEL_ORDER):
            s = streams[i]
            j = next_idx[i]
            while j < len(s.stamp_s) and s.stamp_s[j] <= tick:
                j += 1
            if j > next_idx[i]:
                samples[wheel] = (
                    s.counts[j - 1],
                    float(s.velocity_radps[j - 1]),
                    float(s.stamp_s[j - 1]),
                )
                last_vel[i] = signs[i] * float(s.velocity_radps[j - 1])
                next_idx[i] = j
            else:
                samples[wheel] = None
        if scenario.imu:
            while imu_t <= tick:
                k = min(int(imu_t / SIM_DT_S), len(course.twist) - 1)
                rate = float(course.twist[k, 2]) + float(rng.normal(0.0, IMU_NOISE_RADPS))
                odom.update_yaw_rate(imu_t, rate, IMU_NOISE_RADPS**2)
                imu_t += IMU_PERIOD_S
        recorded.append((tick, samples))
        c0 = time.thread_time_ns()
        t0 = time.perf_counter_ns()
        outcome = odom.update(tick, samples)
        t1 = time.perf_counter_ns()
        c1 = time.thread_time_ns()
        outcomes[outcome.value] = outcomes.get(outcome.value, 0) + 1
        if outcome is not UpdateOutcome.NO_MEASUREMENT:
            step_ns.append(t1 - t0)
            step_cpu_ns.append(c1 - c0)
            stamp = odom.time_s
            assert stamp is not None
            truth = true_pose_at(course, stamp)
            pose = odom.pose
            est = (pose.x, pose.y, pose.theta)
            ekf_track.add(est, truth)
            err = np.array((est[0] - truth[0], est[1] - truth[1], wrap_angle(est[2] - truth[2])))
            nees.append(float(err @ np.linalg.solve(odom.covariance[:3, :3], err)))
            k = min(int(stamp / SIM_DT_S), len(course.twist) - 1)
            if slipping[k].any():
                ident_total += 1
                true_wheel = WHEEL_ORDER[int(np.argmax(slipping[k]))]
                ident_right += odom.suspected_slip_wheel is true_wheel
        # Dead reckoning (ros2_controllers mecanum odometry): forward kinematics of the latest
        # reported speeds, heading first, then the position with the new heading.
        if dr_last_t is not None:
            dt = tick - dr_last_t
            vx, vy, wz = kin.forward_array(np.array(last_vel)).tolist()
            dr[2] += wz * dt
            cos_h, sin_h = math.cos(dr[2]), math.sin(dr[2])
            dr[0] += (cos_h * vx - sin_h * vy) * dt
            dr[1] += (sin_h * vx + cos_h * vy) * dt
        dr_last_t = tick
        dr_track.add((dr[0], dr[1], dr[2]), true_pose_at(course, tick))

    lo, hi = chi2.ppf(0.025, 3), chi2.ppf(0.975, 3)
    nees_arr = np.array(nees)
    snap = odom.snapshot()
    c = snap.counters
    snap_ns = []
    for _ in range(200):
        t0 = time.perf_counter_ns()
        odom.snapshot()
        snap_ns.append(time.perf_counter_ns() - t0)
    steps_us = np.array(step_ns) / 1000.0
    cpu_us = np.array(step_cpu_ns) / 1000.0
    replay = replay_cost(cfg, scenario.backend, recorded) if not scenario.imu else None
    return {
        "scenario": scenario.name,
        "replay_cpu_us": replay,
        "backend": scenario.backend,
        "ekf": ekf_track.summary(course.path_length_m),
        "dead_reckoning": dr_track.summary(course.path_length_m),
        "nees": {
            "band": [float(lo), float(hi)],
            "fraction_inside": float(np.mean((nees_arr >= lo) & (nees_arr <= hi))),
            "fraction_below": float(np.mean(nees_arr < lo)),
            "fraction_above": float(np.mean(nees_arr > hi)),
            "mean": float(nees_arr.mean()),
        },
        "step_cpu_us": {
            "median": float(np.median(cpu_us)),
            "p99": float(np.percentile(cpu_us, 99)),
        },
        "step_us": {
            "median": float(np.median(steps_us)),
            "p99": float(np.percentile(steps_us, 99)),
            "max": float(steps_us.max()),
            "count": len(step_ns),
        },
        "snapshot_us_median": statistics.median(snap_ns) / 1000.0,
        "outcomes": outcomes,
        "counters": {
            "accepted": c.updates_accepted,
            "downweighted": c.updates_downweighted,
            "rejected": c.updates_rejected,
            "wheel_exclusions": dict(
                zip([w.value for w in WHEEL_ORDER], c.wheel_exclusions, strict=True)
            ),
            "three_wheel_updates": c.three_wheel_updates,
            "encoder_resyncs": c.encoder_resyncs,
            "encoder_gaps": c.encoder_gaps,
            "ignored_samples": c.ignored_samples,
            "imu_accepted": c.imu_accepted,
            "imu_rejected": c.imu_rejected,
            "numerical_faults": c.numerical_faults,
        },
        "slip_identification": (
            {"steps": ident_total, "fraction_correct": ident_right / ident_total}
            if ident_total
            else None
        ),
    }


def replay_cost(
    cfg: RobotConfig,
    backend: Backend,
    recorded: list[tuple[float, dict[Wheel, tuple[int, float, float] | None]]],
    repeats: int = 5,
) -> dict[str, Any]:
    """CPU time per fusing ``update()`` call, replaying the run's inputs on fresh filters.

    Thread CPU time (not wall time: other processes on the machine do not count), garbage
    collector frozen as the control loop does (``control.gc_freeze``); best of ``repeats``.
    """
    medians, p99s = [], []
    gc.collect()
    gc.freeze()
    try:
        for _ in range(repeats):
            odom = Odometry.from_config(cfg, backend=backend)
            cost: list[int] = []
            for tick, samples in recorded:
                c0 = time.thread_time_ns()
                outcome = odom.update(tick, samples)
                c1 = time.thread_time_ns()
                if outcome is not UpdateOutcome.NO_MEASUREMENT:
                    cost.append(c1 - c0)
            us = np.array(cost) / 1000.0
            medians.append(float(np.median(us)))
            p99s.append(float(np.percentile(us, 99)))
    finally:
        gc.unfreeze()
    best = int(np.argmin(medians))
    return {"median": medians[best], "p99": p99s[best], "medians_of_repeats": medians}


def _row(cells: Sequence[str], widths: Sequence[int]) -> str:
    return "  ".join(
        c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
    )


def print_table(course: Course, results: list[dict[str, Any]]) -> None:
    print(
        f"course: {course.duration_s:.1f} s, path {course.path_length_m:.2f} m, "
        f"turned {math.degrees(course.turned_rad):.0f} deg"
    )
    widths = (34, 8, 8, 7, 8, 8, 8, 7, 7)
    head = (
        "run / estimator",
        "final m",
        "final %",
        "rms %",
        "yaw deg",
        "rms deg",
        "NEES in",
        "med us",
        "p99 us",
    )
    print(_row(head, widths))
    for r in results:
        cost = r["replay_cpu_us"] or r["step_cpu_us"]
        for label, key in (("EKF", "ekf"), ("dead reckoning", "dead_reckoning")):
            e = r[key]
            extra = (
                (
                    f"{r['nees']['fraction_inside']:.2f}",
                    f"{cost['median']:.1f}",
                    f"{cost['p99']:.1f}",
                )
                if key == "ekf"
                else ("", "", "")
            )
            name = f"{r['scenario']}{'' if r['backend'] == 'numpy' else ' [filterpy]'} {label}"
            print(
                _row(
                    (
                        name,
                        f"{e['final_pos_err_m']:.4f}",
                        f"{e['final_pos_err_pct']:.3f}",
                        f"{e['rms_pos_err_pct']:.3f}",
                        f"{e['final_yaw_err_deg']:.3f}",
                        f"{e['rms_yaw_err_deg']:.3f}",
                        *extra,
                    ),
                    widths,
                )
            )


def check_targets(results: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    by = {(r["scenario"], r["backend"]): r for r in results}
    clean = by[("clean", "numpy")]
    slip = by[("slip", "numpy")]
    ratio_final = slip["ekf"]["final_pos_err_m"] / slip["dead_reckoning"]["final_pos_err_m"]
    ratio_rms = slip["ekf"]["rms_pos_err_pct"] / slip["dead_reckoning"]["rms_pos_err_pct"]
    return {
        "clean final position error < 0.5 % of path": {
            "value": clean["ekf"]["final_pos_err_pct"],
            "met": clean["ekf"]["final_pos_err_pct"] < 0.5,
        },
        "clean final heading error < 0.5 deg": {
            "value": clean["ekf"]["final_yaw_err_deg"],
            "met": clean["ekf"]["final_yaw_err_deg"] < 0.5,
        },
        "slip: EKF final error <= 1/3 of dead reckoning": {
            "value": ratio_final,
            "met": ratio_final <= 1.0 / 3.0,
        },
        "slip: EKF rms error <= 1/3 of dead reckoning": {
            "value": ratio_rms,
            "met": ratio_rms <= 1.0 / 3.0,
        },
        "EKF update median < 40 us (numpy backend, CPU time, replay)": {
            "value": clean["replay_cpu_us"]["median"],
            "met": clean["replay_cpu_us"]["median"] < 40.0,
        },
        "clean NEES inside its 95 % band (fraction, 'most of the run')": {
            "value": clean["nees"]["fraction_inside"],
            "met": clean["nees"]["fraction_inside"] >= 0.5,
        },
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--config", type=Path, default=None, help="robot YAML (default: config/robot.yaml)"
    )
    parser.add_argument("--seed", type=int, default=None, help="random seed (default: sim.seed)")
    parser.add_argument("--out", type=Path, default=Path("out/bench_odometry.json"))
    args = parser.parse_args(argv)
    cfg = load_config(args.config)
    seed = cfg.sim.seed if args.seed is None else args.seed
    course = build_course(cfg)
    scenarios = (
        Scenario("clean", slip=False, imu=False),
        Scenario("slip", slip=True, imu=False),
        Scenario("slip+imu", slip=True, imu=True),
        Scenario("clean", slip=False, imu=False, backend="filterpy"),
    )
    results = [run_scenario(cfg, course, sc, seed) for sc in scenarios]
    print_table(course, results)
    targets = check_targets(results)
    print()
    for name, t in targets.items():
        print(f"{'MET ' if t['met'] else 'MISS'}  {name}: {t['value']:.3f}")
    for r in results:
        if r["slip_identification"]:
            print(
                f"{r['scenario']}: slipping wheel identified in "
                f"{100 * r['slip_identification']['fraction_correct']:.0f} % of the slip steps"
            )
    out = {
        "course": {
            "duration_s": course.duration_s,
            "path_length_m": course.path_length_m,
            "turned_deg": math.degrees(course.turned_rad),
            "segments": [name for name, _, _ in COURSE],
        },
        "model": {
            "sim_dt_s": SIM_DT_S,
            "feedback_period_s": cfg.firmware.feedback_period_s,
            "feedback_jitter_s": cfg.sim.feedback_jitter_s,
            "frame_drop_probability": DROP_PROBABILITY,
            "wheel_speed_noise_radps": cfg.odometry.wheel_speed_noise_radps,
            "velocity_noise_radps": cfg.sim.velocity_noise_radps,
            "stamp_noise_s": cfg.odometry.stamp_noise_s,
            "loop_hz": cfg.control.loop_hz,
            "slip_events": [
                {"wheel": w.value, "segment": s, "offset_s": o, "duration_s": d, "fraction": f}
                for w, s, o, d, f in SLIP_EVENTS
            ],
            "reboots": [{"wheel": w.value, "segment": s, "offset_s": o} for w, s, o in REBOOTS],
            "seed": seed,
            "python": sys.version.split()[0],
            "cpus": os.cpu_count(),
            "load_average_1min_at_end": os.getloadavg()[0],
        },
        "results": results,
        "targets": targets,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
