"""Jog app without a terminal: keys to session calls, confirmations, the safe exit (no threads)."""

from __future__ import annotations

import curses
from typing import Any

import pytest

from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.jog.app import EXIT_ZERO_SENDS, JogApp, Prompt, key_name
from mecanum_drive.jog.session import SessionError


class FakeSession:
    """Records every call; ``status()`` returns ``self.state``."""

    description = "fake"

    def __init__(self) -> None:
        self.calls: list[Any] = []
        self.state = "DISABLED"
        self.fail_twist = False

    def set_twist(self, twist: Twist) -> None:
        if self.fail_twist:
            raise SessionError("daemon gone")
        self.calls.append(("twist", twist.as_tuple()))

    def arm(self) -> None:
        self.calls.append("arm")

    def disarm(self) -> None:
        self.calls.append("disarm")

    def estop(self) -> None:
        self.calls.append("estop")

    def clear_faults(self) -> None:
        self.calls.append("clear_faults")

    def reset_odometry(self) -> None:
        self.calls.append("reset_odometry")

    def status(self) -> dict[str, Any]:
        return {"state": self.state}

    def close(self) -> None:
        self.calls.append("close")


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def session() -> FakeSession:
    return FakeSession()


@pytest.fixture
def app(session: FakeSession, robot_config: RobotConfig) -> JogApp:
    return JogApp(session, robot_config, clock=Clock())


def _commands(session: FakeSession) -> list[Any]:
    return [c for c in session.calls if not isinstance(c, tuple)]


def test_jog_app_shutdown_sends_zero_then_disarms_then_closes(
    app: JogApp, session: FakeSession
) -> None:
    app.on_key("i", 100.0)
    app.shutdown()
    zero = ("twist", (0.0, 0.0, 0.0))
    assert session.calls == [zero] * EXIT_ZERO_SENDS + ["disarm", "close"]


def test_jog_app_keep_armed_skips_the_disarm(
    session: FakeSession, robot_config: RobotConfig
) -> None:
    import dataclasses

    cfg = robot_config.replace(jog=dataclasses.replace(robot_config.jog, disarm_on_exit=False))
    JogApp(session, cfg, clock=Clock()).shutdown()
    assert _commands(session) == ["close"]


def test_jog_app_estop_key_reaches_the_session(app: JogApp, session: FakeSession) -> None:
    app.on_key("!", 100.0)
    app.shutdown()  # the queued e-stop goes out before the exit's zero and disarm
    assert _commands(session) == ["estop", "disarm", "close"]


def test_jog_app_rearm_clears_faults_then_arms(app: JogApp, session: FakeSession) -> None:
    app.on_key("r", 100.0)
    app.shutdown()
    assert _commands(session)[:2] == ["clear_faults", "arm"]


def test_jog_app_clearing_an_estop_asks_first(app: JogApp, session: FakeSession) -> None:
    session.state = "ESTOP"
    app._poller.poll_once()
    app.on_key("r", 100.0)
    assert app.screen_lines(100.0)[-1][0] == Prompt.CLEAR_ESTOP.value
    app.on_key("n", 100.1)  # anything but y cancels
    app.on_key("r", 100.2)
    app.on_key("y", 100.3)
    app.shutdown()
    assert _commands(session) == ["clear_faults", "arm", "disarm", "close"]


def test_jog_app_esc_asks_before_quitting_and_ctrl_c_does_not(app: JogApp) -> None:
    app.on_key("ESC", 100.0)
    assert not app._quit.is_set()
    app.on_key("i", 100.1)  # cancels the prompt; not applied as a motion
    assert app._twist_source(100.1)[0] == Twist.zero()
    assert not app._quit.is_set()
    app.on_key("ESC", 100.2)
    app.on_key("y", 100.3)
    assert app._quit.is_set()


def test_jog_app_ctrl_c_quits_at_once(app: JogApp) -> None:
    app.on_key("CTRL_C", 100.0)
    assert app._quit.is_set()


def test_jog_app_twist_source_reports_the_deadman_lapse(app: JogApp) -> None:
    app.on_key("i", 100.0)
    twist, change = app._twist_source(100.0)
    assert twist == Twist(0.2, 0.0, 0.0)
    assert change == pytest.approx(100.7)  # jog.deadman_timeout_s in config/robot.yaml


def test_jog_app_failed_sends_are_counted_for_the_screen(app: JogApp, session: FakeSession) -> None:
    session.fail_twist = True
    app.shutdown()
    text = "\n".join(t for t, _ in app.screen_lines(100.0))
    assert f"0 twists sent, {EXIT_ZERO_SENDS} failed; last: daemon gone" in text


def test_jog_app_key_name() -> None:
    assert key_name(-1) is None
    assert key_name(3) == "CTRL_C"
    assert key_name(27) == "ESC"
    assert key_name(ord("i")) == "i"
    assert key_name(ord("<")) == "<"
    assert key_name(curses.KEY_RESIZE) == "KEY_RESIZE"
    assert key_name(curses.KEY_UP, keyname=lambda ch: b"KEY_UP") == "KEY_UP"
