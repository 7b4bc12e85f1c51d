"""``mecanum-drive monitor --once`` against a known traffic pattern on a python-can virtual bus."""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections.abc import Iterator

import can
import pytest

from firmware_proto.codec import default_codec
from firmware_proto.messages import (
    BoardState,
    FaultFlags,
    FeedbackFlags,
    WheelFeedback,
    WheelStatus,
)
from mecanum_drive.cli.shell import main
from mecanum_drive.monitor.listener import Listener, snapshot
from mecanum_drive.monitor.table import ERROR_ROW, BusTable, Severity

pytestmark = pytest.mark.integration

CODEC = default_codec()


def _frame(message: WheelFeedback | WheelStatus) -> can.Message:
    frame_id, data = CODEC.encode(message)
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


class Traffic(threading.Thread):
    """Boards 0..3: WheelFeedback at 100 Hz and WheelStatus at 10 Hz, in real time; node 2's
    status carries OVER_TEMPERATURE; every ``bad_every``-th status of node 1 has a broken CRC
    (at most ``max_bad`` of them); one error frame after ``error_after`` status rounds."""

    def __init__(self, channel: str, *, bad_every: int = 2, max_bad: int = 3) -> None:
        super().__init__(daemon=True)
        self.channel = channel
        self.stop = threading.Event()
        self.bad_every = bad_every
        self.max_bad = max_bad
        self.bad_sent = 0
        self.error_frames_sent = 0
        self.started_sending = threading.Event()

    def run(self) -> None:
        with can.Bus(interface="virtual", channel=self.channel) as bus:
            self.started_sending.set()
            next_s = time.monotonic()
            tick = 0
            while not self.stop.is_set():
                for node in range(4):
                    bus.send(
                        _frame(
                            WheelFeedback(
                                node, 100 * tick, 0.5 * node, FeedbackFlags.ARMED, tick % 16
                            )
                        )
                    )
                if tick % 10 == 0:
                    rnd = tick // 10
                    for node in range(4):
                        faults = FaultFlags.OVER_TEMPERATURE if node == 2 else FaultFlags(0)
                        frame = _frame(
                            WheelStatus(
                                node, BoardState.ARMED, faults, 24.0, 0.5, 30.0, 1, 0, 0, rnd % 16
                            )
                        )
                        if node == 1 and rnd % self.bad_every == 1 and self.bad_sent < self.max_bad:
                            frame.data[0] ^= 0x5A
                            self.bad_sent += 1
                        bus.send(frame)
                    if rnd == 4:
                        bus.send(can.Message(arbitration_id=0x40, is_error_frame=True, dlc=8))
                        self.error_frames_sent += 1
                tick += 1
                next_s += 0.01
                time.sleep(max(0.0, next_s - time.monotonic()))


@pytest.fixture
def channel() -> str:
    return f"monitor-test-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def traffic(channel: str) -> Iterator[Traffic]:
    sender = Traffic(channel)
    yield sender
    sender.stop.set()
    sender.join(5.0)


def test_monitor_listener_counts_a_known_pattern_exactly(channel: str, traffic: Traffic) -> None:
    # The listener's bus is open before the first frame is sent: nothing can be missed.
    with can.Bus(interface="virtual", channel=channel) as bus:
        listener = Listener(bus, BusTable(CODEC, window_s=10.0))
        traffic.start()
        time.sleep(1.2)  # >= 12 status rounds: all 3 bad CRCs and the error frame are out
        traffic.stop.set()
        traffic.join(5.0)
        rows = snapshot(listener, 0.2)  # drains what is queued
    by_key = {(r.name, r.node_id): r for r in rows}
    assert traffic.bad_sent == 3
    assert traffic.error_frames_sent == 1
    assert by_key[("WheelStatus", 1)].crc_errors == 3
    assert by_key[("WheelStatus", 0)].crc_errors == 0
    assert by_key[(ERROR_ROW, None)].frames == 1
    for node in range(4):
        fb = by_key[("WheelFeedback", node)]
        # Frames keep their send stamps, so the rate is right even when read in a burst.
        assert 70.0 < fb.rate_hz < 130.0, fb
        assert fb.signals["velocity_radps"] == pytest.approx(0.5 * node)
        assert fb.counter_repeats == 0
    assert 7.0 < by_key[("WheelStatus", 0)].rate_hz < 13.0
    assert by_key[("WheelStatus", 2)].severity is Severity.FAULT
    assert by_key[("WheelStatus", 2)].signals["faults"] == ["OVER_TEMPERATURE"]
    assert by_key[("WheelStatus", 3)].severity is not Severity.FAULT  # (stale by now)


def test_monitor_once_cli_prints_the_table(
    channel: str, traffic: Traffic, capsys: pytest.CaptureFixture[str]
) -> None:
    traffic.start()
    assert traffic.started_sending.wait(5.0)
    status = main(
        ["monitor", "--interface", "virtual", "--channel", channel, "--once", "--duration", "1.5"]
    )
    out = capsys.readouterr().out
    assert status == 0
    lines = out.splitlines()
    assert lines[0].startswith(f"bus virtual:{channel}: 1.5")
    rows = {tuple(line[3:].split()[:2]): line for line in lines[2:]}
    for node in range(4):
        line = rows[("WheelFeedback", str(node))]
        rate = float(line[3:].split()[3])
        assert 70.0 < rate < 130.0, line
        assert f"velocity_radps={0.5 * node:.3f}" in line
    assert rows[("WheelStatus", "2")].startswith("!!")
    assert "OVER_TEMPERATURE" in out
    assert "crc " in rows[("WheelStatus", "1")]  # >= 1 of the 3 bad CRCs fell in the window
    assert rows[("WheelStatus", "3")].startswith("  ")


def test_monitor_once_json_and_strict(
    channel: str, traffic: Traffic, capsys: pytest.CaptureFixture[str]
) -> None:
    traffic.start()
    assert traffic.started_sending.wait(5.0)
    args = ["monitor", "-i", "virtual", "-c", channel, "--once", "--duration", "0.5", "--json"]
    assert main(args) == 0
    data = json.loads(capsys.readouterr().out)
    names = {(r["name"], r["node_id"]) for r in data["rows"]}
    assert {("WheelFeedback", n) for n in range(4)} <= names
    # --strict: node 2's OVER_TEMPERATURE is a fault.
    assert main([*args, "--strict"]) == 1


def test_monitor_once_silent_bus_exits_1(channel: str, capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["monitor", "-i", "virtual", "-c", channel, "--once", "--duration", "0.2"])
    captured = capsys.readouterr()
    assert status == 1
    assert "(no frames received)" in captured.out
    assert "no frame decoded" in captured.err


def test_monitor_json_needs_once(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["monitor", "--json"]) == 2
