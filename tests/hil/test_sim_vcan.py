"""``mecanum-drive sim`` in its own process on a real SocketCAN vcan bus (marker ``vcan``).

Run by ``tools/hil`` with the rest of tests/hil (natively or in its VM); skipped where the channel
(``MECANUM_VCAN_CHANNEL``, default vcan0) is not usable, failed instead under
``MECANUM_HIL_REQUIRE=1`` or ``CI=true``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
import yaml

from tests.sim.test_sim_frames import (
    ARM,
    COMMAND_TIMEOUT,
    FAULT,
    board_control,
    is_feedback,
    is_status,
    parse_feedback,
    parse_status,
    wheel_command,
)

pytestmark = pytest.mark.vcan

REPO = Path(__file__).resolve().parents[2]
CHANNEL = os.environ.get("MECANUM_VCAN_CHANNEL", "vcan0")
#: Emulated guests (tools/hil's VM, qemu without KVM) are slow: generous waits, relaxed timing.
STARTUP_S = 300.0
WAIT_S = 60.0


def _required() -> bool:
    return os.environ.get("CI", "").lower() in {"true", "1"} or (
        os.environ.get("MECANUM_HIL_REQUIRE") == "1"
    )


@pytest.fixture
def host() -> Iterator[can.BusABC]:
    try:
        bus = can.Bus(interface="socketcan", channel=CHANNEL)
    except (OSError, can.CanError) as exc:
        if _required():
            pytest.fail(f"socketcan channel {CHANNEL!r} is not usable: {exc}")
        pytest.skip(f"socketcan channel {CHANNEL!r} is not usable: {exc}")
    with bus:
        yield bus


def test_sim_vcan_boards_in_another_process_speak_on_socketcan(
    host: can.BusABC, tmp_path: Path
) -> None:
    data = yaml.safe_load((REPO / "config" / "robot.yaml").read_text(encoding="utf-8"))
    data["firmware"].update(feedback_period_s=0.02, command_timeout_s=1.0)
    config = tmp_path / "robot.yaml"
    config.write_text(yaml.safe_dump(data), encoding="utf-8")
    log = tmp_path / "sim.log"
    with log.open("w") as stderr:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "mecanum_drive",
                "--log-level",
                "info",
                "sim",
                "--config",
                str(config),
                "--interface",
                "socketcan",
                "--channel",
                CHANNEL,
                "--truth-log",
                str(tmp_path / "truth.jsonl"),
            ],
            stderr=stderr,
            cwd=REPO,
        )
    try:
        nodes: set[int] = set()
        deadline = time.monotonic() + STARTUP_S
        while len(nodes) < 4 and time.monotonic() < deadline:
            msg = host.recv(0.1)
            if msg is not None and is_feedback(msg.arbitration_id):
                parse_feedback(msg.arbitration_id, bytes(msg.data))  # CRC and layout check
                nodes.add(msg.arbitration_id - 0x40)
        assert nodes == {0, 1, 2, 3}, log.read_text()
        # Arm node 1, drive it for a while, then stop sending: it must time out.
        host.send(_msg(board_control(ARM, 0, 1)))
        counter = 0
        moving = False
        deadline = time.monotonic() + WAIT_S
        next_send = time.monotonic()
        while not moving and time.monotonic() < deadline:
            if time.monotonic() >= next_send:
                host.send(_msg(wheel_command(1, 4.0, counter)))
                counter = (counter + 1) % 16
                next_send += 0.1
            msg = host.recv(0.005)
            if msg is not None and msg.arbitration_id == 0x41:
                fb = parse_feedback(msg.arbitration_id, bytes(msg.data))
                moving = fb.armed and abs(fb.velocity_radps - 4.0) < 0.1
        assert moving, log.read_text()
        timed_out = False
        deadline = time.monotonic() + WAIT_S
        while not timed_out and time.monotonic() < deadline:
            msg = host.recv(0.1)
            if msg is not None and msg.arbitration_id == 0x31 and is_status(0x31):
                st = parse_status(msg.arbitration_id, bytes(msg.data))
                timed_out = st.state == FAULT and st.faults == COMMAND_TIMEOUT
        assert timed_out, log.read_text()
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=WAIT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, log.read_text()
    assert (tmp_path / "truth.jsonl").stat().st_size > 0


def _msg(frame: tuple[int, bytes]) -> can.Message:
    return can.Message(arbitration_id=frame[0], data=frame[1], is_extended_id=False)
