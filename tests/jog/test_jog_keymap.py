"""Jog key bindings and speed keys: teleop_twist_keyboard's layout, conservative capped speeds."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_drive.config import JogConfig, LimitsConfig, LinearAxisLimits, RobotConfig
from mecanum_drive.jog.keymap import (
    BINDINGS,
    Command,
    Move,
    Scale,
    Speeds,
    binding_of,
    help_lines,
    initial_speeds,
    scale_speeds,
    speed_range,
    twist_of,
)

# teleop_twist_keyboard's moveBindings (x, y, th): the holonomic layout users already know.
TELEOP_MOVES = {
    "i": (1, 0, 0),
    "o": (1, 0, -1),
    "j": (0, 0, 1),
    "l": (0, 0, -1),
    "u": (1, 0, 1),
    ",": (-1, 0, 0),
    ".": (-1, 0, 1),
    "m": (-1, 0, -1),
    "O": (1, -1, 0),
    "I": (1, 0, 0),
    "J": (0, 1, 0),
    "L": (0, -1, 0),
    "U": (1, 1, 0),
    "<": (-1, 0, 0),
    ">": (-1, -1, 0),
    "M": (-1, 1, 0),
}
# speedBindings: (linear factor, angular factor).
TELEOP_SPEEDS = {
    "q": (1.1, 1.1),
    "z": (0.9, 0.9),
    "w": (1.1, 1.0),
    "x": (0.9, 1.0),
    "e": (1.0, 1.1),
    "c": (1.0, 0.9),
}


@pytest.mark.parametrize(("key", "direction"), TELEOP_MOVES.items())
def test_keymap_motion_keys_match_teleop_twist_keyboard(
    key: str, direction: tuple[int, int, int]
) -> None:
    assert binding_of(key) == Move(*direction)


@pytest.mark.parametrize(("key", "factors"), TELEOP_SPEEDS.items())
def test_keymap_speed_keys_match_teleop_twist_keyboard(
    key: str, factors: tuple[float, float]
) -> None:
    assert binding_of(key) == Scale(*factors)


def test_keymap_stop_estop_rearm_and_quit_keys() -> None:
    assert binding_of(" ") is Command.STOP
    assert binding_of("k") is Command.STOP
    assert binding_of("!") is Command.ESTOP
    assert binding_of("E") is Command.ESTOP
    assert binding_of("r") is Command.REARM
    assert binding_of("ESC") is Command.QUIT
    assert binding_of("CTRL_C") is Command.QUIT_NOW
    # q stays a speed key, as in teleop: it must not quit.
    assert isinstance(binding_of("q"), Scale)
    assert binding_of("p") is None


def test_keymap_help_names_every_bound_printable_key() -> None:
    text = "\n".join(help_lines())
    for key in BINDINGS:
        if len(key) == 1 and key != " ":
            assert key in text, f"help does not mention {key!r}"
    assert "space" in text
    assert "Esc" in text
    assert "Ctrl-C" in text


def test_keymap_default_speeds_are_conservative(robot_config: RobotConfig) -> None:
    speeds = initial_speeds(robot_config.jog, robot_config.limits)
    # teleop_twist_keyboard starts at 0.5 m/s and 1.0 rad/s; the jog starts well below.
    assert speeds == Speeds(0.2, 0.5)


def test_keymap_speed_range_is_capped_by_the_twist_limits() -> None:
    limits = LimitsConfig(vy=LinearAxisLimits(velocity_mps=0.3))
    bounds = speed_range(JogConfig(max_linear_speed_mps=0.5), limits)
    assert bounds.max_linear_mps == 0.3  # the vy limit is lower than the jog's ceiling
    assert bounds.max_angular_radps == 1.0  # jog ceiling 1.0 < limits.wz 2.0
    off = LimitsConfig(
        vx=LinearAxisLimits(velocity_mps=None), vy=LinearAxisLimits(velocity_mps=None)
    )
    assert speed_range(JogConfig(), off).max_linear_mps == 0.5


def test_keymap_speed_keys_stop_at_the_ceiling() -> None:
    bounds = speed_range(JogConfig(), LimitsConfig())
    speeds = Speeds(0.2, 0.5)
    for _ in range(100):
        speeds = scale_speeds(speeds, Scale(1.1, 1.1), bounds)
    assert speeds == Speeds(0.5, 1.0)
    for _ in range(1000):
        speeds = scale_speeds(speeds, Scale(0.9, 0.9), bounds)
    assert speeds.linear_mps == pytest.approx(0.005)  # 1 % of the ceiling, never zero
    assert speeds.angular_radps > 0.0


def test_keymap_w_scales_linear_only() -> None:
    bounds = speed_range(JogConfig(), LimitsConfig())
    speeds = scale_speeds(Speeds(0.2, 0.5), Scale(1.1, 1.0), bounds)
    assert speeds.linear_mps == pytest.approx(0.22)
    assert speeds.angular_radps == 0.5


def test_keymap_twist_of_diagonal_keeps_the_set_speed() -> None:
    twist = twist_of(Move(1, 1, 0), Speeds(0.2, 0.5))
    # |v| = 0.2, split equally: 0.2 / sqrt(2) = 0.1414 per axis.
    assert twist.vx == pytest.approx(0.2 / math.sqrt(2))
    assert twist.vy == pytest.approx(0.2 / math.sqrt(2))
    assert twist.wz == 0.0
    assert twist_of(Move(1, 0, 1), Speeds(0.2, 0.5)).as_tuple() == (0.2, 0.0, 0.5)
    assert twist_of(Move(0, 0, -1), Speeds(0.2, 0.5)).as_tuple() == (0.0, 0.0, -0.5)


@given(
    key=st.sampled_from([k for k, (b, _) in BINDINGS.items() if isinstance(b, Move)]),
    linear=st.floats(0.001, 5.0),
    angular=st.floats(0.001, 10.0),
)
def test_keymap_twist_never_exceeds_the_speeds(key: str, linear: float, angular: float) -> None:
    move = binding_of(key)
    assert isinstance(move, Move)
    twist = twist_of(move, Speeds(linear, angular))
    assert math.hypot(twist.vx, twist.vy) <= linear * (1 + 1e-12)
    assert abs(twist.wz) <= angular
