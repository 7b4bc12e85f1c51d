"""Jog deadman: a held key never stutters, a release always stops (explicit time, no sleeps)."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_drive.jog.deadman import Deadman

#: A typical terminal: first repeat after 0.6 s (xset's default is 0.66 s), then 30 Hz.
REPEAT_DELAY_S = 0.6
REPEAT_INTERVAL_S = 1.0 / 30.0


def held_key_arrivals(start_s: float, hold_s: float) -> list[float]:
    """When a terminal delivers a key held from ``start_s`` for ``hold_s``."""
    times = [start_s]
    t = start_s + REPEAT_DELAY_S
    while t <= start_s + hold_s:
        times.append(t)
        t += REPEAT_INTERVAL_S
    return times


def gaps_while_held(deadman: Deadman, arrivals: list[float], step_s: float = 0.001) -> int:
    """Feed ``arrivals`` and count the sampled instants in between at which the hold lapsed."""
    gaps = 0
    for this, following in itertools.pairwise(arrivals):
        deadman.press("i", this)
        t = this
        while t < following:
            gaps += not deadman.held(t)
            t += step_s
    deadman.press("i", arrivals[-1])
    return gaps


def test_deadman_holding_a_key_never_stutters() -> None:
    deadman = Deadman(initial_s=0.7, repeat_s=0.3)
    assert gaps_while_held(deadman, held_key_arrivals(10.0, 3.0)) == 0


def test_deadman_shorter_than_the_repeat_delay_stutters() -> None:
    # teleop_twist_keyboard #29: a 0.5 s timeout against a 0.6 s repeat delay stops the robot
    # for ~0.1 s after the first key press.  The same model must show that gap.
    deadman = Deadman(initial_s=0.5, repeat_s=0.3)
    assert gaps_while_held(deadman, held_key_arrivals(10.0, 3.0)) > 50  # ~100 ms at 1 ms


def test_deadman_release_after_holding_stops_after_the_repeat_timeout() -> None:
    deadman = Deadman(initial_s=0.7, repeat_s=0.3)
    arrivals = held_key_arrivals(0.0, 2.0)
    for t in arrivals:
        deadman.press("i", t)
    last = arrivals[-1]
    assert deadman.held(last + 0.29)
    assert not deadman.held(last + 0.31)
    assert deadman.expires_s() == pytest.approx(last + 0.3)


def test_deadman_single_tap_holds_for_the_initial_timeout() -> None:
    deadman = Deadman(initial_s=0.7, repeat_s=0.3)
    deadman.press("i", 5.0)
    assert deadman.held(5.69)
    assert not deadman.held(5.71)
    assert not deadman.view(5.71).repeating


def test_deadman_new_key_restarts_with_the_initial_timeout() -> None:
    # Switching from a held i to l: the terminal waits its repeat delay again for l.
    deadman = Deadman(initial_s=0.7, repeat_s=0.3)
    for t in held_key_arrivals(0.0, 1.0):
        deadman.press("i", t)
    deadman.press("l", 1.0)
    assert deadman.held(1.0 + 0.6)
    assert deadman.view(1.0).key == "l"
    assert not deadman.view(1.0).repeating


def test_deadman_same_key_after_a_lapse_is_a_new_press() -> None:
    deadman = Deadman(initial_s=0.7, repeat_s=0.3)
    deadman.press("i", 0.0)
    deadman.press("i", 1.0)  # the first hold lapsed at 0.7
    assert not deadman.view(1.0).repeating
    assert deadman.held(1.65)


def test_deadman_release_drops_the_hold_at_once() -> None:
    deadman = Deadman(initial_s=0.7, repeat_s=0.3)
    deadman.press("i", 0.0)
    deadman.release()
    assert not deadman.held(0.0)
    assert deadman.expires_s() is None
    assert deadman.view(0.0).remaining_s == 0.0


@pytest.mark.parametrize(("initial", "repeat"), [(0.0, 0.1), (0.5, -1.0), (0.2, 0.3)])
def test_deadman_rejects_bad_timeouts(initial: float, repeat: float) -> None:
    with pytest.raises(ValueError, match="must"):
        Deadman(initial, repeat)


@given(
    gaps=st.lists(st.floats(min_value=0.0, max_value=2.0), min_size=1, max_size=30),
    keys=st.lists(st.sampled_from("iljk"), min_size=1, max_size=30),
    probe=st.floats(min_value=0.0, max_value=3.0),
)
def test_deadman_never_holds_past_the_initial_timeout(
    gaps: list[float], keys: list[str], probe: float
) -> None:
    deadman = Deadman(initial_s=0.7, repeat_s=0.3)
    t = 0.0
    for gap, key in zip(gaps, keys * len(gaps), strict=False):
        t += gap
        deadman.press(key, t)
        # Right after any key the robot is held, and never longer than the initial timeout.
        assert deadman.held(t)
    expires = deadman.expires_s()
    assert expires is not None
    assert t + 0.3 <= expires + 1e-12
    assert expires <= t + 0.7 + 1e-12
    if probe > 0.7:
        assert not deadman.held(t + probe)
