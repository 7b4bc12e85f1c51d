"""Bus monitor live view and the simulated firmware's traffic (python-can virtual bus)."""

from __future__ import annotations

import io
import signal
import subprocess
import sys
import time
import uuid

import can
import pytest

from firmware_proto.codec import default_codec
from firmware_proto.messages import BoardState, FaultFlags, WheelStatus
from mecanum_drive.config import RobotConfig
from mecanum_drive.monitor.listener import Listener, run_live, snapshot
from mecanum_drive.monitor.table import BusTable, Severity

pytestmark = pytest.mark.integration


def test_monitor_live_redraws_in_place_and_colours_faults() -> None:
    channel = f"monitor-live-{uuid.uuid4().hex[:8]}"
    codec = default_codec()
    with (
        can.Bus(interface="virtual", channel=channel) as sender,
        can.Bus(interface="virtual", channel=channel) as bus,
    ):
        faulted = WheelStatus(1, BoardState.FAULT, FaultFlags.ENCODER_FAULT, 24, 0, 30, 1, 0, 0, 0)
        frame_id, data = codec.encode(faulted)
        sender.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
        out = io.StringIO()
        run_live(
            Listener(bus, BusTable(codec)),
            "virtual:x",
            out,
            refresh_hz=10.0,
            duration_s=0.35,
            ansi=True,
        )
    text = out.getvalue()
    assert text.startswith("\x1b[?25l\x1b[2J")  # cursor hidden, screen cleared once
    assert text.endswith("\x1b[?25h")  # and the cursor is back
    assert text.count("\x1b[H") >= 3  # redrawn in place, about 10 times a second
    assert "\x1b[41;97;1m!! WheelStatus" in text  # the fault in red
    assert "ENCODER_FAULT" in text


def test_monitor_live_without_a_terminal_prints_plain_tables() -> None:
    channel = f"monitor-plain-{uuid.uuid4().hex[:8]}"
    with can.Bus(interface="virtual", channel=channel) as bus:
        out = io.StringIO()
        run_live(
            Listener(bus, BusTable(default_codec())),
            "virtual:x",
            out,
            refresh_hz=5.0,
            duration_s=0.3,
            ansi=False,
        )
    text = out.getvalue()
    assert "\x1b" not in text
    assert text.count("(no frames yet)") + text.count("(no frames received)") >= 1


def test_monitor_reads_the_simulated_firmware(robot_config: RobotConfig) -> None:
    from mecanum_drive.sim.robot import SimulatedRobot
    from mecanum_drive.sim.runner import SimRunner

    channel = f"monitor-sim-{uuid.uuid4().hex[:8]}"
    with can.Bus(interface="virtual", channel=channel) as bus:
        listener = Listener(bus, BusTable(default_codec(), window_s=2.0))
        runner = SimRunner.open(SimulatedRobot(robot_config), interface="virtual", channel=channel)
        with runner:
            time.sleep(1.2)
            rows = snapshot(listener, 0.1)
            superseded = runner.stats.superseded_frames
    status = {r.node_id or 0: r for r in rows if r.name == "WheelStatus"}
    assert sorted(status) == [0, 1, 2, 3]  # the four boards of config/robot.yaml
    period = robot_config.firmware.status_period_s
    for row in status.values():
        # firmware.status_period_s = 0.1 s: 10 Hz (generous bounds).
        assert 0.6 / period < row.rate_hz < 1.4 / period, row
        assert row.signals["state"] == "IDLE"  # nobody armed them
        # No frame is refused.  A counter skip is allowed only where the simulator, woken more
        # than its max_backlog_s late on a loaded machine, sent only the newest frame of an id
        # (counted in superseded_frames): that was this test's "skip 1" under load.
        assert (row.crc_errors, row.length_errors, row.range_errors) == (0, 0, 0), row
        assert row.counter_repeats == 0, row
        assert row.counter_skips <= superseded, (row, superseded)
        assert row.severity is not Severity.FAULT


def test_monitor_once_logs_its_startup_line(capsys: pytest.CaptureFixture[str]) -> None:
    from mecanum_drive import __version__
    from mecanum_drive.cli.shell import main

    channel = f"monitor-start-{uuid.uuid4().hex[:8]}"
    assert main(["monitor", "-i", "virtual", "-c", channel, "--once", "--duration", "0.1"]) == 1
    err = capsys.readouterr().err
    # At the default level (info for the long-running commands), before the table.
    assert (
        f"mecanum-drive {__version__} monitor: robot 'mecanum-demo', bus virtual:{channel}, "
        "listening only, once for 0.1 s" in err
    )


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_monitor_live_stops_cleanly_on_signals(sig: signal.Signals) -> None:
    channel = f"monitor-sig-{uuid.uuid4().hex[:8]}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "mecanum_drive", "monitor", "-i", "virtual", "-c", channel],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        # Without a terminal the live view prints a plain table per refresh: it is running.
        assert proc.stdout.readline().startswith(f"bus virtual:{channel}")
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    assert "Traceback" not in stderr
