"""The drive scenarios' rig: simulator, daemon and test client as separate processes on vcan.

Used by ``test_drive_scenarios.py``.  Everything here is about behaviour under a slow, emulated
guest (docs/hil.md): generous timeouts everywhere, state checked by polling, never by timing.

- :func:`write_guest_config`: the robot configuration both children run with (why each value:
  :data:`GUEST_OVERRIDES`).
- :class:`StartupScenario`: the scenario file the simulator starts with (a one-off latched fault
  on one board, which the first scenario must see and clear); faults during the run go through
  the simulator's control socket (``--control``, :meth:`Rig.inject`).
- :class:`TruthLog`: reads the simulator's ``--truth-log`` JSON lines as they are written.
- :class:`Rig`: the running children and a :class:`~mecanum_drive.api.client.DriveClient`, with the
  steps the scenarios share (activate, drive, wait for rest, odometry snapshot, inject a fault).
- :func:`simulator_args`: the simulator's command line for a board implementation: ``python``
  (``mecanum-drive sim``, the firmware of ``mecanum_drive/sim/firmware.py``) or ``c``
  (``board_host``, the C firmware of ``firmware_proto/c/board`` with the same motor model,
  truth log and control socket; docs/firmware.md).
"""

from __future__ import annotations

import bisect
import contextlib
import copy
import json
import math
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml
from hil_process import LoggedProcess

from mecanum_drive.api.client import DriveClient, DriveClientError
from mecanum_drive.config import load_config
from mecanum_drive.sim.control import sim_request
from tests.helpers import wait_for

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = REPO_ROOT / "config" / "robot.yaml"
WHEELS = ("front_left", "front_right", "rear_left", "rear_right")

#: Changes to config/robot.yaml for the emulated guest, which runs 10-30x slower than a host and
#: shares 2 CPUs between the simulator (1 kHz tick), the daemon and pytest.  The defaults are
#: tuned for a real robot computer and would trip on scheduling stalls alone, here:
GUEST_OVERRIDES: Mapping[str, Mapping[str, Any]] = {
    # The lowest rate the schema allows (default 100 Hz): a control cycle (limiter, IK, EKF)
    # costs 4-15 ms in the guest, 0.4 ms on the host, and each of the simulator's events (a
    # command, a board's frame) costs it about 0.1 ms on a host, 2-3 ms in the guest: at 50 Hz
    # the guest's simulator took only 15-30 % of the commands (2026-12-17: strafes that did
    # not move, boards' command watchdogs firing); at 20 Hz the simulator and the daemon
    # still took 1.5 of the guest's 2 CPUs, and CI's machine, about twice as slow, fell
    # behind the same way (2026-12-17).
    "control": {"loop_hz": 10.0, "cmd_timeout_s": 1.0},
    # The simulator is the bottleneck: under emulation it needs most of one CPU to keep real
    # time, and falls seconds behind when the host has other work.  Feedback at 10 Hz and
    # status at 5 Hz (default 100 Hz, 10 Hz) save it the most work (and the emulated kernel
    # every frame's delivery).  The boards' own command watchdog gets 5 s (default 0.1 s; the
    # schema's maximum): a simulator that falls behind must not trip it, a SIGKILLed daemon
    # still does.
    "firmware": {"feedback_period_s": 0.1, "status_period_s": 0.2, "command_timeout_s": 5.0},
    # A faster motor settles on its target sooner, and a settled wheel costs the simulator
    # one integration step per event instead of one per truth step; while a wheel changes
    # speed, a truth step of 10 ms (default 1 ms) costs a tenth (the motors are integrated
    # exactly anyway; only the truth's path is approximated, far below these tolerances).
    "sim": {"motor_time_constant_s": 0.01, "truth_step_s": 0.01},
    # Staleness limits of many periods (default 0.35 s / 0.2 s / 1 s): only a board that really
    # stops sending (the injected silence, longer than these) may fault the drive, not a
    # simulator that is a few seconds behind.  The daemon's receive thread, too, may not run
    # for a while (default 0.25 s).
    "health": {
        "status_timeout_s": 8.0,
        "feedback_timeout_s": 6.0,
        "arming_timeout_s": 20.0,
        "receiver_timeout_s": 5.0,
    },
    # The windowed supervision the same way (default: a frame due 1.5 periods after the last,
    # 2 more missed, 2 sequence errors in a window; docs/control.md): in the guest the
    # simulator falls 0.1-3 s behind and then sends only each board's newest frame, so its
    # counters jump and its frames come in bursts.  Here a stream is late only after about 5 s
    # (feedback: (1.9 + 50) x 0.1 s) or 7.4 s (status: (1.9 + 35) x 0.2 s), inside the
    # staleness limits below; counter steps up to 14 pass; half a window of errors is
    # tolerated.  The default supervision is measured on the host (tools/campaign in
    # process, tests/command) and its bus errors on vcan (test_bus_faults.py).
    "supervision": {
        "feedback": {
            "tolerance": 0.9,
            "miss_budget": 50,
            "max_counter_delta": 14,
            "max_window_errors": 8,
        },
        "status": {
            "tolerance": 0.9,
            "miss_budget": 35,
            "max_counter_delta": 14,
            "max_window_errors": 4,
        },
    },
    # A wheel whose feedback stalls must be integrated across the gap, not re-synchronised with
    # the motion in it lost (default 0.5 s; 10 s is the schema's maximum); and a burst of late
    # samples must not look like a reboot (default 60 rad/s; the simulated motors cannot exceed
    # 25 rad/s anyway).  The stamp noise stays at its default (20 us): a 5 ms one, tried while
    # the simulator still sent its frames in bursts, made the square 10x worse once it no
    # longer did (docs/hil.md).
    "odometry": {
        "max_sample_interval_s": 10.0,
        "encoder_jump_limit_radps": 150.0,
    },
}


