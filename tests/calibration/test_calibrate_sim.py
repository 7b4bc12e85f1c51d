"""``mecanum-drive calibrate`` on the simulator, end to end: the fit, the patch, the course.

The simulated robot's true geometry is wrong against the host's configuration by 3 % of radius
on two wheels and 5 % of lx + ly (issue 15's criterion).  The whole calibration runs through the
real host path (build_drive on python-can's virtual bus, the simulated boards on the other end).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from mecanum_drive.bus.can_port import CanDriveHardware
from mecanum_drive.cli.calibrate_cmd import SimTruth, simulated_drive
from mecanum_drive.cli.shell import EXIT_OK, main
from mecanum_drive.config import RobotConfig, load_config, parse_config
from mecanum_drive.core.kinematics import kinematics_from_config
from mecanum_drive.core.se2 import Pose2D, Twist, integrate
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.odometry.encoders import wrap_counts_delta
from mecanum_drive.runtime.calibration import CalibrationRun, LegPlan
from mecanum_drive.runtime.drive import Drive
from mecanum_drive.sim.runner import SimRunner
from tests.conftest import DEFAULT_CONFIG

pytestmark = pytest.mark.integration

TRUE_LX_LY_M = 0.47 * 1.05
TRUE_SCALES = {"front_left": 1.03, "rear_right": 0.97}
#: Short legs at higher speed keep the run under ~15 s (the defaults take about 30 s).
FAST = ["--distance", "0.5", "--speed", "0.5", "--angle", "120", "--angular-speed", "1.5"]


def _tolerant(cfg: RobotConfig) -> dict[str, object]:
    """The default configuration with timeouts a loaded test machine does not trip: the shared
    machine stalls this process for 100-170 ms now and then (seen: 'host: stalled', boards'
    COMMAND_TIMEOUT), which the real defaults rightly treat as a fault and the calibration
    refuses.  Only timeouts change, nothing the fit sees."""
    data = cfg.to_dict()
    data["firmware"]["command_timeout_s"] = 0.6
    data["health"].update(
        status_timeout_s=1.5, feedback_timeout_s=1.0, receiver_timeout_s=1.0, arming_timeout_s=3.0
    )
    return data


@pytest.fixture(scope="module")
def host_config_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("calibrate") / "robot.yaml"
    path.write_text(yaml.safe_dump(_tolerant(load_config(DEFAULT_CONFIG))), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def calibrated(host_config_path: Path) -> tuple[Path, str]:
    """Run the calibration once; the patched configuration and the printed report."""
    out = host_config_path.parent / "calibrated.yaml"
    capture = pytest.MonkeyPatch()
    import io
    import sys

    stdout = io.StringIO()
    capture.setattr(sys, "stdout", stdout)
    try:
        status = main(
            [
                "calibrate",
                "--config",
                str(host_config_path),
                *(f"--sim-radius-scale={w}={s}" for w, s in TRUE_SCALES.items()),
                f"--sim-lx-ly={TRUE_LX_LY_M}",
                *FAST,
                "--write",
                str(out),
            ]
        )
    finally:
        capture.undo()
    assert status == EXIT_OK, stdout.getvalue()
    return out, stdout.getvalue()


def test_calibrate_on_the_simulator_fits_the_true_geometry(
    calibrated: tuple[Path, str], host_config_path: Path
) -> None:
    out, report = calibrated
    cfg = load_config(out)
    # Tolerances: the simulator's truth is the least squares of the wheel *rates* (weights
    # 1/radius^2), the fit's model that of the rolling over the ground (equal traction,
    # docs/calibration.md); for 3 % wrong radii the two differ by 0.09 % on those wheels
    # (1.0291 and 0.9691 fitted, also on noise-free synthetic legs).  Wheel-speed noise and
    # encoder resolution add residuals of tens of micrometres per leg.  So 0.2 % on each scale
    # and 0.3 % on lx + ly (two rotation legs only) hold with a margin of two.
    for wheel, wcfg in cfg.wheels.items():
        assert wcfg.radius_scale == pytest.approx(TRUE_SCALES.get(wheel.value, 1.0), abs=2e-3)
    lx_ly = cfg.geometry.half_wheelbase_m + cfg.geometry.half_track_m
    assert lx_ly == pytest.approx(TRUE_LX_LY_M, rel=3e-3)
    # lx : ly kept (0.25 : 0.22), to the patch's 0.1 mm rounding.
    assert cfg.geometry.half_wheelbase_m / cfg.geometry.half_track_m == pytest.approx(
        0.25 / 0.22, abs=1e-3
    )
    # No skid in this simulator: the lateral scale stays 1, so the patch leaves it out.
    assert cfg.geometry.lateral_scale == 1.0
    patch = yaml.safe_load(report.split("# config patch")[1].split("\n", 1)[1])
    assert set(patch) == {"geometry", "wheels"}
    assert set(patch["geometry"]) == {"half_wheelbase_m", "half_track_m"}
    # The two wrong wheels are in the patch.  A right one may be too: the patch writes every
    # scale that differs from the config's at its 4 decimals, and a true 1.0 fitted at 0.9999
    # (inside the 2e-3 above) is one; under load the wheel-speed noise made rear_left 0.9999
    # and front_right 1.0001 (CI, 2026-12-17).  Such an entry must be within that tolerance.
    assert {"front_left", "rear_right"} <= set(patch["wheels"])
    for wheel in set(patch["wheels"]) - {"front_left", "rear_right"}:
        assert patch["wheels"][wheel]["radius_scale"] == pytest.approx(1.0, abs=2e-3)
    # --write kept the input's comments and every other key.
    written = out.read_text(encoding="utf-8")
    source = host_config_path.read_text(encoding="utf-8")
    assert written.count("\n") == source.count("\n")
    assert "condition" in report
    assert "residual" in report


class _DeadReckoning(SimTruth):
    """The simulator's truth, plus dead reckoning of the host's model: each poll's encoder
    position deltas through T+ (kinematics_from_config) onto an SE(2) pose.  Displacements,
    not rates: a stalled process only makes one step longer, on the same arc."""

    def __init__(self, runner: SimRunner, drive: Drive[CanDriveHardware]) -> None:
        super().__init__(runner)
        self._drive = drive
        cfg = drive.loop.config
        self._kin = kinematics_from_config(cfg)
        self._per_rad = [
            cfg.wheels[w].direction / cfg.wheels[w].counts_per_wheel_rad for w in WHEEL_ORDER
        ]
        self._counts: list[int] | None = None
        self.pose = Pose2D.origin()

    def poll(self) -> None:
        super().poll()
        feedback = self._drive.hardware.snapshot().feedback
        if len(feedback) < 4:
            return
        counts = [feedback[w].position_counts for w in WHEEL_ORDER]
        if self._counts is not None:
            rot = [
                wrap_counts_delta(c, o) * k
                for c, o, k in zip(counts, self._counts, self._per_rad, strict=True)
            ]
            vx, vy, wz = self._kin.forward_array(np.array(rot))
            self.pose = integrate(self.pose, Twist(float(vx), float(vy), float(wz)), 1.0)
        self._counts = counts


def _course_error(cfg: RobotConfig, truth_cfg: RobotConfig) -> tuple[float, float, float, float]:
    """Drive a fixed course (straight, strafe, diagonal, turn, arc) through the host path on
    the simulated boards of ``truth_cfg``.  Returns the end position error against the truth of
    the host model's dead reckoning (m) and of the odometry filter (m), the dead reckoning's
    heading error (rad), and the truth's path length (m)."""
    course = [
        LegPlan("forward", Twist(0.5, 0.0, 0.0), 1.6, 0.8),
        LegPlan("strafe", Twist(0.0, 0.4, 0.0), 1.2, 0.5),
        LegPlan("diagonal", Twist(-0.3, -0.3, 0.0), 1.6, 0.7),
        LegPlan("turn", Twist(0.0, 0.0, 1.2), 1.3, 1.6),
        LegPlan("arc", Twist(0.4, 0.0, 0.6), 1.6, 0.6),
    ]
    with simulated_drive(cfg, truth_cfg) as (drive, runner):
        truth = _DeadReckoning(runner, drive)
        CalibrationRun(drive, truth).run(course)
        truth.poll()
        end = runner.truth()
        odom = drive.odometry.snapshot().pose
    dead = truth.pose
    dead_m = math.hypot(dead.x - end.pose.x, dead.y - end.pose.y)
    odom_m = math.hypot(odom.x - end.pose.x, odom.y - end.pose.y)
    dead_rad = abs(math.remainder(dead.theta - end.pose.theta, math.tau))
    return dead_m, odom_m, dead_rad, end.distance_m


