"""``mecanum-drive config check`` as a user meets it: one message per problem, exit status 78."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from mecanum_drive.cli.shell import EXIT_CONFIG, main
from tests.conftest import DEFAULT_CONFIG, REPO_ROOT


def _readme_example() -> list[str]:
    """The lines of the first code block of README.md's "Configuration" section."""
    text = (REPO_ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("\n## Configuration\n", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```\n(.*?)```", section, re.DOTALL)
    assert block, "README.md's Configuration section has no example block"
    return block.group(1).splitlines()


def test_config_check_non_utf8_file_is_a_config_error_naming_the_byte(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "latin1.yaml"
    # 'geometry:\n' is 10 bytes, '  # r' 5 more: the Latin-1 0xe9 is at offset 15, on line 2.
    bad.write_bytes(b"geometry:\n  # r\xe9glage\n")
    status = main(["config", "check", str(bad)])
    err = capsys.readouterr().err
    assert status == EXIT_CONFIG
    assert err.count("\n") == 1, err  # one line
    assert err.startswith(f"mecanum-drive: configuration error: {bad}: byte 15 (line 2): ")
    assert "not UTF-8" in err
    assert "Traceback" not in err


def test_config_check_readme_example_reports_exactly_its_two_problems(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    text = DEFAULT_CONFIG.read_text(encoding="utf-8")
    # The README's example: a typo in a required key and a node id used twice.
    text = text.replace("wheel_radius_m:", "wheel_radus_m:", 1).replace("node_id: 3", "node_id: 1")
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "robot.yaml").write_text(text, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    status = main(["config", "check", "config/robot.yaml"])
    err = capsys.readouterr().err
    assert status == EXIT_CONFIG
    assert err.splitlines() == [
        "mecanum-drive: configuration error: config/robot.yaml: 2 problems:",
        "  geometry.wheel_radus_m: unknown key; did you mean 'wheel_radius_m'? "
        "(allowed: wheel_radius_m, half_wheelbase_m, half_track_m, lateral_scale)",
        "  wheels.rear_right.node_id: got 1, already used by wheels.front_right; "
        "expected a node id unique to each board",
    ]
    # README.md shows what the command really prints.
    example = _readme_example()
    assert example[0] == "$ mecanum-drive config check config/robot.yaml"
    assert example[1:] == err.splitlines()


def _fake_ip(tmp_path: Path, output: str) -> Path:
    """An ``ip`` program that prints ``output`` (what ``ip -details link show`` would)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(parents=True)
    ip = bin_dir / "ip"
    ip.write_text(f"#!/bin/sh\ncat <<'OUT'\n{output}\nOUT\n", encoding="utf-8")
    ip.chmod(0o755)
    return bin_dir


CAN0_DETAILS = """3: can0: <NOARP,UP,LOWER_UP,ECHO> mtu 16 qdisc pfifo_fast state UP mode DEFAULT
    link/can  promiscuity 0 allmulti 0 minmtu 0 maxmtu 0
    can state ERROR-ACTIVE (berr-counter tx 0 rx 0) restart-ms {restart}
          bitrate 500000 sample-point 0.875"""


@pytest.mark.parametrize(("restart", "warned"), [(0, True), (100, False)])
def test_config_check_warns_when_restart_ms_is_0(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    restart: int,
    warned: bool,
) -> None:
    """A SocketCAN controller with restart-ms 0 stays bus-off for good: ``config check`` says
    so (config/robot.yaml's interface is socketcan on can0)."""
    bin_dir = _fake_ip(tmp_path, CAN0_DETAILS.format(restart=restart))
    monkeypatch.setenv("PATH", f"{bin_dir}:{os.environ['PATH']}")
    assert main(["config", "check", str(DEFAULT_CONFIG)]) == 0
    out = capsys.readouterr().out
    warning = "# WARNING: can0: restart-ms is 0: after a bus-off the controller stays off"
    assert (warning in out) is warned, out[:2000]


def test_restart_ms_is_read_from_ip_and_absent_on_vcan(tmp_path: Path) -> None:
    from mecanum_drive.bus.can_port import socketcan_restart_ms

    can0 = _fake_ip(tmp_path / "a", CAN0_DETAILS.format(restart=250)) / "ip"
    vcan0 = (
        _fake_ip(
            tmp_path / "b",
            "4: vcan0: <NOARP,UP,LOWER_UP> mtu 72 qdisc noqueue state UNKNOWN\n"
            "    link/can  promiscuity 0 allmulti 0 minmtu 0 maxmtu 0\n    vcan numtxqueues 1",
        )
        / "ip"
    )
    assert socketcan_restart_ms("can0", ip_command=[str(can0)]) == 250
    assert socketcan_restart_ms("vcan0", ip_command=[str(vcan0)]) is None
    assert socketcan_restart_ms("can0", ip_command=[str(tmp_path / "no-such-ip")]) is None