def write_guest_config(path: Path) -> Path:
    """Write config/robot.yaml with :data:`GUEST_OVERRIDES` to ``path``; validate it here."""
    data = _merged(yaml.safe_load(DEFAULT_CONFIG.read_text(encoding="utf-8")), GUEST_OVERRIDES)
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    load_config(path)  # a bad override fails here, in milliseconds, not in two children
    return path


def _merged(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``overrides`` laid over it, nested mappings key by key."""
    merged = dict(copy.deepcopy(base))
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = _merged(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


@dataclass(frozen=True, slots=True)
class StartupScenario:
    """The scenario file: ``wheel`` latches ``flag`` once, ``at_s`` after the simulation starts
    (a one-off latch: ``clear_faults`` clears it for good)."""

    wheel: str
    flag: str
    at_s: float

    def scenario(self) -> dict[str, Any]:
        """The scenario file's content (docs/sim.md, "Scenario files")."""
        return {
            "name": "hil-startup",
            "description": f"{self.wheel} latches {self.flag} at t={self.at_s:g} s "
            "(tests/hil/drive_rig.py)",
            "events": [
                {"at_s": self.at_s, "fault": "latch_fault", "wheel": self.wheel, "flag": self.flag}
            ],
        }

    def write(self, path: Path) -> Path:
        """Write the scenario file."""
        path.write_text(yaml.safe_dump(self.scenario(), sort_keys=False), encoding="utf-8")
        return path


@dataclass(frozen=True, slots=True)
class WheelTruth:
    """One board in one truth-log line."""

    state: str
    faults: tuple[str, ...]
    speed_radps: float


@dataclass(frozen=True, slots=True)
class TruthRecord:
    """One truth-log line, the parts the scenarios use (docs/sim.md, ``--truth-log``)."""

    t: float
    elapsed_s: float
    x: float
    y: float
    theta: float
    distance_m: float
    wheels: Mapping[str, WheelTruth]

    @classmethod
    def parse(cls, line: bytes) -> TruthRecord:
        raw = json.loads(line)
        pose = raw["pose"]
        return cls(
            t=float(raw["t"]),
            elapsed_s=float(raw["elapsed_s"]),
            x=float(pose["x"]),
            y=float(pose["y"]),
            theta=float(pose["theta"]),
            distance_m=float(raw["distance_m"]),
            wheels={
                name: WheelTruth(str(w["state"]), tuple(w["faults"]), float(w["speed_radps"]))
                for name, w in raw["wheels"].items()
            },
        )

    @property
    def max_speed_radps(self) -> float:
        """The fastest wheel's true speed, absolute."""
        return max(abs(w.speed_radps) for w in self.wheels.values())

    def describe(self) -> str:
        """One line for failure messages."""
        boards = ", ".join(
            f"{n}={w.state}{'[' + '|'.join(w.faults) + ']' if w.faults else ''}"
            f"@{w.speed_radps:+.2f}"
            for n, w in self.wheels.items()
        )
        return (
            f"t+{self.elapsed_s:.2f} s pose ({self.x:+.3f}, {self.y:+.3f}, {self.theta:+.3f}) "
            f"{boards}"
        )


class TruthLog:
    """The simulator's truth log, read incrementally while the simulator writes it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.records: list[TruthRecord] = []
        self._stamps: list[float] = []
        self._offset = 0
        self._partial = b""

    def refresh(self) -> list[TruthRecord]:
        """Parse the complete lines written since the last call; return them."""
        try:
            with self.path.open("rb") as f:
                f.seek(self._offset)
                chunk = f.read()
        except FileNotFoundError:
            return []
        self._offset += len(chunk)
        data = self._partial + chunk
        *lines, self._partial = data.split(b"\n")
        new = [TruthRecord.parse(line) for line in lines if line.strip()]
        self.records.extend(new)
        self._stamps.extend(r.t for r in new)
        return new

    def latest(self) -> TruthRecord | None:
        """The newest complete line."""
        self.refresh()
        return self.records[-1] if self.records else None

    def since(self, t: float) -> list[TruthRecord]:
        """Every line stamped at or after monotonic time ``t``."""
        self.refresh()
        return self.records[bisect.bisect_left(self._stamps, t) :]


#: Runs a program from the interpreter ``start_module_process`` starts children with: the
#: child execs into ``sys.argv[1]`` (same pid, so the fixture's SIGTERM reaches the program).
_EXEC = "import os, sys; os.execv(sys.argv[1], sys.argv[1:])"


def simulator_args(
    implementation: str,
    *,
    config_path: Path,
    channel: str,
    truth_path: Path,
    truth_rate_hz: float,
    startup: StartupScenario,
    scenario_path: Path,
    control_path: Path,
    tick_hz: float,
    board_host: Path | None = None,
) -> tuple[list[str | Path], str | None]:
    """The simulator's arguments and ``module`` for ``start_module_process``.

    ``python``: ``mecanum-drive sim`` with the scenario file.  ``c``: the ``board_host``
    binary (built by the ``c_board_host`` fixture) with every value from the same
    configuration: the wheels (node id, direction, counts per wheel radian), the least-squares
    forward kinematics of the configured geometry, the firmware section, the motor model; the
    startup fault as ``--latch`` (it takes no YAML).  It steps its boards at 1 kHz whatever
    ``tick_hz`` (C costs little, even under emulation).
    """
    if implementation == "python":
        bus = ["--config", config_path, "--interface", "socketcan", "--channel", channel]
        return [
            "--log-level", "info", "sim", *bus, "--truth-log", truth_path,
            "--truth-rate", str(truth_rate_hz), "--scenario", scenario_path,
            "--control", control_path, "--tick-hz", str(tick_hz),
        ], "mecanum_drive"  # fmt: skip
    if implementation != "c":
        raise ValueError(f"board implementation {implementation!r}: expected python or c")
    assert board_host is not None, "the C boards need the board_host binary"
    # (Here, not at the top: the kinematics import numpy, which the python boards' rig does
    # not need in this process; each import costs seconds in the emulated guest.)
    from mecanum_drive.core.kinematics import MecanumKinematics
    from mecanum_drive.core.wheels import WHEEL_ORDER

    cfg = load_config(config_path)
    geo, fw, sim = cfg.geometry, cfg.firmware, cfg.sim
    forward = MecanumKinematics.standard(
        geo.wheel_radius_m,
        geo.half_wheelbase_m,
        geo.half_track_m,
        radius_scales={w: c.radius_scale for w, c in cfg.wheels.items()},
    ).forward_matrix
    args: list[str | Path] = ["-c", _EXEC, board_host, "--channel", channel]
    for wheel in WHEEL_ORDER:
        wcfg = cfg.wheels[wheel]
        args += [
            "--wheel",
            f"{wheel.value},{wcfg.node_id},{wcfg.direction},{wcfg.counts_per_wheel_rad!r}",
        ]
    args += [
        "--forward", ",".join(repr(float(x)) for x in forward.ravel()),
        "--firmware", f"{fw.feedback_period_s!r},{fw.status_period_s!r},"
        f"{fw.command_timeout_s!r},{fw.stop_deceleration_radps2!r}",
        "--motor", f"{sim.motor_time_constant_s!r},{sim.max_wheel_accel_radps2!r},"
        f"{sim.max_wheel_speed_radps!r},{sim.velocity_noise_radps!r}",
        "--seed", str(sim.seed),
        "--truth-log", truth_path, "--truth-rate", str(truth_rate_hz),
        "--control", control_path,
        "--latch", f"{startup.wheel},{startup.flag},{startup.at_s!r}",
    ]  # fmt: skip
    return args, None


def relative_pose(
    start: tuple[float, float, float], end: tuple[float, float, float]
) -> tuple[float, float, float]:
    """``start^-1 * end``: the motion from ``start`` to ``end`` in ``start``'s frame."""
    dx, dy = end[0] - start[0], end[1] - start[1]
    c, s = math.cos(start[2]), math.sin(start[2])
    return (c * dx + s * dy, -s * dx + c * dy, wrap(end[2] - start[2]))


def wrap(angle: float) -> float:
    """An angle in (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


#: Seconds to wait for the children to start: each imports numpy (and the daemon scipy and
#: filterpy) under emulation, 30-60 s each, longer when they import side by side.
STARTUP_TIMEOUT_S = 300.0
#: A request to the daemon waits this long for its reply (the daemon's threads share 2 CPUs).
REQUEST_TIMEOUT_S = 10.0
#: The client re-sends its twist this often (control.cmd_timeout_s is 1 s in the guest).
TWIST_RESEND_S = 0.1
#: A wheel slower than this is at rest, rad/s.
REST_SPEED_RADPS = 0.02
#: The odometry's estimated twist is at rest below these, m/s and rad/s.
ODOM_REST_MPS = 0.002
ODOM_REST_RADPS = 0.005
#: Seconds to wait for the simulator's control socket to reply (it shares the robot's lock).
CONTROL_TIMEOUT_S = 10.0
#: The simulator must send at least this share of its boards' nominal frame rate.
MIN_SIM_RATE = 0.4
#: Seconds between two health requests of a wait for a drive state: each is a health snapshot
#: (about 1 ms of a host's CPU, 10-30 ms in the guest, on the daemon's thread).
HEALTH_POLL_S = 0.25
_PROGRESS = re.compile(r"t=(?P<t>[0-9.]+) s: (?P<sent>[0-9]+) frames sent")
#: Wall-clock budget of the whole module from the children's start, s: past it every wait
#: fails at once, so a guest too slow to keep up (the simulator falls behind when the host is
#: loaded) gives a report well before the VM's own limit (MECANUM_HIL_GUEST_TIMEOUT_S, 2400 s)
#: kills the run without one.  A module takes about 250 s on an idle development machine, and
#: CI's machine runs the guest about twice as slowly (2026-12-17).
MODULE_BUDGET_S = 900.0


@dataclass
class Rig:
    """The simulator, the daemon and a client connected to it (see the module docstring)."""

    sim: LoggedProcess
    daemon: LoggedProcess
    truth: TruthLog
    socket_path: Path
    control_path: Path
    config_path: Path
    channel: str
    progress_path: Path | None = None
    #: ``start_module_process``, for children started later (the monitor).
    start_child: Callable[..., LoggedProcess] | None = None
    budget_end_s: float = math.inf
    client: DriveClient | None = None
    origin_s: float = math.nan
    monitor: LoggedProcess | None = None

    def note(self, message: str) -> None:
        """Print ``message`` (shown with a failed test, or with ``-rP``) and append it, stamped,
        to ``progress_path`` (to follow a run as it happens, e.g. with ``--basetemp`` in
        ``.hil/run``)."""
        stamp = f"{time.strftime('%H:%M:%S')} t+{time.monotonic() - self.origin_s:7.1f} s"
        print(f"[{stamp}] {message}")
        if self.progress_path is not None:
            with self.progress_path.open("a", encoding="utf-8") as f:
                f.write(f"[{stamp}] {message}\n")

    # -- start-up ------------------------------------------------------------------------------

    def wait_ready(self) -> None:
        """Wait for the simulator's first truth line and the daemon's ``hello``; subscribe.

        Starts the module's time budget (:data:`MODULE_BUDGET_S`).
        """
        self.budget_end_s = time.monotonic() + MODULE_BUDGET_S
        first = wait_for(
            self.truth.latest,
            STARTUP_TIMEOUT_S,
            what="the simulator's first ground-truth line",
            alive=self.check_alive,
            poll_s=0.5,
        )
        self.origin_s = first.t - first.elapsed_s
        self.note("simulator running (t+ counts from its start)")
        self.client = wait_for(
            self._connect,
            STARTUP_TIMEOUT_S,
            what=f"the daemon's socket {self.socket_path}",
            alive=self.check_alive,
            poll_s=0.5,
        )
        self.note("daemon answers on its socket")
        self.drive_client.subscribe(10.0, ["odometry"])

    def _connect(self) -> DriveClient | None:
        if not self.socket_path.exists():
            return None
        try:
            client = DriveClient(self.socket_path, timeout_s=REQUEST_TIMEOUT_S, name="hil")
        except DriveClientError:
            return None
        try:
            client.hello()
        except DriveClientError:
            client.close()
            return None
        return client

    @property
    def drive_client(self) -> DriveClient:
        assert self.client is not None, "the rig is not connected"
        return self.client

    def close(self) -> None:
        if self.client is not None:
            with contextlib.suppress(DriveClientError, OSError):
                self.client.close()
            self.client = None

    def check_alive(self) -> None:
        """Fail at once if the module's time budget is spent, or, with its stderr, if the
        simulator or the daemon has exited."""
        if time.monotonic() > self.budget_end_s:
            pytest.fail(
                f"the module's time budget ({MODULE_BUDGET_S:g} s) is spent: the guest is too "
                f"slow (simulator: {self.sim_progress()})",
                pytrace=False,
            )
        for process in (self.sim, self.daemon):
            if process.poll() is not None:
                tail = "\n".join(process.stderr_text().splitlines()[-40:])
                pytest.fail(
                    f"{process.label} exited with status {process.returncode}:\n{tail}",
                    pytrace=False,
                )

    def start_monitor(self, listen_s: float) -> LoggedProcess:
        """Start ``mecanum-drive monitor --once`` (listening ``listen_s``) unless it runs."""
        if self.monitor is None:
            assert self.start_child is not None
            self.monitor = self.start_child(
                [
                    "monitor",
                    "--config",
                    self.config_path,
                    "--interface",
                    "socketcan",
                    "--channel",
                    self.channel,
                    "--once",
                    "--duration",
                    str(listen_s),
                ],
                label="monitor",
            )
            self.note("monitor started")
        return self.monitor

    def sim_send_rate(self) -> tuple[float, float] | None:
        """Frames per second the simulator sent between its last two progress lines (every
        5 s on its stderr), and the rate its four boards should send; None before two lines."""
        points = []
        for line in self.sim.stderr_text().splitlines():
            match = _PROGRESS.search(line)
            if match:
                points.append((float(match["t"]), int(match["sent"])))
        if len(points) < 2 or points[-1][0] <= points[-2][0]:
            return None
        (t0, n0), (t1, n1) = points[-2:]
        cfg = load_config(self.config_path)
        expected = 4 * (1 / cfg.firmware.feedback_period_s + 1 / cfg.firmware.status_period_s)
        return (n1 - n0) / (t1 - t0), expected

    def wait_sim_keeps_up(self, timeout_s: float = 60.0) -> None:
        """Wait until the simulator sends at least :data:`MIN_SIM_RATE` of its nominal rate:
        a guest too slow for real time (the host busy with other work, another VM) makes every
        scenario fail on timeouts, so say that instead."""

        def check() -> bool:
            rate = self.sim_send_rate()
            return rate is None or rate[0] >= MIN_SIM_RATE * rate[1]

        wait_for(
            check,
            timeout_s,
            what=f"the simulator to send at least {MIN_SIM_RATE:.0%} of its nominal frame rate "
            "(the guest is too slow for real time: is the host busy, another VM running?)",
            alive=self.check_alive,
            poll_s=1.0,
            detail=lambda: (
                f"simulator: {self.sim_progress()}, rate (sent/s, nominal) {self.sim_send_rate()}"
            ),
        )

    def sim_progress(self) -> str:
        """The simulator's latest progress line (frames sent, overruns), from its stderr."""
        lines = [line for line in self.sim.stderr_text().splitlines() if "frames sent" in line]
        return lines[-1].split(": ", 2)[-1] if lines else "no progress line yet"

    # -- the drive -----------------------------------------------------------------------------

    def health(self) -> dict[str, Any]:
        return self.drive_client.health()

    def wait_state(self, *states: str, timeout_s: float = 60.0) -> dict[str, Any]:
        """Poll the health until the drive state is one of ``states``; return that health."""
        last: dict[str, Any] = {}

        def check() -> dict[str, Any] | None:
            last.update(self.health())
            return dict(last) if last.get("state") in states else None

        result: dict[str, Any] = wait_for(
            check,
            timeout_s,
            what=f"drive state {' or '.join(states)}",
            alive=self.check_alive,
            detail=lambda: f"last state {last.get('state')}: {last.get('reason')}",
            poll_s=HEALTH_POLL_S,
        )
        return result

    def activate(self, timeout_s: float = 120.0) -> None:
        """Bring the drive to ACTIVE from whatever state a previous scenario left."""
        self.wait_sim_keeps_up()
        deadline = time.monotonic() + timeout_s
        client = self.drive_client
        while True:
            self.check_alive()
            health = self.health()
            state = health["state"]
            if state == "ACTIVE":
                return
            if time.monotonic() > deadline:
                pytest.fail(f"drive not ACTIVE after {timeout_s:g} s: {state}: {health['reason']}")
            if state in ("FAULT", "ESTOP"):
                client.clear_faults()
                self.wait_state("DISABLED", timeout_s=30.0)
                continue
            if state == "DISABLED":
                # A board may hold a latched fault (a scenario left it): clear, then arm.
                client.clear_faults()
                client.arm()
            # ARMING, or an arm that waits for fresh boards (up to health.arming_timeout_s).
            with contextlib.suppress(pytest.fail.Exception):
                self.wait_state("ACTIVE", "FAULT", timeout_s=15.0)

    def drive(self, vx: float, vy: float, wz: float, duration_s: float) -> None:
        """Command a twist for ``duration_s``, re-sent every :data:`TWIST_RESEND_S`."""
        client = self.drive_client
        end = time.monotonic() + duration_s
        while True:
            client.set_twist(vx, vy, wz)
            now = time.monotonic()
            if now >= end:
                return
            time.sleep(min(TWIST_RESEND_S, end - now))

    def wait_rest(
        self, after_s: float, timeout_s: float = 30.0, hold_s: float = 0.5
    ) -> TruthRecord:
        """Wait until every wheel has been at rest for ``hold_s`` after monotonic ``after_s``;
        return the first truth line of that rest."""

        def check() -> TruthRecord | None:
            first: TruthRecord | None = None
            for record in self.truth.since(after_s):
                if record.max_speed_radps >= REST_SPEED_RADPS:
                    first = None
                    continue
                first = first or record
                if record.t - first.t >= hold_s:
                    return first
            return None

        record: TruthRecord = wait_for(
            check,
            timeout_s,
            what="every wheel at rest in the ground truth",
            alive=self.check_alive,
            poll_s=0.25,
            detail=self.truth_detail,
        )
        return record

    def halt(self) -> TruthRecord:
        """Command zero and wait until the ground truth is at rest."""
        self.drive_client.set_twist(0.0, 0.0, 0.0)
        return self.wait_rest(time.monotonic())

    def odometry_after(
        self, t: float, timeout_s: float = 30.0, *, at_rest: bool = False
    ) -> dict[str, Any]:
        """The first odometry event whose estimate is stamped at or after monotonic ``t``; with
        ``at_rest``, also whose estimated twist is at rest (:data:`ODOM_REST_MPS`,
        :data:`ODOM_REST_RADPS`): the filter's twist lags the wheels (more so when its noise
        model says the samples' timing is poor), and the pose it still integrates after the
        wheels stop belongs to the drive being compared."""
        client = self.drive_client
        last: dict[str, Any] = {}

        def check() -> dict[str, Any] | None:
            client.poll(0.0)
            event = client.latest.get("odometry")
            if event is None:
                return None
            data: dict[str, Any] = event["data"]
            last.update(data)
            if data["stamp_s"] is None or data["stamp_s"] < t:
                return None
            twist = data["twist"]
            resting = (
                math.hypot(twist["vx"], twist["vy"]) < ODOM_REST_MPS
                and abs(twist["wz"]) < ODOM_REST_RADPS
            )
            return data if resting or not at_rest else None

        result: dict[str, Any] = wait_for(
            check,
            timeout_s,
            what="an odometry event" + (" with the estimate at rest" if at_rest else ""),
            alive=self.check_alive,
            detail=lambda: f"last odometry twist {last.get('twist')}",
            poll_s=0.1,
        )
        return result

    def truth_after(self, t: float, timeout_s: float = 30.0) -> TruthRecord:
        """The first truth line stamped at or after monotonic ``t``."""

        def check() -> TruthRecord | None:
            records = self.truth.since(t)
            return records[0] if records else None

        record: TruthRecord = wait_for(
            check, timeout_s, what="a ground-truth line", alive=self.check_alive, poll_s=0.1
        )
        return record

    def truth_detail(self) -> str:
        """The newest truth line, for failure messages."""
        latest = self.truth.latest()
        return "no truth yet" if latest is None else f"latest truth: {latest.describe()}"

    # -- the simulator's control socket -------------------------------------------------------

    def sim_control(self, request: Mapping[str, Any]) -> dict[str, Any]:
        """One request to the simulator's control socket (docs/sim.md); fails the test on a
        refusal or no answer."""
        self.check_alive()
        try:
            reply = sim_request(str(self.control_path), request, timeout_s=CONTROL_TIMEOUT_S)
        except OSError as exc:
            pytest.fail(f"the simulator's control socket did not answer {request}: {exc}")
        assert reply.get("ok"), f"the simulator refused {request}: {reply}"
        return reply

    def inject(self, **event: Any) -> list[dict[str, Any]]:
        """Inject a fault now (a scenario event without ``at_s``); return what was applied."""
        injected: list[dict[str, Any]] = self.sim_control({"op": "inject", **event})["injected"]
        self.note(f"injected {injected}")
        return injected

    def sim_faults(self) -> list[dict[str, Any]]:
        """The simulator's fault log: ``[{t_s, event, wheel, what}]``."""
        faults: list[dict[str, Any]] = self.sim_control({"op": "faults"})["faults"]
        return faults
