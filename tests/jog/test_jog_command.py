"""Jog command state: keys at explicit times in, the twist to send out."""

from __future__ import annotations

import pytest

from mecanum_drive.config import JogConfig, LimitsConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.jog.command import JogCommand
from mecanum_drive.jog.deadman import Deadman
from mecanum_drive.jog.keymap import Command, Speeds, speed_range


@pytest.fixture
def jog() -> JogCommand:
    bounds = speed_range(JogConfig(), LimitsConfig())
    return JogCommand(Speeds(0.2, 0.5), bounds, Deadman(0.7, 0.3))


def test_jog_command_motion_key_holds_then_lapses(jog: JogCommand) -> None:
    assert jog.key("i", 0.0) is None
    assert jog.twist(0.0) == Twist(0.2, 0.0, 0.0)
    assert jog.twist(0.69) == Twist(0.2, 0.0, 0.0)
    assert jog.twist(0.71) == Twist.zero()
    assert jog.view(0.71).move is None


def test_jog_command_shift_strafes(jog: JogCommand) -> None:
    jog.key("J", 0.0)
    assert jog.twist(0.1) == Twist(0.0, 0.2, 0.0)
    jog.key("L", 0.2)
    assert jog.twist(0.3) == Twist(0.0, -0.2, 0.0)


@pytest.mark.parametrize("key", [" ", "k", "p", "\n"])
def test_jog_command_stop_and_unbound_keys_stop_at_once(jog: JogCommand, key: str) -> None:
    jog.key("i", 0.0)
    jog.key(key, 0.1)
    assert jog.twist(0.1) == Twist.zero()
    assert jog.expires_s() is None


def test_jog_command_speed_key_scales_the_running_motion(jog: JogCommand) -> None:
    jog.key("i", 0.0)
    jog.key("w", 0.1)
    # 0.2 * 1.1 = 0.22, and the speed key neither stops nor extends the hold.
    assert jog.twist(0.2).vx == pytest.approx(0.22)
    assert jog.twist(0.71) == Twist.zero()


@pytest.mark.parametrize(
    ("key", "command"),
    [
        ("!", Command.ESTOP),
        ("r", Command.REARM),
        ("ESC", Command.QUIT),
        ("CTRL_C", Command.QUIT_NOW),
    ],
)
def test_jog_command_commands_stop_and_are_returned(
    jog: JogCommand, key: str, command: Command
) -> None:
    jog.key("i", 0.0)
    assert jog.key(key, 0.1) is command
    assert jog.twist(0.1) == Twist.zero()


def test_jog_command_help_and_resize_keep_the_motion(jog: JogCommand) -> None:
    jog.key("i", 0.0)
    assert jog.key("h", 0.1) is Command.HELP
    assert jog.key("KEY_RESIZE", 0.2) is None
    assert jog.twist(0.3) == Twist(0.2, 0.0, 0.0)


def test_jog_command_held_key_at_30_hz_gives_a_steady_twist(jog: JogCommand) -> None:
    # First press, terminal repeat delay 0.6 s, then 30 Hz for 2 s; sample at the sender's 20 Hz.
    arrivals = [0.0] + [0.6 + n / 30.0 for n in range(60)]
    samples = []
    k = 0
    for step in range(int(2.6 * 20)):
        t = step / 20.0
        while k < len(arrivals) and arrivals[k] <= t:
            jog.key("i", arrivals[k])
            k += 1
        samples.append(jog.twist(t).vx)
    assert all(v == 0.2 for v in samples), samples
    last = arrivals[-1]
    assert jog.twist(last + 0.31) == Twist.zero()


def test_jog_command_view_describes_the_hold(jog: JogCommand) -> None:
    jog.key("i", 0.0)
    jog.key("i", 0.6)
    view = jog.view(0.7)
    assert view.deadman.repeating
    assert view.deadman.remaining_s == pytest.approx(0.2)
    assert view.last_key == "i"
    assert view.speeds == Speeds(0.2, 0.5)
