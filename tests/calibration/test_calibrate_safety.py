"""The calibration sequence's safety and its truth sources on the simulated boards: zero and
DISARM on a stop request and on a fault, the drive disarmed while the user measures, the IMU."""

from __future__ import annotations

import dataclasses
import io
import math
from pathlib import Path

import pytest
import yaml

from mecanum_drive.cli.calibrate_cmd import SimTruth, simulated_drive
from mecanum_drive.cli.shell import EXIT_OK, main
from mecanum_drive.command.drive_state import DriveState
from mecanum_drive.config import RobotConfig, load_config, parse_config
from mecanum_drive.core.calibration import CalibrationError, LegMotion, fit_geometry
from mecanum_drive.core.wheels import Wheel
from mecanum_drive.runtime.calibration import (
    CalibrationRun,
    LegPlan,
    MeasuredTruth,
    plan_sequence,
    prior_geometry,
)
from mecanum_drive.sim.faults import LatchFault
from tests.calibration.test_calibrate_sim import TRUE_LX_LY_M, _tolerant
from tests.conftest import DEFAULT_CONFIG
from tests.helpers import wait_for

pytestmark = pytest.mark.integration


@pytest.fixture
def host() -> RobotConfig:
    return parse_config(_tolerant(load_config(DEFAULT_CONFIG)))


def _wrong(cfg: RobotConfig) -> RobotConfig:
    """The true robot: front_left 3 % large, lx + ly 5 % long."""
    data = cfg.to_dict()
    data["wheels"]["front_left"]["radius_scale"] = 1.03
    ratio = TRUE_LX_LY_M / 0.47
    data["geometry"]["half_wheelbase_m"] *= ratio
    data["geometry"]["half_track_m"] *= ratio
    return parse_config(data)


def _short(cfg: RobotConfig, legs: tuple[str, ...] | None = None) -> list[LegPlan]:
    kwargs = {} if legs is None else {"legs": legs}
    return plan_sequence(
        cfg,
        distance_m=0.3,
        speed_mps=0.5,
        angle_rad=math.radians(90),
        angular_speed_radps=1.5,
        **kwargs,
    )


def _stopped_and_disarmed(drive: object, runner: object) -> None:
    from mecanum_drive.runtime.drive import Drive
    from mecanum_drive.sim.runner import SimRunner

    assert isinstance(drive, Drive)
    assert isinstance(runner, SimRunner)
    wait_for(lambda: drive.loop.state is DriveState.DISABLED, 2.0, what="DISARM")
    wait_for(
        lambda: all(w.target_radps == 0.0 for w in runner.truth().wheels),
        2.0,
        what="zero targets on every board",
    )


def test_a_stop_request_ends_the_sequence_at_zero_and_disarmed(host: RobotConfig) -> None:
    polls = [0]

    def stop_after_a_while() -> bool:
        polls[0] += 1
        return polls[0] > 60  # well inside the first leg

    with simulated_drive(host, host) as (drive, runner):
        run = CalibrationRun(drive, SimTruth(runner), stop_requested=stop_after_a_while)
        with pytest.raises(KeyboardInterrupt):
            run.run(_short(host))
        _stopped_and_disarmed(drive, runner)


class _FaultDuringFirstLeg(SimTruth):
    def __init__(self, runner: object) -> None:
        super().__init__(runner)  # type: ignore[arg-type]
        self._injected = False

    def poll(self) -> None:
        if not self._injected:
            self._injected = True
            with self._runner.locked() as robot:
                robot.inject(LatchFault(Wheel.REAR_LEFT, "over_current"))
        super().poll()


def test_a_fault_during_a_leg_refuses_it_and_disarms(host: RobotConfig) -> None:
    with simulated_drive(host, host) as (drive, runner):
        run = CalibrationRun(drive, _FaultDuringFirstLeg(runner))
        with pytest.raises(CalibrationError, match=r"fault|left ACTIVE"):
            run.run(_short(host))
        wait_for(lambda: drive.loop.state is not DriveState.ACTIVE, 2.0, what="not ACTIVE")
        wait_for(
            lambda: all(w.target_radps == 0.0 for w in runner.truth().wheels),
            2.0,
            what="zero targets",
        )


class _Reader(io.StringIO):
    """stdin of a user who measures each leg exactly (the simulator's truth), and who is only
    asked while the drive is disarmed."""

    def __init__(self, sim: SimTruth, drive: object, prompts: list[str]) -> None:
        super().__init__()
        self._sim = sim
        self._drive = drive
        self.prompts = prompts
        self.asked_disarmed = 0

    def readline(self, size: int | None = -1) -> str:
        if self.prompts and "press Enter" in self.prompts[-1]:
            # Asked before the leg arms: the drive must not be ACTIVE yet.
            assert self._drive.loop.state is not DriveState.ACTIVE  # type: ignore[attr-defined]
            return "\n"
        state = wait_for(
            lambda: self._drive.loop.state is DriveState.DISABLED,  # type: ignore[attr-defined]
            2.0,
        )
        self.asked_disarmed += bool(state)
        m = self._sim.end(None)  # type: ignore[arg-type]
        assert m.dx_m is not None
        assert m.dy_m is not None
        return f"{m.dx_m!r} {m.dy_m!r} {math.degrees(m.dtheta_rad)!r}\n"


