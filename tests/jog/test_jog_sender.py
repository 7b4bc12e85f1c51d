"""Jog sender thread: a held key is re-sent at a steady rate, a stop goes out at once."""

from __future__ import annotations

import itertools
import threading
import time

import pytest

from mecanum_drive.config import JogConfig, LimitsConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.jog.command import JogCommand
from mecanum_drive.jog.deadman import Deadman
from mecanum_drive.jog.keymap import Speeds, speed_range
from mecanum_drive.jog.sender import CommandSender
from mecanum_drive.jog.session import SessionError

pytestmark = pytest.mark.integration


class RecordingSession:
    description = "recording"

    def __init__(self) -> None:
        self.sent: list[tuple[float, float]] = []  # (monotonic time, vx)
        self.commands: list[str] = []
        self.fail = False

    def set_twist(self, twist: Twist) -> None:
        if self.fail:
            raise SessionError("refused")
        self.sent.append((time.monotonic(), twist.vx))

    def estop(self) -> None:
        self.commands.append("estop")


class Jog:
    """A JogCommand behind a lock, as the app holds it."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.command = JogCommand(
            Speeds(0.2, 0.5), speed_range(JogConfig(), LimitsConfig()), Deadman(0.7, 0.3)
        )

    def key(self, key: str) -> None:
        with self.lock:
            self.command.key(key, time.monotonic())

    def source(self, now_s: float) -> tuple[Twist, float | None]:
        with self.lock:
            return self.command.twist(now_s), self.command.expires_s()


def test_jog_sender_holds_a_steady_twist_and_stops_on_release() -> None:
    session = RecordingSession()
    jog = Jog()
    sender = CommandSender(session, jog.source, send_hz=20.0)  # type: ignore[arg-type]
    sender.start()
    try:
        start = time.monotonic()
        while time.monotonic() - start < 1.0:  # a held key at ~30 Hz
            jog.key("i")
            sender.kick()
            time.sleep(1 / 30)
        released = time.monotonic()
        time.sleep(0.6)
    finally:
        sender.stop()
    during = [(t, vx) for t, vx in session.sent if start + 0.05 < t < released]
    assert during, session.sent
    assert all(vx == 0.2 for _, vx in during), during  # no stutter
    # Re-sent steadily: at least the 20 Hz schedule (kicks add more).
    assert len(during) >= 15
    gaps = [b - a for (a, _), (b, _) in itertools.pairwise(during)]
    assert max(gaps) < 0.1
    first_zero = next(t for t, vx in session.sent if t > released and vx == 0.0)
    # repeat_timeout_s 0.3 after the last key; the sender wakes at the lapse itself.
    assert first_zero - released < 0.45
    assert session.sent[-1][1] == 0.0


def test_jog_sender_sends_a_stop_at_once_and_runs_commands() -> None:
    session = RecordingSession()
    jog = Jog()
    sender = CommandSender(session, jog.source, send_hz=2.0)  # type: ignore[arg-type]
    sender.start()
    try:
        jog.key("i")
        sender.kick()
        time.sleep(0.2)
        jog.key(" ")
        stopped = time.monotonic()
        sender.kick()
        sender.submit("e-stop", session.estop)
        time.sleep(0.2)
    finally:
        sender.stop()
    zero = next(t for t, vx in session.sent if t >= stopped and vx == 0.0)
    assert zero - stopped < 0.1  # not the 0.5 s tick of 2 Hz
    assert session.commands == ["estop"]


def test_jog_sender_counts_failures() -> None:
    session = RecordingSession()
    session.fail = True
    sender = CommandSender(session, lambda now: (Twist.zero(), None), send_hz=50.0)  # type: ignore[arg-type]
    sender.start()
    time.sleep(0.2)
    sender.stop()
    stats = sender.stats()
    assert stats.sends == 0
    assert stats.send_errors >= 3
    assert stats.send_error == "refused"
