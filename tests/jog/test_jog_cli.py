"""``mecanum-drive jog`` / ``mecanum-jog`` command line: usage errors, overrides, light imports."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from mecanum_drive.cli.jog_cmd import _jog_config
from mecanum_drive.cli.shell import build_parser, main
from mecanum_drive.config import RobotConfig
from mecanum_drive.errors import ConfigError


def test_jog_cli_bus_options_need_direct(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["jog", "--interface", "virtual"]) == 2
    assert "need --direct" in capsys.readouterr().err


def test_jog_cli_needs_a_terminal(capsys: pytest.CaptureFixture[str]) -> None:
    # Under pytest stdin is not a terminal.
    assert main(["jog", "--socket", "/nonexistent.sock"]) == 2
    assert "run it in a terminal" in capsys.readouterr().err


def test_jog_cli_help_says_who_owns_the_bus(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["jog", "--help"])
    out = capsys.readouterr().out
    assert "Only one program may own the" in out
    assert "--direct" in out
    assert "teleop_twist_keyboard" in out


def _args(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(["jog", *argv])


def test_jog_cli_overrides_are_validated_like_the_file(robot_config: RobotConfig) -> None:
    cfg = _jog_config(robot_config, _args("--deadman-timeout", "1.2", "--keep-armed"))
    assert cfg.jog.deadman_timeout_s == 1.2
    assert cfg.jog.disarm_on_exit is False
    with pytest.raises(ConfigError, match=r"jog\.repeat_timeout_s"):
        _jog_config(robot_config, _args("--deadman-timeout", "0.2"))  # below repeat 0.3


def test_jog_cli_socket_mode_keeps_filterpy_and_scipy_off_the_import_path() -> None:
    # Importing filterpy pulls in scipy, about 1 s: the default (socket) mode must not pay it.
    code = (
        "import sys\n"
        "from mecanum_drive.cli.shell import build_parser\n"
        "from mecanum_drive.cli.common import load_with_overrides\n"
        "args = build_parser().parse_args(['jog', '--socket', '/x'])\n"
        "cfg = load_with_overrides(args)\n"
        "from mecanum_drive.jog.app import JogApp\n"
        "from mecanum_drive.jog.session import DaemonSession, daemon_answers\n"
        "import mecanum_drive.api.client\n"
        "print(sorted(m for m in ('filterpy', 'scipy') if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


def test_jog_cli_mecanum_jog_script_is_the_same_command(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from mecanum_drive.cli.jog_cmd import main as jog_main

    assert jog_main(["--interface", "virtual"]) == 2
    assert "need --direct" in capsys.readouterr().err