class _UserAtTheSimulator:
    asks_user = True

    def __init__(self, sim: SimTruth, measured: MeasuredTruth) -> None:
        self._sim = sim
        self._measured = measured

    def begin(self, leg: LegPlan) -> None:
        self._sim.begin(leg)
        self._measured.begin(leg)

    def poll(self) -> None:
        self._sim.poll()

    def end(self, leg: LegPlan) -> LegMotion:
        return self._measured.end(leg)


def test_measured_source_asks_while_disarmed_and_fits(host: RobotConfig) -> None:
    prompts: list[str] = []
    with simulated_drive(host, _wrong(host)) as (drive, runner):
        sim = SimTruth(runner)
        reader = _Reader(sim, drive, prompts)
        truth = _UserAtTheSimulator(sim, MeasuredTruth(None, reader, prompts.append))
        legs = CalibrationRun(drive, truth).run(_short(host))
        _stopped_and_disarmed(drive, runner)
    assert reader.asked_disarmed == 6
    assert any("DX_M DY_M DTHETA_DEG" in p for p in prompts)
    fit = fit_geometry(legs, prior_geometry(host))
    # The rates-vs-ground weighting of the simulator's truth (test_calibrate_sim.py) and the
    # short legs: 0.2 % and 0.5 %.
    assert fit.geometry.radius_scales[0] == pytest.approx(1.03, abs=2e-3)
    assert fit.geometry.lx_plus_ly_m == pytest.approx(TRUE_LX_LY_M, rel=5e-3)


def test_imu_source_fits_lx_plus_ly_on_the_simulator(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _tolerant(load_config(DEFAULT_CONFIG))
    data["firmware"]["imu_period_s"] = 0.01  # type: ignore[index]
    path = tmp_path / "imu.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    status = main(
        [
            "calibrate",
            "--config",
            str(path),
            "--source",
            "imu",
            "--simulate",
            f"--sim-lx-ly={TRUE_LX_LY_M}",
            "--angle",
            "120",
            "--angular-speed",
            "1.5",
        ]
    )
    out = capsys.readouterr().out
    assert status == EXIT_OK, out
    patch = yaml.safe_load(out.split("# config patch")[1].split("\n", 1)[1])
    assert set(patch) == {"geometry"}  # yaw only: nothing else is fitted
    fitted = patch["geometry"]["half_wheelbase_m"] + patch["geometry"]["half_track_m"]
    # The IMU's noise (0.002 rad/s) and its 10 ms samples taken as steps over 2 x 2.1 rad:
    # well under 1 %.
    assert fitted == pytest.approx(TRUE_LX_LY_M, rel=1e-2)


def test_sim_truth_config_must_have_the_same_boards(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = load_config(DEFAULT_CONFIG).to_dict()
    data["wheels"]["rear_left"]["node_id"] = 9
    path = tmp_path / "truth.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    status = main(["calibrate", "--sim-truth-config", str(path)])
    err = capsys.readouterr().err
    assert status == 2
    assert "wheels.rear_left" in err


def test_plan_never_exceeds_the_configured_limits(host: RobotConfig) -> None:
    limits = dataclasses.replace(
        host.limits, vy=dataclasses.replace(host.limits.vy, velocity_mps=0.2)
    )
    cfg = host.replace(limits=limits)
    with pytest.raises(CalibrationError, match="--speed"):
        plan_sequence(
            cfg, distance_m=1.0, speed_mps=0.3, angle_rad=math.pi, angular_speed_radps=0.8
        )


def test_measured_source_on_a_configured_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The hardware path: the command opens the bus the options name (-i/-c, as run does) and
    # wires the drive there; here the simulated boards answer on that virtual channel.  The
    # measurements are the nominal legs (the true robot is the configured one), so the fit is
    # close to the configuration.
    import uuid

    from mecanum_drive.sim.robot import SimulatedRobot
    from mecanum_drive.sim.runner import SimRunner

    cfg = parse_config(_tolerant(load_config(DEFAULT_CONFIG)))
    config_path = tmp_path / "robot.yaml"
    config_path.write_text(yaml.safe_dump(cfg.to_dict()), encoding="utf-8")
    measured = {
        "forward": {"dx_m": 0.5, "dy_m": 0.0, "dtheta_deg": 0.0},
        "back": {"dx_m": -0.5, "dy_m": 0.0, "dtheta_deg": 0.0},
        "strafe_left": {"dx_m": 0.0, "dy_m": 0.5, "dtheta_deg": 0.0},
        "strafe_right": {"dx_m": 0.0, "dy_m": -0.5, "dtheta_deg": 0.0},
        "rotate_ccw": {"dtheta_deg": 120.0},
        "rotate_cw": {"dtheta_deg": -120.0},
    }
    measured_path = tmp_path / "measured.yaml"
    measured_path.write_text(yaml.safe_dump(measured), encoding="utf-8")
    channel = f"calibrate-test-{uuid.uuid4().hex[:8]}"
    robot = SimulatedRobot(cfg.replace(can=dataclasses.replace(cfg.can, channel=channel)))
    with SimRunner.open(robot, interface="virtual", channel=channel):
        status = main(
            [
                "calibrate",
                "--config",
                str(config_path),
                "--source",
                "measured",
                "--measured",
                str(measured_path),
                "-i",
                "virtual",
                "-c",
                channel,
                "--distance",
                "0.5",
                "--speed",
                "0.5",
                "--angle",
                "120",
                "--angular-speed",
                "1.5",
            ]
        )
    captured = capsys.readouterr()
    assert status == EXIT_OK, captured.err
    assert f"legs on virtual:{channel}, truth from measured" in captured.err
    assert "calibration fit: 6 legs, truth from measured" in captured.out
