"""The ``jog:`` configuration section: defaults, bounds and cross-field rules."""

from __future__ import annotations

from typing import Any

import pytest
import yaml

from mecanum_drive.config import RobotConfig, parse_config
from mecanum_drive.errors import ConfigError
from tests.conftest import DEFAULT_CONFIG


@pytest.fixture
def raw() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(DEFAULT_CONFIG.read_text())
    return data


def _issues(data: dict[str, Any]) -> list[str]:
    with pytest.raises(ConfigError) as info:
        parse_config(data, "test.yaml")
    return [str(issue) for issue in info.value.issues]


def test_jog_config_defaults_are_conservative(robot_config: RobotConfig) -> None:
    jog = robot_config.jog
    assert (jog.linear_speed_mps, jog.angular_speed_radps) == (0.2, 0.5)
    # Longer than the usual key-repeat delays (0.5 s; X's default 0.66 s): a hold never stutters.
    assert jog.deadman_timeout_s == 0.7
    assert jog.repeat_timeout_s == 0.3
    # The daemon's command timeout (0.5 s) sees at least 10 sends of a held key.
    assert robot_config.control.cmd_timeout_s * jog.send_hz >= 10


def test_jog_config_start_speed_above_the_ceiling_is_rejected(raw: dict[str, Any]) -> None:
    raw["jog"]["linear_speed_mps"] = 0.8
    issues = _issues(raw)
    assert any("jog.linear_speed_mps" in i and "max_linear_speed_mps (0.5)" in i for i in issues)


def test_jog_config_repeat_timeout_above_the_deadman_is_rejected(raw: dict[str, Any]) -> None:
    raw["jog"]["repeat_timeout_s"] = 1.0
    assert any("jog.repeat_timeout_s" in i for i in _issues(raw))


def test_jog_config_send_rate_must_beat_the_command_timeout(raw: dict[str, Any]) -> None:
    raw["jog"]["send_hz"] = 3.0  # a send every 0.33 s against cmd_timeout_s 0.5: too close
    issues = _issues(raw)
    assert any("jog.send_hz" in i and "4 Hz" in i for i in issues)


def test_jog_config_typo_gets_a_suggestion(raw: dict[str, Any]) -> None:
    raw["jog"]["deadman_timeout"] = 0.7
    assert any("did you mean 'deadman_timeout_s'" in i for i in _issues(raw))
