"""The command-line shell: exit statuses, one-line errors, global options, bus options, --help.

Each row of issue 13's CLI table that the shell owns has a test here, through
:func:`mecanum_drive.cli.shell.main` or a real subprocess, asserting the line and the status.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from firmware_proto.codec import default_codec
from firmware_proto.messages import FeedbackFlags, WheelFeedback
from mecanum_drive import __version__
from mecanum_drive.cli import kinematics_cmd
from mecanum_drive.cli.shell import EXIT_BROKEN_PIPE, build_parser, main
from mecanum_drive.errors import ConfigError, ConfigIssue, DriveError, UsageError
from tests.conftest import DEFAULT_CONFIG, REPO_ROOT
from tests.helpers import wait_for


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "mecanum_drive", *args]


def _run_into_a_closed_pipe(*args: str) -> subprocess.CompletedProcess[str]:
    """Run the CLI with stdout a pipe whose reader is gone: ``... | head`` once head exited."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        return subprocess.run(
            _cli(*args),
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO_ROOT,
            timeout=60,
            check=False,
        )
    finally:
        os.close(write_end)


def _stderr_lines(capsys: pytest.CaptureFixture[str]) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


# -- BrokenPipe: `replay drive.log | head` -------------------------------------------------------


@pytest.fixture
def drive_log(tmp_path: Path) -> Path:
    """A candump .log: four boards' WheelFeedback at 100 Hz for 2 s, node n at 0.5 n rad/s."""
    codec = default_codec()
    path = tmp_path / "drive.log"
    writer = can.io.CanutilsLogWriter(path, channel="can0")
    try:
        for tick in range(200):
            for node in range(4):
                frame_id, data = codec.encode(
                    WheelFeedback(
                        node, 40 * node * tick, 0.5 * node, FeedbackFlags.ARMED, tick % 16
                    )
                )
                writer.on_message_received(
                    can.Message(
                        timestamp=1_700_000_000.0 + 0.01 * tick,
                        arbitration_id=frame_id,
                        data=data,
                        is_extended_id=False,
                        is_rx=True,
                    )
                )
    finally:
        writer.stop()
    return path


def test_cli_replay_into_a_closed_pipe_exits_quietly(drive_log: Path) -> None:
    result = _run_into_a_closed_pipe("replay", str(drive_log))
    assert result.returncode == EXIT_BROKEN_PIPE == 141, result.stderr
    assert "Traceback" not in result.stderr
    assert "BrokenPipeError" not in result.stderr
    assert "Exception ignored" not in result.stderr


def test_cli_config_check_into_a_closed_pipe_exits_quietly() -> None:
    result = _run_into_a_closed_pipe("config", "check", str(DEFAULT_CONFIG))
    assert result.returncode == 141, result.stderr
    assert result.stderr == ""


# -- Bus options: python-can's can.cli arguments, validated ---------------------------------------


@pytest.mark.parametrize(
    ("argv", "bad"),
    [
        (["run", "--bitrate", "5"], "5"),
        (["monitor", "--bitrate", "-3"], "-3"),
        (["sim", "-b", "2000000"], "2000000"),
        (["jog", "--direct", "--bitrate", "abc"], "abc"),
    ],
)
def test_cli_bitrate_outside_the_config_range_is_a_usage_error(
    argv: list[str], bad: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    lines = _stderr_lines(capsys)
    assert len(lines) == 1, lines
    # The option, the bad value and the range of can.bitrate in the config.
    assert lines[0].startswith(f"mecanum-drive {argv[0]}: error: argument -b/--bitrate: ")
    assert f"got {bad!r}" in lines[0]
    assert "from 10000 to 1000000 bit/s" in lines[0]


def test_cli_unknown_interface_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["monitor", "-i", "nosuchinterface"])
    assert exc.value.code == 2
    lines = _stderr_lines(capsys)
    assert len(lines) == 1, lines
    assert "argument -i/--interface: invalid choice: 'nosuchinterface'" in lines[0]


