"""The command line: config check and kinematics, as a user runs them (real subprocesses)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import DEFAULT_CONFIG, REPO_ROOT


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mecanum_drive", *args],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=60,
        check=False,
    )


def test_console_script_is_installed() -> None:
    exe = Path(sys.executable).with_name("mecanum-drive")
    result = subprocess.run([str(exe), "--version"], capture_output=True, text=True, check=False)
    assert result.returncode == 0
    assert result.stdout.startswith("mecanum-drive ")


def test_config_check_valid_prints_resolved_config() -> None:
    result = run_cli("config", "check", str(DEFAULT_CONFIG))
    assert result.returncode == 0, result.stderr
    assert "valid" in result.stdout
    assert "wheel_radius_m: 0.0762" in result.stdout
    # Defaults are resolved: keys the file leaves out still print.
    assert "cmd_timeout_s: 0.5" in result.stdout


def test_config_check_json_resolves_defaults(tmp_path: Path) -> None:
    minimal = tmp_path / "min.yaml"
    minimal.write_text(
        "geometry: {wheel_radius_m: 0.05, half_wheelbase_m: 0.2, half_track_m: 0.2}\n"
        "wheels:\n"
        + "".join(
            f"  {name}: {{node_id: {i}}}\n"
            for i, name in enumerate(["front_left", "front_right", "rear_left", "rear_right"])
        )
    )
    result = run_cli("config", "check", "--json", str(minimal))
    assert result.returncode == 0, result.stderr
    resolved = json.loads(result.stdout[result.stdout.index("{") :])
    assert resolved["control"]["loop_hz"] == 100.0
    assert resolved["wheels"]["rear_right"]["gear_ratio"] == 1.0


def test_config_check_invalid_exits_78_with_every_message(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    text = DEFAULT_CONFIG.read_text().replace("wheel_radius_m: 0.0762", "wheel_radius_m: -1")
    text = text.replace("node_id: 3", "node_id: 99")
    bad.write_text(text)
    result = run_cli("config", "check", str(bad))
    assert result.returncode == 78
    assert "geometry.wheel_radius_m: got -1, expected a number > 0 and <= 1" in result.stderr
    assert "wheels.rear_right.node_id: got 99, expected an integer >= 0 and <= 15" in result.stderr
    assert "Traceback" not in result.stderr


def test_kinematics_inverse_json() -> None:
    result = run_cli("kinematics", "inverse", "--vx", "0.5", "--vy", "0.0", "--wz", "0.3", "--json")
    assert result.returncode == 0, result.stderr
    speeds = json.loads(result.stdout)
    assert list(speeds) == ["front_left", "front_right", "rear_left", "rear_right"]
    # r = 0.0762, lx + ly = 0.47: FL = (0.5 - 0.47 * 0.3) / 0.0762 = 4.7113...
    assert speeds["front_left"] == pytest.approx((0.5 - 0.47 * 0.3) / 0.0762)
    assert speeds["front_right"] == pytest.approx((0.5 + 0.47 * 0.3) / 0.0762)


def test_kinematics_forward_json_with_slip_residual() -> None:
    result = run_cli(
        "kinematics", "forward", "--fl", "1", "--fr", "1", "--rl", "1", "--rr", "1", "--json"
    )
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout)
    assert out["vx"] == pytest.approx(0.0762)
    assert out["vy"] == pytest.approx(0.0, abs=1e-12)
    assert out["wz"] == pytest.approx(0.0, abs=1e-12)
    assert out["slip_residual"] == pytest.approx(0.0, abs=1e-12)
    # Front wheels faster than rear: no rigid twist explains it; residual = |n . e| with
    # n = (1, 1, -1, -1)/2 and e = (1, 1, 0, 0): 1.
    slip = run_cli(
        "kinematics", "forward", "--fl", "2", "--fr", "2", "--rl", "1", "--rr", "1", "--json"
    )
    assert json.loads(slip.stdout)["slip_residual"] == pytest.approx(1.0)


def test_kinematics_uses_given_config(tmp_path: Path) -> None:
    cfg = tmp_path / "big.yaml"
    cfg.write_text(
        DEFAULT_CONFIG.read_text().replace("wheel_radius_m: 0.0762", "wheel_radius_m: 0.1")
    )
    result = run_cli("kinematics", "inverse", "--vx", "1", "--config", str(cfg), "--json")
    assert json.loads(result.stdout)["front_left"] == pytest.approx(10.0)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "abc", ""])
def test_kinematics_rejects_non_finite_arguments(bad: str) -> None:
    result = run_cli("kinematics", "inverse", "--vx", bad)
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "--vx" in lines[0]


def test_kinematics_bad_config_is_a_config_error(tmp_path: Path) -> None:
    result = run_cli("kinematics", "inverse", "--vx", "1", "--config", str(tmp_path / "none.yaml"))
    assert result.returncode == 78
    assert "cannot read" in result.stderr
