"""``mecanum-drive calibrate``'s options (each refused one named, nothing driven) and its
--write (the keys edited in place, comments kept)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from mecanum_drive.cli.calibrate_cmd import load_measurements, patch_yaml_text
from mecanum_drive.cli.shell import EXIT_USAGE, main
from mecanum_drive.errors import UsageError
from mecanum_drive.runtime.calibration import LEG_NAMES, parse_measurement
from tests.conftest import DEFAULT_CONFIG, REPO_ROOT


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--speed", "1.5"], "--speed"),  # above limits.vx.velocity_mps (1.0)
        (["--angular-speed", "3"], "--angular-speed"),  # above limits.wz.velocity_radps (2.0)
        (["--speed", "nan"], "--speed"),
        (["--distance", "-1"], "--distance"),
        (["--distance", "6"], "--distance"),
        (["--angle", "360"], "--angle"),
        (["--source", "measured", "--sim-lx-ly", "0.5"], "--sim-lx-ly"),
        (["--source", "sim", "--measured", "m.yaml"], "--measured"),
        (["--channel", "vcan0"], "--channel"),  # the simulated boards have their own bus
        (["--source", "imu", "--simulate"], "--source imu"),  # no IMU configured
        (["--sim-radius-scale", "middle=1.0"], "--sim-radius-scale"),
        (["--sim-radius-scale", "front_left"], "--sim-radius-scale"),
        (["--write", "/nonexistent-dir/x.yaml"], "--write"),
    ],
)
def test_calibrate_refuses_a_bad_option_by_name_before_driving(
    argv: list[str], named: str, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        status = main(["calibrate", *argv])
    except SystemExit as exc:  # argparse's own refusals (at parse time)
        status = int(exc.code or 0)
    err = capsys.readouterr().err
    assert status == EXIT_USAGE
    assert err.count("\n") == 1, err  # one line
    assert named in err
    assert "calibrate: leg" not in err  # nothing was driven


def test_measurements_file_is_validated_naming_the_leg(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    good = {leg: {"dx_m": 0.0, "dy_m": 0.0, "dtheta_deg": 90.0} for leg in LEG_NAMES}
    path.write_text(yaml.safe_dump(good), encoding="utf-8")
    got = load_measurements(path, LEG_NAMES)
    assert got["forward"].dtheta_rad == pytest.approx(math.pi / 2)
    bad = dict(good)
    del bad["strafe_left"]
    bad["rotate_cw"] = {"dx_m": 0.0, "dtheta_deg": 1.0}
    path.write_text(yaml.safe_dump(bad), encoding="utf-8")
    with pytest.raises(UsageError, match=r"missing leg.*strafe_left"):
        load_measurements(path, LEG_NAMES)
    bad["strafe_left"] = good["strafe_left"]
    path.write_text(yaml.safe_dump(bad), encoding="utf-8")
    with pytest.raises(UsageError, match="rotate_cw: give dx_m and dy_m together"):
        load_measurements(path, LEG_NAMES)
    bad["rotate_cw"] = {"dtheta_deg": "ninety"}
    path.write_text(yaml.safe_dump(bad), encoding="utf-8")
    with pytest.raises(UsageError, match=r"rotate_cw\.dtheta_deg"):
        load_measurements(path, LEG_NAMES)


def test_a_typed_measurement_is_three_numbers_or_an_angle() -> None:
    full = parse_measurement("1.002 -0.01 0.5\n")
    assert full is not None
    assert (full.dx_m, full.dy_m) == (1.002, -0.01)
    assert full.dtheta_rad == pytest.approx(math.radians(0.5))
    angle = parse_measurement("179.5")
    assert angle is not None
    assert angle.dx_m is None
    for bad in ("", "1 2", "a b c", "nan 0 0"):
        assert parse_measurement(bad) is None


def test_patch_edits_the_keys_in_place_keeping_comments() -> None:
    text = DEFAULT_CONFIG.read_text(encoding="utf-8")
    patch = {
        "geometry": {"half_wheelbase_m": 0.2625, "lateral_scale": 0.88},
        "wheels": {"rear_right": {"radius_scale": 0.9691}},
    }
    edited = patch_yaml_text(text, patch)
    assert edited is not None
    assert edited.count("\n") == text.count("\n")
    assert "  half_wheelbase_m: 0.2625    # lx: body centre to the axle line, along x\n" in edited
    data, before = yaml.safe_load(edited), yaml.safe_load(text)
    before["geometry"].update(patch["geometry"])
    before["wheels"]["rear_right"]["radius_scale"] = 0.9691
    assert data == before


def test_patch_adds_a_missing_key_to_its_section() -> None:
    text = "geometry:\n  wheel_radius_m: 0.05  # r\n  half_track_m: 0.2\n\nwheels:\n  x: 1\n"
    edited = patch_yaml_text(text, {"geometry": {"lateral_scale": 0.9}})
    assert edited is not None
    assert yaml.safe_load(edited)["geometry"] == {
        "wheel_radius_m": 0.05,
        "half_track_m": 0.2,
        "lateral_scale": 0.9,
    }
    # A one-line flow mapping is edited too; one over several lines is not (the caller then
    # writes plain YAML).
    one_line = patch_yaml_text("geometry: {half_track_m: 0.2}\n", {"geometry": {"x": 1}})
    assert one_line == "geometry: {half_track_m: 0.2, x: 1}\n"
    assert patch_yaml_text("geometry: {\n  half_track_m: 0.2}\n", {"geometry": {"x": 1}}) is None


def test_calibrate_writes_nothing_without_write(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # Refused after parsing (a bad option): no file appears anywhere under the working dir.
    monkeypatch.chdir(tmp_path)
    assert main(["calibrate", "--speed", "0.9", "--angle", "300"]) == EXIT_USAGE
    capsys.readouterr()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.integration
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_calibrate_stops_on_a_signal_during_a_leg(signum: signal.Signals) -> None:
    # A real process on the simulator: the signal arrives while the first leg drives; the
    # sequence ends (zero twist, DISARM, the drive stopped) and the command exits 130.
    proc = subprocess.Popen(
        [sys.executable, "-m", "mecanum_drive", "calibrate"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO_ROOT,
    )
    try:
        assert proc.stderr is not None
        for line in proc.stderr:
            if "leg 1/6 forward: vx=" in line:
                break
        else:
            pytest.fail(f"no first leg (exit {proc.wait()})")
        time.sleep(0.3)
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert "calibration fit" not in out


def test_a_fit_outside_the_configs_bounds_is_refused_in_one_line() -> None:
    import argparse

    from mecanum_drive.cli.calibrate_cmd import _check_patch
    from mecanum_drive.core.calibration import CalibrationError

    patch = {"wheels": {"front_left": {"radius_scale": 2.04}}}
    with pytest.raises(CalibrationError) as info:
        _check_patch(argparse.Namespace(config=DEFAULT_CONFIG), patch)
    assert "wheels.front_left.radius_scale: got 2.04" in str(info.value)
    assert "\n" not in str(info.value)