def test_cli_bus_options_override_the_config_section() -> None:
    from mecanum_drive.cli.common import load_with_overrides

    args = build_parser().parse_args(["sim", "-i", "virtual", "-c", "x", "--bitrate", "250000"])
    cfg = load_with_overrides(args)
    assert (cfg.can.interface, cfg.can.channel, cfg.can.bitrate) == ("virtual", "x", 250_000)
    untouched = load_with_overrides(build_parser().parse_args(["sim"]))
    assert (untouched.can.interface, untouched.can.channel) == ("socketcan", "can0")


@pytest.mark.parametrize("option", [["--fd"], ["--bus-kwargs", "a=1"], ["--data-bitrate", "2"]])
def test_cli_run_refuses_bus_options_its_config_cannot_carry(
    option: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", "--simulate", *option]) == 2
    lines = _stderr_lines(capsys)
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"mecanum-drive: error: {option[0]}: ")
    assert "can: section" in lines[0]


def test_cli_monitor_honours_bus_kwargs(capsys: pytest.CaptureFixture[str]) -> None:
    # --bus-kwargs reaches can.Bus: python-can's virtual bus takes receive_own_messages.
    argv = ["monitor", "-i", "virtual", "-c", "kwargs-test", "--once", "--duration", "0.1"]
    assert main([*argv, "--bus-kwargs", "receive_own_messages=True"]) == 1  # a silent bus
    assert "no frame decoded on virtual:kwargs-test" in capsys.readouterr().err


# -- Global options, before and after the subcommand ---------------------------------------------


def test_cli_global_options_after_the_subcommand() -> None:
    parser = build_parser()
    after = parser.parse_args(
        ["run", "--simulate", "--log-level", "info", "--log-format", "json", "--debug"]
    )
    assert (after.log_level, after.log_format, after.debug) == ("info", "json", True)
    before = parser.parse_args(["--log-level", "error", "--debug", "run", "--simulate"])
    assert (before.log_level, before.debug) == ("error", True)
    nested = parser.parse_args(["config", "check", "x.yaml", "--log-level", "debug"])
    assert nested.log_level == "debug"


def test_cli_global_options_have_their_defaults_when_not_given() -> None:
    from mecanum_drive.cli.shell import global_options

    assert global_options(build_parser().parse_args(["run"])) == ("info", "logfmt", False)
    assert global_options(build_parser().parse_args(["kinematics", "inverse", "--vx", "1"])) == (
        "warning",
        "logfmt",
        False,
    )


# -- Errors: one place, one line ------------------------------------------------------------------


def _raise(exc: BaseException) -> object:
    def boom(*_args: object) -> object:
        raise exc

    return boom


@pytest.mark.parametrize(
    ("exc", "status", "line"),
    [
        (UsageError("--output: cannot write"), 2, "mecanum-drive: error: --output: cannot write"),
        (
            ConfigError([ConfigIssue("can.bitrate", "got 5")], "x.yaml"),
            78,
            "mecanum-drive: configuration error: x.yaml: can.bitrate: got 5",
        ),
        (DriveError("cannot open CAN bus"), 1, "mecanum-drive: error: cannot open CAN bus"),
        (KeyboardInterrupt(), 130, "mecanum-drive: interrupted"),
        (
            RuntimeError("boom"),
            1,
            "mecanum-drive: error: unexpected RuntimeError: boom "
            "(a bug; rerun with --debug for the traceback)",
        ),
    ],
)
def test_cli_errors_are_one_line_with_their_exit_status(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    exc: BaseException,
    status: int,
    line: str,
) -> None:
    monkeypatch.setattr(kinematics_cmd, "kinematics_from_config", _raise(exc))
    assert main(["kinematics", "inverse", "--vx", "1"]) == status
    assert _stderr_lines(capsys) == [line]


