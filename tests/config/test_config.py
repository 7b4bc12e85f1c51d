"""Configuration loading: the default file, and errors that name key, value and expectation."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
import yaml

from mecanum_drive.config import RobotConfig, load_config, parse_config
from mecanum_drive.core.wheels import Wheel
from mecanum_drive.errors import ConfigError
from tests.conftest import DEFAULT_CONFIG


@pytest.fixture
def raw() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(DEFAULT_CONFIG.read_text())
    return copy.deepcopy(data)


def issues_of(data: object) -> list[str]:
    with pytest.raises(ConfigError) as info:
        parse_config(data, "test.yaml")
    return [str(issue) for issue in info.value.issues]


def test_default_config_is_valid_and_documented(robot_config: RobotConfig) -> None:
    assert robot_config.geometry.wheel_radius_m == 0.0762
    assert robot_config.wheels[Wheel.REAR_RIGHT].node_id == 3
    assert robot_config.control.loop_hz == 100.0
    assert robot_config.limits.vx.jerk_mps3 is None
    # Every key of the schema appears in the documented default file.
    text = DEFAULT_CONFIG.read_text()

    def keys(obj: object) -> list[str]:
        if isinstance(obj, dict):
            return [k for k, v in obj.items() for k in [k, *keys(v)]]
        return []

    for key in keys(robot_config.to_dict()):
        assert f"{key}:" in text, f"config/robot.yaml does not document {key!r}"


def test_packaged_default_is_the_repo_file() -> None:
    import mecanum_drive.config as config_module

    # mecanum_drive/config/ is a package: the packaged copy is mecanum_drive/data/robot.yaml.
    packaged = Path(config_module.__file__).parent.parent / "data" / "robot.yaml"
    assert packaged.read_text() == DEFAULT_CONFIG.read_text()


def test_typo_key_is_rejected_with_suggestion(raw: dict[str, Any]) -> None:
    raw["geometry"]["wheel_radus_m"] = raw["geometry"].pop("wheel_radius_m")
    issues = issues_of(raw)
    assert any(
        i.startswith("geometry.wheel_radus_m: unknown key; did you mean 'wheel_radius_m'?")
        for i in issues
    ), issues
    # The typo stands for the missing key: one problem, not a second "missing required key".
    assert not any(i.startswith("geometry.wheel_radius_m:") for i in issues), issues
    assert len(issues) == 1, issues


def test_negative_radius_names_key_value_and_expectation(raw: dict[str, Any]) -> None:
    raw["geometry"]["wheel_radius_m"] = -0.05
    assert issues_of(raw) == ["geometry.wheel_radius_m: got -0.05, expected a number > 0 and <= 1"]


def test_wrong_type_is_rejected(raw: dict[str, Any]) -> None:
    raw["control"]["loop_hz"] = "fast"
    raw["wheels"]["front_left"]["node_id"] = 1.5
    raw["control"]["gc_freeze"] = "yes"
    issues = issues_of(raw)
    assert "control.loop_hz: got 'fast' (str), expected a number >= 10 and <= 1000" in issues
    assert (
        "wheels.front_left.node_id: got 1.5 (float), expected an integer >= 0 and <= 15" in issues
    )
    assert "control.gc_freeze: got 'yes' (str), expected true or false" in issues


def test_missing_wheel_is_rejected(raw: dict[str, Any]) -> None:
    del raw["wheels"]["rear_left"]
    assert issues_of(raw) == ["wheels.rear_left: missing required key (a mapping)"]


def test_duplicate_node_id_names_both_wheels(raw: dict[str, Any]) -> None:
    raw["wheels"]["rear_right"]["node_id"] = 1
    assert issues_of(raw) == [
        "wheels.rear_right.node_id: got 1, already used by wheels.front_right; "
        "expected a node id unique to each board"
    ]


def test_several_problems_are_reported_together(raw: dict[str, Any]) -> None:
    raw["geometry"]["half_track_m"] = 0
    raw["wheels"]["front_left"]["direction"] = 2
    raw["can"]["bitrate"] = 5
    raw["limits"]["wz"]["jerk"] = 3.0
    issues = issues_of(raw)
    assert len(issues) == 4, issues
    assert "wheels.front_left.direction: got 2 (int), expected one of 1, -1" in issues
    assert any(
        i.startswith("limits.wz.jerk: unknown key; did you mean 'jerk_radps3'?") for i in issues
    )


def test_nan_and_inf_are_rejected(raw: dict[str, Any]) -> None:
    raw["control"]["cmd_timeout_s"] = float("nan")
    raw["limits"]["vx"]["velocity_mps"] = float("inf")
    issues = issues_of(raw)
    assert any(
        i.startswith("control.cmd_timeout_s: got nan, expected a finite number") for i in issues
    )
    assert any(
        i.startswith("limits.vx.velocity_mps: got inf, expected a finite number") for i in issues
    )


def test_null_turns_a_limit_off(raw: dict[str, Any]) -> None:
    raw["limits"]["vx"]["acceleration_mps2"] = None
    cfg = parse_config(raw)
    assert cfg.limits.vx.acceleration_mps2 is None


def test_jerk_without_acceleration_is_rejected(raw: dict[str, Any]) -> None:
    raw["limits"]["vy"]["acceleration_mps2"] = None
    raw["limits"]["vy"]["jerk_mps3"] = 5.0
    assert issues_of(raw) == [
        "limits.vy.jerk_mps3: got 5 with acceleration_mps2 off; expected an acceleration limit "
        "whenever jerk is limited"
    ]


def test_status_timeout_must_exceed_status_period(raw: dict[str, Any]) -> None:
    raw["health"]["status_timeout_s"] = 0.1
    issues = issues_of(raw)
    assert issues[0].startswith("health.status_timeout_s: got 0.1, expected more than")


def test_top_level_must_be_a_mapping() -> None:
    assert issues_of([1, 2]) == ["<top>: got [1, 2] (list), expected a mapping of keys"]
    assert issues_of(None) == [
        "geometry: missing required key (a mapping)",
        "wheels: missing required key (a mapping)",
    ]


def test_yaml_syntax_error_and_duplicate_keys(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("geometry: {wheel_radius_m: 0.1\n")
    with pytest.raises(ConfigError, match="line 2"):
        load_config(bad)
    dup = tmp_path / "dup.yaml"
    dup.write_text(DEFAULT_CONFIG.read_text() + "\ncontrol: {loop_hz: 200}\n")
    with pytest.raises(ConfigError, match="duplicate key 'control'"):
        load_config(dup)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.yaml")


def test_supervision_defaults_derive_from_the_firmware_periods(raw: dict[str, Any]) -> None:
    """Issue 14: supervision.* periods default to firmware.*_period_s; a key left out of a
    stream keeps that stream's own default (the status has its own)."""
    raw["firmware"]["feedback_period_s"] = 0.005
    raw["supervision"] = {"status": {"tolerance": 0.4}}
    cfg = parse_config(raw, "test.yaml")
    from mecanum_drive.command.supervision import StreamKind, Supervisor

    sup = Supervisor.from_config(cfg)
    assert sup.rule((StreamKind.FEEDBACK, Wheel.FRONT_LEFT)).period_s == 0.005
    status = sup.rule((StreamKind.STATUS, Wheel.FRONT_LEFT))
    assert (status.period_s, status.tolerance, status.miss_budget, status.window_frames) == (
        0.1,
        0.4,
        1,
        8,
    )


