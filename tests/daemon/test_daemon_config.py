"""The ``daemon:`` section: documented defaults, and every bad value reported with its key path."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from mecanum_drive.config import RobotConfig, parse_config
from mecanum_drive.errors import ConfigError

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "config" / "robot.yaml"


def _with_daemon(**keys: Any) -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(DEFAULT_CONFIG.read_text())
    data["daemon"].update(keys)
    return data


def test_daemon_defaults(robot_config: RobotConfig) -> None:
    daemon = robot_config.daemon
    assert daemon.socket_path == "/run/mecanum-drive/drive.sock"
    assert daemon.socket_mode == "0660"
    assert daemon.socket_mode_bits == 0o660
    assert daemon.socket_group is None
    assert daemon.telemetry_hz == 20.0
    # The section may be left out entirely.
    data = _with_daemon()
    del data["daemon"]
    assert parse_config(data).daemon == daemon


@pytest.mark.parametrize(
    ("keys", "path", "words"),
    [
        ({"socket_mode": "999"}, "daemon.socket_mode", "octal"),
        ({"socket_mode": "0o660"}, "daemon.socket_mode", "octal"),
        ({"socket_mode": "1777"}, "daemon.socket_mode", "octal"),
        ({"socket_mode": "0460"}, "daemon.socket_mode", "owner"),
        ({"socket_mode": 432}, "daemon.socket_mode", "string"),  # unquoted 0660 in YAML 1.1
        ({"socket_path": "drive.sock"}, "daemon.socket_path", "absolute"),
        ({"socket_path": "/" + "x" * 120}, "daemon.socket_path", "107"),
        ({"socket_group": ""}, "daemon.socket_group", "string"),
        ({"telemetry_hz": 0}, "daemon.telemetry_hz", "> 0"),
        ({"telemetry_hz": 500.0}, "daemon.telemetry_hz", "<= 200"),
        ({"max_clients": 0}, "daemon.max_clients", ">= 1"),
        ({"client_rate_hz": -1.0}, "daemon.client_rate_hz", "> 0"),
        ({"tcp_port": 8080}, "daemon.tcp_port", "unknown key"),
    ],
)
def test_daemon_bad_values_name_the_key(keys: dict[str, Any], path: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(_with_daemon(**keys))
    paths = [issue.path for issue in info.value.issues]
    assert path in paths, paths
    message = next(issue.message for issue in info.value.issues if issue.path == path)
    assert words in message
