"""``mecanum-drive run``'s socket path as a user gets it wrong (issue 13's table): a ``--socket``
path that cannot be used is a usage error naming ``--socket`` (exit 2); a configured one stays a
configuration error (exit 78) that says how to get past it.  Real subprocesses: the daemon
installs its log format and signal handlers, which must not leak into the test process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from mecanum_drive.config import DaemonConfig
from mecanum_drive.daemon.server import bind_socket
from mecanum_drive.errors import ConfigError, UsageError
from tests.conftest import DEFAULT_CONFIG, REPO_ROOT

#: The directory of the default ``daemon.socket_path`` (systemd's RuntimeDirectory=).
DEFAULT_SOCKET_DIR = os.path.dirname(DaemonConfig().socket_path)


def run(*args: str) -> subprocess.CompletedProcess[str]:
    """``python -m mecanum_drive run --simulate ARGS``, output captured."""
    return subprocess.run(
        [sys.executable, "-m", "mecanum_drive", "run", "--simulate", *args],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=60,
        check=False,
    )


def config_with_socket(tmp_path: Path, socket_path: Path) -> Path:
    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    data["daemon"]["socket_path"] = str(socket_path)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def error_lines(result: subprocess.CompletedProcess[str]) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.startswith("mecanum-drive:")]


def test_run_socket_on_a_regular_file_is_a_usage_error(tmp_path: Path) -> None:
    regular = tmp_path / "notes.txt"
    regular.write_text("mine")
    result = run("--socket", str(regular))
    assert result.returncode == 2, result.stderr
    assert error_lines(result) == [
        f"mecanum-drive: error: --socket {str(regular)!r}: exists and is not a socket"
    ]
    assert "daemon.socket_path" not in result.stderr
    assert "Traceback" not in result.stderr
    assert regular.read_text() == "mine"


def test_run_socket_in_a_missing_directory_is_a_usage_error(tmp_path: Path) -> None:
    result = run("--socket", str(tmp_path / "missing" / "d.sock"))
    assert result.returncode == 2, result.stderr
    (line,) = error_lines(result)
    assert line.startswith("mecanum-drive: error: --socket ")
    assert "does not exist" in line
    assert "Traceback" not in result.stderr


def test_run_configured_socket_on_a_regular_file_stays_a_config_error(tmp_path: Path) -> None:
    regular = tmp_path / "notes.txt"
    regular.write_text("mine")
    result = run("--config", str(config_with_socket(tmp_path, regular)))
    assert result.returncode == 78, result.stderr
    assert "daemon.socket_path" in result.stderr
    assert "not a socket" in result.stderr
    assert "pass --socket PATH or set daemon.socket_path" in result.stderr
    assert "Traceback" not in result.stderr


def test_run_configured_socket_in_a_missing_directory_hints_at_socket(tmp_path: Path) -> None:
    result = run("--config", str(config_with_socket(tmp_path, tmp_path / "gone" / "d.sock")))
    assert result.returncode == 78, result.stderr
    assert f"daemon.socket_path: {str(tmp_path / 'gone' / 'd.sock')!r}: directory" in (
        result.stderr
    )
    assert "pass --socket PATH or set daemon.socket_path" in result.stderr


@pytest.mark.skipif(
    os.path.isdir(DEFAULT_SOCKET_DIR), reason=f"{DEFAULT_SOCKET_DIR} exists on this machine"
)
def test_run_without_socket_and_no_runtime_directory_hints_at_socket() -> None:
    # A user (or a container) without /run/mecanum-drive/: the packaged default cannot be bound.
    result = run()
    assert result.returncode == 78, result.stderr
    assert f"directory {DEFAULT_SOCKET_DIR!r} does not exist" in result.stderr
    assert "pass --socket PATH or set daemon.socket_path" in result.stderr
    assert "Traceback" not in result.stderr


def test_bind_without_permission_hints_at_socket_or_names_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # As a user who may not create files in the directory (as root nothing forbids it, so the
    # kernel's answer is played here).
    import socket

    def refuse(self: socket.socket, address: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(socket.socket, "bind", refuse)
    path = str(tmp_path / "d.sock")
    with pytest.raises(ConfigError) as config_error:
        bind_socket(path, DaemonConfig())
    (issue,) = config_error.value.issues
    assert issue.path == "daemon.socket_path"
    assert issue.message == (
        f"{path!r}: cannot create it: Permission denied; "
        "pass --socket PATH or set daemon.socket_path"
    )
    with pytest.raises(UsageError) as usage_error:
        bind_socket(path, DaemonConfig(), option="--socket")
    assert str(usage_error.value) == f"--socket {path!r}: cannot create it: Permission denied"
