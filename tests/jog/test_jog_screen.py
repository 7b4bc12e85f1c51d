"""Jog screen: the status dict rendered into lines; never raises on what a status contains."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_drive.bus.port import LinkStats, RxSnapshot
from mecanum_drive.config import JogConfig, LimitsConfig, RobotConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.jog.command import JogCommand
from mecanum_drive.jog.deadman import Deadman
from mecanum_drive.jog.keymap import Speeds, speed_range
from mecanum_drive.jog.screen import LinkView, Style, fmt, lookup, render
from mecanum_drive.runtime.loop import DriveLoop

BOUNDS = speed_range(JogConfig(), LimitsConfig())


class _QuietHardware:
    """A hardware port with nothing received (the shape of health() is what matters)."""

    def send(self, messages: Sequence[object]) -> int:
        return len(messages)

    def snapshot(self) -> RxSnapshot:
        return RxSnapshot({}, {}, None, 1.0, LinkStats())

    def close(self) -> None:
        pass


@pytest.fixture
def status(robot_config: RobotConfig) -> dict[str, Any]:
    """A real ``HealthSnapshot.to_dict()`` plus an odometry part, as the daemon publishes."""
    loop = DriveLoop(robot_config, _QuietHardware(), clock=lambda: 1.0, realtime=False)
    data = loop.health().to_dict()
    data["odometry"] = {
        "pose": {"x": 1.25, "y": -0.5, "theta": math.pi / 2},
        "twist": {"vx": 0.19, "vy": 0.0, "wz": 0.01},
    }
    return data


def _view(key: str | None = "i") -> Any:
    jog = JogCommand(Speeds(0.2, 0.5), BOUNDS, Deadman(0.7, 0.3))
    if key is not None:
        jog.key(key, 0.0)
    return jog.view(0.1)


def _text(lines: list[Any]) -> str:
    return "\n".join(line.text for line in lines)


def test_screen_renders_a_real_health_snapshot(status: dict[str, Any]) -> None:
    lines = render(_view(), status, LinkView("daemon /tmp/x.sock", status_age_s=0.05), BOUNDS)
    text = _text(lines)
    assert "daemon /tmp/x.sock" in lines[0].text
    assert "drive: DISABLED" in text
    assert "press r to arm" in text
    assert "motion: forward" in text
    assert "jog           0.200    0.000" in text
    assert "measured      0.190" in text
    assert "x 1.250 m  y -0.500 m  theta 90.0 deg" in text
    for wheel in ("front_left", "front_right", "rear_left", "rear_right"):
        assert wheel in text
    assert "loop: 100 Hz" in text
    assert any("u i o" in line.text for line in lines)  # the help


def test_screen_estop_is_an_alert_with_the_way_out(status: dict[str, Any]) -> None:
    status["state"] = "ESTOP"
    status["reason"] = "e-stop requested"
    lines = render(_view(None), status, LinkView("x"), BOUNDS)
    alert = next(line for line in lines if line.text.startswith("drive:"))
    assert alert.style is Style.ALERT
    assert "ESTOP" in alert.text
    assert "e-stop requested" in alert.text
    assert "press r" in alert.text


def test_screen_board_fault_row_is_highlighted(status: dict[str, Any]) -> None:
    status["boards"][2]["faults"] = ["OVER_CURRENT"]
    lines = render(_view(None), status, LinkView("x"), BOUNDS)
    row = next(line for line in lines if line.text.strip().startswith("rear_left"))
    assert row.style is Style.ALERT
    assert "OVER_CURRENT" in row.text


def test_screen_without_status_says_so_and_shows_dashes() -> None:
    lines = render(_view(), None, LinkView("x"), BOUNDS, show_help=False)
    text = _text(lines)
    assert "no status yet" in text
    assert "waiting for the drive" in text
    assert "commanded         -" in text
    assert not any("u i o" in line.text for line in lines)


def test_screen_stale_status_and_failed_sends_are_alerts() -> None:
    link = LinkView("x", status_age_s=3.0, sends=10, send_errors=2, send_error="refused")
    lines = render(_view(), {"state": "ACTIVE"}, link, BOUNDS, prompt="Quit? y")
    alerts = [line.text for line in lines if line.style is Style.ALERT]
    assert "drive: ACTIVE  [last known: no fresh status]" in alerts
    assert any("none for 3.0 s" in t for t in alerts)
    assert any("2 failed; last: refused" in t for t in alerts)
    assert lines[-1].text == "Quit? y"


def test_screen_lookup_and_fmt_tolerate_missing_values() -> None:
    assert lookup({"a": [{"b": 1}]}, "a", 0, "b") == 1
    assert lookup({"a": [1]}, "a", 5) is None
    assert lookup({"a": 1}, "a", "b") is None
    assert fmt(None, "7.3f") == "      -"
    assert fmt(float("nan"), "7.3f") == "      -"
    assert fmt(True, "7.3f") == "      -"
    assert fmt(math.pi / 2, ".1f", 180 / math.pi) == "90.0"


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda children: (
        st.lists(children, max_size=4)
        | st.dictionaries(
            st.sampled_from(
                [
                    "state",
                    "reason",
                    "boards",
                    "loop",
                    "link",
                    "odometry",
                    "pose",
                    "x",
                    "wheel",
                    "faults",
                    "decode_errors",
                    "setpoints",
                    "commanded",
                    "vx",
                    "front_left",
                ]
            ),
            children,
            max_size=6,
        )
    ),
    max_leaves=30,
)


@given(
    status=st.dictionaries(
        st.sampled_from(
            [
                "state",
                "reason",
                "boards",
                "loop",
                "link",
                "odometry",
                "setpoints",
                "target",
                "commanded",
                "wheel_speeds",
                "receiver_alive",
            ]
        ),
        json_values,
        max_size=11,
    )
)
def test_screen_render_never_raises_on_any_status(status: dict[str, Any]) -> None:
    lines = render(_view(), status, LinkView("x", status_age_s=0.1), BOUNDS)
    assert lines
    assert all(isinstance(line.text, str) for line in lines)


def test_screen_twist_rows_use_the_jog_view() -> None:
    jog = JogCommand(Speeds(0.3, 0.5), BOUNDS, Deadman(0.7, 0.3))
    jog.key("U", 0.0)
    assert jog.view(0.0).twist == Twist(0.3 / math.sqrt(2), 0.3 / math.sqrt(2), 0.0)
    text = _text(render(jog.view(0.0), None, LinkView("x"), BOUNDS))
    assert "diagonal forward left" in text