def test_applying_the_patch_brings_the_course_error_below_half_a_percent(
    calibrated: tuple[Path, str], host_config_path: Path
) -> None:
    host = load_config(host_config_path)
    data = _tolerant(host)
    for wheel, scale in TRUE_SCALES.items():
        data["wheels"][wheel]["radius_scale"] = scale  # type: ignore[index]
    ratio = TRUE_LX_LY_M / 0.47
    geo = data["geometry"]
    assert isinstance(geo, dict)
    geo["half_wheelbase_m"] *= ratio
    geo["half_track_m"] *= ratio
    truth_cfg = parse_config(data)
    before_m, before_odom_m, before_rad, path_m = _course_error(host, truth_cfg)
    after_m, after_odom_m, after_rad, path_after_m = _course_error(
        load_config(calibrated[0]), truth_cfg
    )
    print(
        f"course {path_m:.2f} m, dead reckoning of the host's model: before "
        f"{before_m / path_m:.2%} ({math.degrees(before_rad):.2f} deg), after "
        f"{after_m / path_after_m:.3%} ({math.degrees(after_rad):.2f} deg); odometry filter: "
        f"before {before_odom_m / path_m:.2%}, after {after_odom_m / path_after_m:.3%}"
    )
    # Dead reckoning, not the filter: the criterion is about the geometry, and the filter's
    # error on this shared machine also follows its load (tests/runtime's clean-course test
    # fails under it on main too); the filter's numbers are printed.
    assert before_m / path_m > 0.01  # the wrong geometry is visible
    assert after_m / path_after_m < 0.005


def test_the_simulator_ignores_the_hosts_lateral_scale(robot_config: RobotConfig) -> None:
    # geometry.lateral_scale is the host's model of the floor; the simulated robot's truth must
    # not follow it, or a calibration on the simulator would fit its own assumption.
    from mecanum_drive.sim.robot import SimulatedRobot

    skewed = robot_config.replace(
        geometry=dataclasses.replace(robot_config.geometry, lateral_scale=0.88)
    )
    plain = SimulatedRobot(robot_config).kinematics.forward_matrix
    assert (SimulatedRobot(skewed).kinematics.forward_matrix == plain).all()


def test_calibrate_fits_the_simulators_lateral_skid(
    host_config_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(
        ["calibrate", "--config", str(host_config_path), "--sim-lateral-skid=0.12", *FAST]
    )
    out = capsys.readouterr().out
    assert status == EXIT_OK, out
    patch = yaml.safe_load(out.split("# config patch")[1].split("\n", 1)[1])
    # Strafing 12 % short: lateral_scale 0.88 (to the fit's noise, 0.5 %).
    assert patch["geometry"]["lateral_scale"] == pytest.approx(0.88, abs=5e-3)