def test_supervision_cross_field_rules_name_the_keys(raw: dict[str, Any]) -> None:
    raw["supervision"] = {
        "feedback": {"miss_budget": 30},  # (1 + 0.5 + 30) x 10 ms > 0.2 s: never first
        "status": {"window_frames": 4, "max_window_errors": 4},
        "imu": {"period_s": 0.02},  # no IMU on the bus
        "transmit_window_s": 0.015,  # under two control periods
    }
    issues = issues_of(raw)
    assert issues == [
        "supervision.status.max_window_errors: got 4, expected fewer than window_frames (4)",
        "supervision.feedback.miss_budget: got 30: a silent board is declared after (1 + "
        "tolerance + miss_budget) periods = 0.315 s, expected less than "
        "health.feedback_timeout_s (0.2), the absolute limit behind it",
        "supervision.imu.period_s: got 0.02 with firmware.imu_period_s null; expected null "
        "unless an IMU is on the bus",
        "supervision.transmit_window_s: got 0.015, expected at least two control periods (0.02 s)",
    ]


# odometry.max_update_hz (the odometry feed's rate, tests/odometry/test_feed.py)


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (0, "odometry.max_update_hz: got 0, expected a number >= 10 and <= 1000"),
        (5000.0, "odometry.max_update_hz: got 5000.0, expected a number >= 10 and <= 1000"),
        ("fast", "odometry.max_update_hz: got 'fast' (str), expected a number >= 10 and <= 1000"),
    ],
)
def test_max_update_hz_out_of_range_is_named(
    raw: dict[str, Any], value: object, expected: str
) -> None:
    raw["odometry"]["max_update_hz"] = value
    assert issues_of(raw) == [expected]


def test_max_update_hz_slower_than_the_sample_interval_is_a_conflict(
    raw: dict[str, Any],
) -> None:
    # An update every 0.1 s would give each wheel a 0.1 s interval: re-synchronised, not fused.
    raw["odometry"]["max_update_hz"] = 10.0
    raw["odometry"]["max_sample_interval_s"] = 0.1
    issues = issues_of(raw)
    assert len(issues) == 1, issues
    assert issues[0].startswith(
        "odometry.max_update_hz: got 10, expected more than 1 / max_sample_interval_s (10 Hz)"
    ), issues
