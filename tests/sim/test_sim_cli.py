"""``mecanum-drive sim`` as a subprocess on a virtual bus: runs, logs the truth, stops cleanly."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "robot.yaml"
SCENARIO = REPO / "config" / "scenarios" / "wheel_slip.yaml"

pytestmark = pytest.mark.integration


def sim_command(*args: str, log_level: str | None = "info") -> list[str]:
    """``sim`` on the virtual channel cli-test (``args`` may name another bus: the last wins)."""
    return [
        sys.executable,
        "-m",
        "mecanum_drive",
        *(["--log-level", log_level] if log_level else []),
        "sim",
        "--config",
        str(CONFIG),
        "--interface",
        "virtual",
        "--channel",
        "cli-test",
        *args,
    ]


def test_sim_cli_runs_for_its_duration_and_writes_the_truth_log(tmp_path: Path) -> None:
    log = tmp_path / "truth.jsonl"
    started = time.monotonic()
    result = subprocess.run(
        sim_command("--duration", "0.6", "--truth-log", str(log), "--scenario", str(SCENARIO)),
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert time.monotonic() - started >= 0.6
    lines = [json.loads(line) for line in log.read_text(encoding="utf-8").splitlines()]
    assert 20 <= len(lines) <= 61  # 100 Hz for 0.6 s (fewer when the machine is loaded)
    times = [line["t"] for line in lines]
    assert times == sorted(times)
    assert times[-1] - times[0] == pytest.approx(0.6, abs=0.05)
    # Monotonic clock: comparable with this process's time.monotonic().
    assert started - 5.0 < times[0] < time.monotonic()
    first = lines[0]
    assert set(first) >= {"t", "elapsed_s", "pose", "twist", "wheels"}
    assert set(first["pose"]) == {"x", "y", "theta"}
    assert set(first["twist"]) == {"vx", "vy", "wz"}
    assert set(first["wheels"]) == {"front_left", "front_right", "rear_left", "rear_right"}
    assert first["wheels"]["front_left"]["state"] == "IDLE"
    assert "simulating 4 boards on virtual:cli-test" in result.stderr
    assert "stopped:" in result.stderr


@pytest.mark.parametrize(
    ("sig", "status"), [(signal.SIGTERM, 0), (signal.SIGINT, 130), (signal.SIGHUP, 0)]
)
def test_sim_cli_stops_cleanly_on_signals(tmp_path: Path, sig: signal.Signals, status: int) -> None:
    log = tmp_path / "truth.jsonl"
    proc = subprocess.Popen(
        sim_command("--truth-log", str(log)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            if log.exists() and log.stat().st_size > 0:
                break
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            time.sleep(0.05)
        time.sleep(1.2)  # about 100 truth lines
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == status, stderr
    assert "stopped:" in stderr
    assert "Traceback" not in stderr
    lines = log.read_text(encoding="utf-8").splitlines()
    assert len(lines) >= 100
    json.loads(lines[-1])  # the last line is complete


def test_sim_cli_rejects_a_bad_scenario_with_its_key_path(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "events:\n  - {at_s: 1, fault: slip, wheel: front_left, ground_fraction: 3}\n",
        encoding="utf-8",
    )
    result = subprocess.run(
        sim_command("--scenario", str(bad), "--duration", "0.1"),
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert result.returncode == 78
    assert "events[0].ground_fraction: got 3" in result.stderr


def test_sim_cli_rejects_a_non_positive_duration() -> None:
    result = subprocess.run(
        sim_command("--duration", "0"), capture_output=True, text=True, timeout=30, check=False
    )
    assert result.returncode == 2
    assert "expected a number > 0" in result.stderr


def test_sim_cli_bus_error_exits_1() -> None:
    # An interface python-can knows (an unknown one is refused at parse time, exit 2: the
    # bus options are python-can's can.cli ones) on a channel that does not exist.
    command = sim_command(
        "--interface", "socketcan", "--channel", "nosuchcan0", "--duration", "0.1", log_level=None
    )
    result = subprocess.run(command, capture_output=True, text=True, timeout=30, check=False)
    assert result.returncode == 1, result.stderr
    assert "cannot open CAN bus socketcan:nosuchcan0" in result.stderr
    assert "Traceback" not in result.stderr


def test_sim_cli_says_what_runs_where_at_the_default_level() -> None:
    from mecanum_drive import __version__

    command = sim_command("-c", "cli-start", "--duration", "0.2", log_level=None)
    result = subprocess.run(command, capture_output=True, text=True, timeout=30, check=False)
    assert result.returncode == 0, result.stderr
    assert (
        f"mecanum-drive {__version__} sim: robot 'mecanum-demo', simulating 4 boards on "
        "virtual:cli-start" in result.stderr
    )
