"""The EKF maths: exact SE(2) prediction, analytic Jacobians, Joseph updates, covariance bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_drive.core.se2 import Pose2D, wrap_angle
from mecanum_drive.odometry.ekf import (
    ITH,
    IVX,
    IWZ,
    IX,
    IY,
    PlanarEkf,
    arc_coefficients,
    inverse_sym3,
    quadratic_form3,
    sym3_to_array,
    transition,
    transition_jacobian,
)

finite = st.floats(-3.0, 3.0, allow_nan=False)
rates = st.one_of(st.floats(-3.0, 3.0), st.floats(-1e-7, 1e-7), st.just(0.0))


def _spd(p: np.ndarray) -> bool:
    if not np.allclose(p, p.T, rtol=0.0, atol=1e-12 * max(1.0, float(np.abs(p).max()))):
        return False
    try:
        np.linalg.cholesky(p)
    except np.linalg.LinAlgError:
        return False
    return True


def _ekf(backend: str = "numpy") -> PlanarEkf:
    return PlanarEkf([1e-6] * 3 + [1.0] * 3, [1e6, 1e6, math.pi**2, 1e4, 1e4, 1e4], backend)  # type: ignore[arg-type]


# ------------------------------------------------------------------ exact SE(2) prediction


def test_transition_follows_analytic_circle() -> None:
    # vx = 0.5 m/s, wz = 0.25 rad/s from the origin: a circle of radius R = vx/wz = 2 m about
    # (0, R).  After t: x = R sin(wt), y = R (1 - cos(wt)), theta = wt.
    vx, wz, t = 0.5, 0.25, 3.0
    radius = vx / wz
    x = transition([0.0, 0.0, 0.0, vx, 0.0, wz], t)
    assert x[IX] == pytest.approx(radius * math.sin(wz * t), abs=1e-12)
    assert x[IY] == pytest.approx(radius * (1.0 - math.cos(wz * t)), abs=1e-12)
    assert x[ITH] == pytest.approx(wz * t)


def test_transition_follows_analytic_holonomic_arc_from_any_pose() -> None:
    # Body twist (vx, vy, wz) from pose (x0, y0, th0): the body-frame displacement is
    # dx = (vx sin a - vy (1 - cos a))/w, dy = (vx (1 - cos a) + vy sin a)/w, a = w t, rotated
    # by th0 into odom.
    x0, y0, th0 = 1.0, -2.0, 2.5
    vx, vy, wz, t = 0.4, -0.3, -1.2, 2.0
    a = wz * t
    dx = (vx * math.sin(a) - vy * (1.0 - math.cos(a))) / wz
    dy = (vx * (1.0 - math.cos(a)) + vy * math.sin(a)) / wz
    x = transition([x0, y0, th0, vx, vy, wz], t)
    assert x[IX] == pytest.approx(x0 + math.cos(th0) * dx - math.sin(th0) * dy, abs=1e-12)
    assert x[IY] == pytest.approx(y0 + math.sin(th0) * dx + math.cos(th0) * dy, abs=1e-12)
    assert x[ITH] == pytest.approx(wrap_angle(th0 + a))


@given(vx=finite, vy=finite, wz=rates, steps=st.integers(2, 50))
def test_transition_is_exact_so_steps_compose(vx: float, vy: float, wz: float, steps: int) -> None:
    # Exact integration: n steps of dt land where one step of n dt does.
    total_s = 1.0
    one = transition([0.3, -0.2, 0.1, vx, vy, wz], total_s)
    many = np.array([0.3, -0.2, 0.1, vx, vy, wz])
    for _ in range(steps):
        many = transition(many, total_s / steps)
    assert many[IX] == pytest.approx(one[IX], abs=1e-9)
    assert many[IY] == pytest.approx(one[IY], abs=1e-9)
    assert wrap_angle(many[ITH] - one[ITH]) == pytest.approx(0.0, abs=1e-9)


def test_transition_wraps_theta() -> None:
    x = transition([0.0, 0.0, 3.0, 0.0, 0.0, 1.0], 1.0)
    assert -math.pi < x[ITH] <= math.pi
    assert x[ITH] == pytest.approx(4.0 - math.tau)


# ------------------------------------------------------------------ Jacobians


def _numeric_jacobian(state: np.ndarray, dt: float) -> np.ndarray:
    jac = np.zeros((6, 6))
    for j in range(6):
        h = 1e-6 * max(1.0, abs(state[j]))
        plus, minus = state.copy(), state.copy()
        plus[j] += h
        minus[j] -= h
        diff = transition(plus, dt) - transition(minus, dt)
        diff[ITH] = wrap_angle(diff[ITH])
        jac[:, j] = diff / (2.0 * h)
    return jac


@given(
    th=st.floats(-math.pi, math.pi),
    vx=finite,
    vy=finite,
    wz=rates,
    dt=st.floats(1e-4, 0.5),
)
def test_transition_jacobian_matches_finite_differences(
    th: float, vx: float, vy: float, wz: float, dt: float
) -> None:
    state = np.array([0.5, -1.0, th, vx, vy, wz])
    assert np.allclose(transition_jacobian(state, dt), _numeric_jacobian(state, dt), atol=1e-6)


@given(a=st.floats(-2.0, 2.0))
def test_arc_coefficients_match_their_definition_and_derivatives(a: float) -> None:
    s, c, ds, dc = arc_coefficients(a)
    if abs(a) > 1e-3:
        assert s == pytest.approx(math.sin(a) / a, rel=1e-12)
        assert c == pytest.approx((1.0 - math.cos(a)) / a, rel=1e-9, abs=1e-15)
    h = 1e-5
    s_p, c_p, _, _ = arc_coefficients(a + h)
    s_m, c_m, _, _ = arc_coefficients(a - h)
    assert ds == pytest.approx((s_p - s_m) / (2 * h), abs=1e-8)
    assert dc == pytest.approx((c_p - c_m) / (2 * h), abs=1e-8)


def test_arc_coefficients_are_continuous_at_the_series_switch() -> None:
    # Series just below 1e-2, closed form just above: equal to ~1e-12 (the step in a is 2e-14).
    below = arc_coefficients(1e-2 * (1 - 1e-12))
    above = arc_coefficients(1e-2 * (1 + 1e-12))
    assert np.allclose(below, above, rtol=1e-10, atol=1e-13)


# ------------------------------------------------------------------ small linear algebra


@given(st.lists(st.floats(-2.0, 2.0), min_size=9, max_size=9))
def test_inverse_sym3_matches_numpy(values: list[float]) -> None:
    a = np.array(values).reshape(3, 3)
    spd = a @ a.T + 0.1 * np.eye(3)
    tri = (spd[0, 0], spd[0, 1], spd[0, 2], spd[1, 1], spd[1, 2], spd[2, 2])
    inv, det = inverse_sym3(tri)
    assert det == pytest.approx(np.linalg.det(spd), rel=1e-9)
    assert np.allclose(sym3_to_array(inv), np.linalg.inv(spd), rtol=1e-8, atol=1e-8)
    v = (0.3, -1.0, 2.0)
    assert quadratic_form3(inv, v) == pytest.approx(float(np.array(v) @ np.linalg.solve(spd, v)))


# ------------------------------------------------------------------ updates


def test_numpy_and_filterpy_backends_agree() -> None:
    # The same Joseph-form update, once through filterpy's generic update() and once through
    # the preallocated numpy path: same posterior to rounding.
    rng = np.random.default_rng(1)
    ekfs = [_ekf("numpy"), _ekf("filterpy")]
    for _ in range(200):
        dt = float(rng.uniform(0.005, 0.02))
        q = tuple(float(v) for v in rng.uniform(1e-9, 1e-4, 6))
        z = tuple(float(v) for v in rng.normal(0.0, 0.5, 3))
        r = (1e-4, 1e-6, -2e-6, 2e-4, 0.0, 3e-4)
        for ekf in ekfs:
            ekf.update_twist(ekf.twist_innovation(z, r))  # type: ignore[arg-type]
            ekf.predict(dt, q)
    assert np.allclose(ekfs[0].x, ekfs[1].x, rtol=1e-9, atol=1e-12)
    assert np.allclose(ekfs[0].p, ekfs[1].p, rtol=1e-8, atol=1e-15)


def test_twist_update_pulls_the_twist_and_shrinks_its_variance() -> None:
    ekf = _ekf()
    innovation = ekf.twist_innovation((1.0, 0.0, 0.5), (1e-4, 0.0, 0.0, 1e-4, 0.0, 1e-4))
    # Prior variance 1, R = 1e-4: d2 = 1^2/(1 + 1e-4) + 0.5^2/(1 + 1e-4).
    assert innovation.d2 == pytest.approx(1.25 / (1.0 + 1e-4))
    ekf.update_twist(innovation)
    assert ekf.x[IVX] == pytest.approx(1.0, abs=1e-3)
    assert ekf.x[IWZ] == pytest.approx(0.5, abs=1e-3)
    assert ekf.p[IVX, IVX] == pytest.approx(1e-4, rel=1e-3)


def test_downweighted_update_moves_less() -> None:
    full, weak = _ekf(), _ekf()
    for ekf in (full, weak):
        ekf.update_twist(ekf.twist_innovation((0.0, 0.0, 0.0), (1e-4, 0.0, 0.0, 1e-4, 0.0, 1e-4)))
    r = (1e-4, 0.0, 0.0, 1e-4, 0.0, 1e-4)
    full.update_twist(full.twist_innovation((1.0, 0.0, 0.0), r))
    weak.update_twist(weak.twist_innovation((1.0, 0.0, 0.0), r), r_scale=50.0)
    assert 0.0 < weak.x[IVX] < full.x[IVX]


def test_yaw_rate_update_and_gate_statistic() -> None:
    ekf = _ekf()
    assert ekf.yaw_rate_d2(2.0, 1.0) == pytest.approx(4.0 / 2.0)
    ekf.update_yaw_rate(2.0, 1e-4)
    assert ekf.x[IWZ] == pytest.approx(2.0, abs=1e-3)
    assert _spd(np.array(ekf.p))


def test_covariance_cap_bounds_growth_without_breaking_definiteness() -> None:
    ekf = PlanarEkf([1e-6] * 3 + [1.0] * 3, [1.0, 1.0, 1.0, 1e4, 1e4, 1e4])
    for _ in range(2000):
        ekf.predict(0.1, (1e-3,) * 6)
    p = np.array(ekf.p)
    assert np.all(np.diag(p)[:3] <= 1.0 + 1e-12)
    assert ekf.clamps > 0
    assert _spd(p)


def test_set_pose_clears_pose_correlation_and_keeps_twist() -> None:
    ekf = _ekf()
    ekf.update_twist(ekf.twist_innovation((0.5, 0.0, 0.1), (1e-4, 0.0, 0.0, 1e-4, 0.0, 1e-4)))
    for _ in range(10):
        ekf.predict(0.01, (1e-8,) * 6)
    twist_p = np.array(ekf.p)[3:, 3:].copy()
    ekf.set_pose(Pose2D(1.0, 2.0, 4.0), (1e-8, 1e-8, 1e-8))
    assert ekf.pose == Pose2D(1.0, 2.0, wrap_angle(4.0))
    assert ekf.twist.vx == pytest.approx(0.5, abs=1e-3)
    assert np.array_equal(np.array(ekf.p)[3:, 3:], twist_p)
    assert np.all(np.array(ekf.p)[:3, 3:] == 0.0)


step = st.tuples(
    st.floats(1e-4, 0.2),  # dt
    st.tuples(finite, finite, finite),  # measured twist
    st.floats(1e-8, 1.0),  # measurement variance scale
    st.floats(-0.9, 0.9),  # correlation in R
    st.sampled_from(["twist", "yaw", "none", "weak"]),
)


@given(
    steps=st.lists(step, min_size=50, max_size=400), backend=st.sampled_from(["numpy", "filterpy"])
)
def test_covariance_stays_symmetric_positive_definite(
    steps: list[tuple[float, tuple[float, float, float], float, float, str]], backend: str
) -> None:
    ekf = _ekf(backend)
    for dt, z, scale, rho, kind in steps:
        r = (scale, rho * scale, 0.0, scale, 0.0, 2.0 * scale)
        if kind in ("twist", "weak"):
            ekf.update_twist(ekf.twist_innovation(z, r), 40.0 if kind == "weak" else 1.0)
        elif kind == "yaw":
            ekf.update_yaw_rate(z[2], scale)
        ekf.predict(dt, (1e-8, 1e-8, 1e-8, 1e-2 * dt, 1e-2 * dt, 1e-1 * dt))
        p = np.array(ekf.p)
        assert _spd(p), p
        assert ekf.is_finite()
        assert -math.pi < ekf.x[ITH] <= math.pi
    assert ekf.p[IY, IY] <= 1e6