def test_cli_debug_adds_the_traceback(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(kinematics_cmd, "kinematics_from_config", _raise(RuntimeError("boom")))
    assert main(["kinematics", "inverse", "--vx", "1", "--debug"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):")
    assert "RuntimeError: boom" in err
    assert err.strip().splitlines()[-1] == "mecanum-drive: error: unexpected RuntimeError: boom"


def test_cli_config_error_with_several_problems_lists_each(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    issues = [ConfigIssue("a", "one"), ConfigIssue("b", "two")]
    monkeypatch.setattr(kinematics_cmd, "kinematics_from_config", _raise(ConfigError(issues, "f")))
    assert main(["kinematics", "inverse", "--vx", "1"]) == 78
    assert _stderr_lines(capsys) == [
        "mecanum-drive: configuration error: f: 2 problems:",
        "  a: one",
        "  b: two",
    ]


def test_cli_monitor_json_without_once_is_one_usage_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["monitor", "--json"]) == 2
    assert _stderr_lines(capsys) == ["mecanum-drive: error: --json and --strict need --once"]


# -- Startup line at the default level; --log-level after the subcommand --------------------------


@pytest.fixture
def short_tmp() -> Iterator[Path]:
    """A directory with a short path (AF_UNIX paths have 107 bytes at most)."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="md-cli-") as name:
        yield Path(name)


def _run_daemon_until_ready(socket_path: Path, *extra: str) -> tuple[int, str]:
    """``run --simulate`` until its socket exists, then SIGTERM; (exit status, stderr)."""
    proc = subprocess.Popen(
        _cli("run", "--simulate", "--socket", str(socket_path), *extra),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO_ROOT,
    )
    try:
        wait_for(
            lambda: socket_path.exists() or proc.poll() is not None,
            30.0,
            what="the daemon's socket",
        )
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, stderr


@pytest.mark.integration
def test_cli_run_simulate_says_what_runs_where_at_the_default_level(short_tmp: Path) -> None:
    socket_path = short_tmp / "d.sock"
    status, stderr = _run_daemon_until_ready(socket_path)
    assert status == 0, stderr
    start = [line for line in stderr.splitlines() if f"mecanum-drive {__version__} run:" in line]
    assert len(start) == 1, stderr
    assert "level=info" in start[0]
    assert "robot 'mecanum-demo'" in start[0]
    assert "bus virtual:mecanum-sim-" in start[0]
    assert f"socket {socket_path}" in start[0]
    assert "simulated firmware" in start[0]


@pytest.mark.integration
def test_cli_run_takes_log_options_after_the_subcommand(short_tmp: Path) -> None:
    socket_path = short_tmp / "d.sock"
    status, stderr = _run_daemon_until_ready(
        socket_path, "--log-format", "json", "--log-level", "info"
    )
    assert status == 0, stderr
    records = [json.loads(line) for line in stderr.splitlines()]
    assert any(r["msg"].startswith(f"mecanum-drive {__version__} run:") for r in records)
    quiet_status, quiet = _run_daemon_until_ready(socket_path, "--log-level", "error")
    assert quiet_status == 0, quiet
    assert quiet == ""


# -- --help is plain text -------------------------------------------------------------------------


def _all_parsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _all_parsers(sub)


_REST = re.compile(r":[a-z]+:`|``")


def test_cli_every_help_reads_as_plain_text() -> None:
    parsers = list(_all_parsers(build_parser()))
    progs = {p.prog for p in parsers}
    assert {"mecanum-drive monitor", "mecanum-drive sim-inject", "mecanum-drive run"} <= progs
    assert len(parsers) >= 12  # top, 8 commands, config check, kinematics inverse/forward
    for parser in parsers:
        text = parser.format_help()
        assert not _REST.search(text), f"{parser.prog} --help shows reST markup:\n{text}"


@pytest.mark.parametrize("command", ["monitor", "sim-inject"])
def test_cli_help_of_monitor_and_sim_inject_as_a_user_sees_it(command: str) -> None:
    result = subprocess.run(
        _cli(command, "--help"), capture_output=True, text=True, timeout=60, check=False
    )
    assert result.returncode == 0, result.stderr
    assert not _REST.search(result.stdout), result.stdout
    assert "global options" in result.stdout
