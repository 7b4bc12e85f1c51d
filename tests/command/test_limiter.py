"""Twist limiter: every configured bound holds for random setpoint sequences."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, note
from hypothesis import strategies as st

from mecanum_drive.command.limiter import AxisLimiter, AxisLimits, TwistLimiter
from mecanum_drive.config import LimitsConfig
from mecanum_drive.core.se2 import Twist

EPS = 1e-9
limit = st.one_of(st.none(), st.floats(min_value=0.05, max_value=20.0))
steps = st.lists(
    st.tuples(
        st.one_of(st.floats(-5.0, 5.0), st.sampled_from([0.0, 0.0, 5.0, -5.0])),
        st.integers(1, 60),  # hold the target for this many steps
        st.floats(min_value=0.0005, max_value=0.05),  # dt
    ),
    min_size=1,
    max_size=12,
)


@given(
    vmax=limit,
    acc=limit,
    dec=limit,
    jerk=st.one_of(st.none(), st.floats(min_value=0.5, max_value=200.0)),
    sequence=steps,
)
def test_axis_limiter_never_exceeds_any_bound(
    vmax: float | None,
    acc: float | None,
    dec: float | None,
    jerk: float | None,
    sequence: list[tuple[float, int, float]],
) -> None:
    if jerk is not None and acc is None:
        acc = 10.0  # the config rejects jerk without an acceleration limit
    lim = AxisLimiter(AxisLimits(vmax, acc, dec, jerk))
    v_prev, a_prev = 0.0, 0.0
    for target, hold, dt in sequence:
        for _ in range(hold):
            v = lim.step(target, dt)
            a = (v - v_prev) / dt
            note(f"target={target} dt={dt} v_prev={v_prev} v={v} a={a} a_prev={a_prev}")
            if vmax is not None:
                assert abs(v) <= vmax + EPS
            # Never crosses zero in one step (a stop never reverses the robot).
            assert not (v_prev > 0.0 > v)
            assert not (v_prev < 0.0 < v)
            if abs(v) > abs(v_prev) and acc is not None:
                assert abs(a) <= acc * (1 + 1e-9) + EPS
            if abs(v) < abs(v_prev) and dec is not None:
                assert abs(a) <= dec * (1 + 1e-9) + EPS
            if jerk is not None:
                assert abs(a - a_prev) <= jerk * dt * (1 + 1e-6) + 1e-7
            v_prev, a_prev = v, a


@given(
    jerk=st.floats(min_value=0.5, max_value=200.0),
    target=st.floats(-3.0, 3.0),
    dt=st.floats(min_value=0.001, max_value=0.02),
)
def test_jerk_limited_approach_does_not_overshoot(jerk: float, target: float, dt: float) -> None:
    lim = AxisLimiter(AxisLimits(5.0, 4.0, 8.0, jerk))
    for _ in range(20000):
        v = lim.step(target, dt)
        assert abs(v) <= abs(target) + 1e-9
        assert v * target >= 0.0
        if v == target and lim.accel == 0.0:
            break
    assert v == pytest.approx(target, abs=1e-6)


def test_acceleration_ramp_values() -> None:
    # acc 1 m/s^2, dt 0.1 s: 0.1, 0.2, ... up to the 0.5 target; then decel 2 m/s^2 down to 0.
    lim = AxisLimiter(AxisLimits(1.0, 1.0, 2.0, None))
    ups = [lim.step(0.5, 0.1) for _ in range(6)]
    assert ups == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.5])
    downs = [lim.step(0.0, 0.1) for _ in range(4)]
    assert downs == pytest.approx([0.3, 0.1, 0.0, 0.0])


def test_velocity_limit_clamps_target() -> None:
    lim = AxisLimiter(AxisLimits(1.0, None, None, None))
    assert lim.step(3.0, 0.01) == 1.0
    assert lim.step(-3.0, 0.01) == 0.0  # through zero first
    assert lim.step(-3.0, 0.01) == -1.0


def test_limits_off_pass_the_target_through() -> None:
    lim = AxisLimiter(AxisLimits())
    assert lim.step(7.5, 0.01) == 7.5
    assert lim.step(0.0, 0.01) == 0.0


def test_reversal_goes_through_zero() -> None:
    lim = AxisLimiter(AxisLimits(2.0, 1.0, 1.0, None))
    lim.reset(0.05)
    assert lim.step(-1.0, 0.1) == 0.0
    assert lim.step(-1.0, 0.1) == pytest.approx(-0.1)


def test_bad_dt_leaves_velocity_unchanged() -> None:
    lim = AxisLimiter(AxisLimits(1.0, 1.0, 1.0, None))
    lim.step(1.0, 0.1)
    for dt in (0.0, -0.1, math.nan, math.inf):
        assert lim.step(1.0, dt) == pytest.approx(0.1)


def test_twist_limiter_from_config_uses_axis_units() -> None:
    limiter = TwistLimiter.from_config(LimitsConfig())
    out = limiter.step(Twist(5.0, -5.0, 9.0), 0.1)
    # Defaults: 1 m/s^2 linear, 3 rad/s^2 angular -> 0.1, -0.1, 0.3 after 0.1 s.
    assert out.as_tuple() == pytest.approx((0.1, -0.1, 0.3))
    limiter.reset()
    assert limiter.is_at_rest()
