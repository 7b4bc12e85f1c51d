"""Kinematics: the general model, the closed form, T+, desaturation and the slip residual."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from mecanum_drive.core.kinematics import (
    MecanumKinematics,
    WheelGeometry,
    closed_form_jacobian,
    desaturate,
    forward_signs,
    pseudo_inverse,
    reference_jacobian,
    reference_row,
    standard_layout,
)
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel, WheelSpeeds
from mecanum_drive.errors import KinematicsError, SingularLayoutError

Q = math.pi / 4
lengths = st.floats(min_value=0.05, max_value=2.0)
radii = st.floats(min_value=0.01, max_value=0.5)
speeds = st.floats(min_value=-3.0, max_value=3.0)


def table1(r: float, l_m: float) -> list[WheelGeometry]:
    """The reference's Table 1, verbatim (square layout, lx = ly = l / sqrt 2)."""
    rows = [
        (Q, math.pi / 2, -Q),
        (-Q, -math.pi / 2, Q),
        (3 * Q, math.pi / 2, Q),
        (-3 * Q, -math.pi / 2, -Q),
    ]
    return [WheelGeometry(f"w{i}", a, b, g, l_m, r) for i, (a, b, g) in enumerate(rows)]


def test_table1_general_model_equals_closed_form_after_direction_convention() -> None:
    # Table 1 with l = 0.3: lx = ly = 0.3 / sqrt 2, so lx + ly = 0.3 * sqrt 2.
    r, l_m = 0.05, 0.3
    wheels = table1(r, l_m)
    general = reference_jacobian(wheels)
    signs = forward_signs(wheels)
    # The convention: the left wheels (beta = +pi/2) roll backwards for positive omega in the
    # reference's frame, so their rows flip.
    assert signs.tolist() == [-1.0, 1.0, -1.0, 1.0]
    lx = ly = l_m / math.sqrt(2)
    np.testing.assert_allclose(
        general * signs[:, None], closed_form_jacobian(r, lx, ly), rtol=0, atol=1e-12
    )
    # Without the convention the equality fails for rows 0 and 2: the check can fail.
    assert not np.allclose(general, closed_form_jacobian(r, lx, ly))


def test_closed_form_values_equation_19() -> None:
    # r = 0.1, lx + ly = 0.5: vx = 1 -> all wheels 10 rad/s; vy = 1 -> (-10, 10, 10, -10);
    # wz = 1 -> (-5, 5, -5, 5).
    jac = closed_form_jacobian(0.1, 0.3, 0.2)
    np.testing.assert_allclose(jac @ [1, 0, 0], [10, 10, 10, 10])
    np.testing.assert_allclose(jac @ [0, 1, 0], [-10, 10, 10, -10])
    np.testing.assert_allclose(jac @ [0, 0, 1], [-5, 5, -5, 5])


def test_forward_matrix_equals_equation_20() -> None:
    r, lx, ly = 0.1, 0.3, 0.2
    expected = (
        r
        / 4
        * np.array(
            [
                [1, 1, 1, 1],
                [-1, 1, 1, -1],
                [-1 / (lx + ly), 1 / (lx + ly), -1 / (lx + ly), 1 / (lx + ly)],
            ]
        )
    )
    kin = MecanumKinematics.standard(r, lx, ly)
    np.testing.assert_allclose(kin.forward_matrix, expected, atol=1e-12)


@given(r=radii, lx=lengths, ly=lengths)
def test_standard_layout_matches_closed_form_for_any_lx_ly(r: float, lx: float, ly: float) -> None:
    general = MecanumKinematics.from_layout(standard_layout(r, lx, ly))
    np.testing.assert_allclose(
        general.inverse_jacobian, closed_form_jacobian(r, lx, ly), rtol=1e-9, atol=1e-9
    )


def solve_wheel_constraint(wheel: WheelGeometry, twist: np.ndarray) -> float:
    """omega_i from the defining equations, solved numerically: R(beta) A [omega, v_roller] equals
    the wheel centre's velocity T'_i twist (corrected equations 2, 4 and 6)."""
    lx, ly = wheel.position_m
    centre = np.array([[1.0, 0.0, -ly], [0.0, 1.0, lx]]) @ twist
    b, g, r = wheel.beta_rad, wheel.gamma_rad, wheel.radius_m
    rot = np.array([[math.cos(b), -math.sin(b)], [math.sin(b), math.cos(b)]])
    a = np.array([[0.0, math.sin(g)], [r, math.cos(g)]])
    omega, _v_roller = np.linalg.solve(rot @ a, centre)
    return float(omega)


@given(
    alpha=st.floats(-math.pi, math.pi),
    beta=st.floats(-math.pi, math.pi),
    gamma=st.floats(0.2, math.pi - 0.2),
    dist=lengths,
    r=radii,
    vx=speeds,
    vy=speeds,
    wz=speeds,
)
def test_reference_row_solves_the_wheel_constraint(
    alpha: float, beta: float, gamma: float, dist: float, r: float, vx: float, vy: float, wz: float
) -> None:
    wheel = WheelGeometry("w", alpha, beta, gamma, dist, r)
    twist = np.array([vx, vy, wz])
    assert reference_row(wheel) @ twist == pytest.approx(
        solve_wheel_constraint(wheel, twist), abs=1e-6
    )


def test_equation_14_third_row_as_typeset_is_wrong() -> None:
    # Typeset, row 3 starts with sin(g2)/sin(g3); derived: cos(b3 - g3)/sin(g3).  On Table 1's
    # angles both equal 1 (beta = pi/2 and |g2| = |g3|), so the check needs a generic wheel.
    r, g2 = 0.05, math.pi / 4
    wheel3 = WheelGeometry("w3", 2.0, 1.2, 0.7, 0.3, r)
    typeset = -1 / r * math.sin(g2) / math.sin(wheel3.gamma_rad)
    truth = solve_wheel_constraint(wheel3, np.array([1.0, 0.0, 0.0]))
    assert reference_row(wheel3)[0] == pytest.approx(truth, abs=1e-12)
    assert typeset != pytest.approx(truth, rel=0.05)


@given(vx=speeds, vy=speeds, wz=speeds, r=radii, lx=lengths, ly=lengths)
def test_forward_inverse_round_trip_closed_form(
    vx: float, vy: float, wz: float, r: float, lx: float, ly: float
) -> None:
    kin = MecanumKinematics.standard(r, lx, ly)
    back = kin.forward(kin.inverse(Twist(vx, vy, wz)))
    assert back.as_tuple() == pytest.approx((vx, vy, wz), abs=1e-9)


@st.composite
def general_layouts(draw: st.DrawFn) -> list[WheelGeometry]:
    n = draw(st.integers(min_value=3, max_value=6))
    angle = st.floats(min_value=-math.pi, max_value=math.pi)
    gamma = st.floats(min_value=0.2, max_value=math.pi - 0.2).map(
        lambda g: g * draw(st.sampled_from([1, -1]))
    )
    return [
        WheelGeometry(f"w{i}", draw(angle), draw(angle), draw(gamma), draw(lengths), draw(radii))
        for i in range(n)
    ]


@given(layout=general_layouts(), vx=speeds, vy=speeds, wz=speeds)
def test_forward_inverse_round_trip_general_layouts(
    layout: list[WheelGeometry], vx: float, vy: float, wz: float
) -> None:
    try:
        jac = reference_jacobian(layout)
    except SingularLayoutError:
        assume(False)
        return
    cond = np.linalg.cond(jac)
    assume(cond < 1e6)
    fwd = pseudo_inverse(jac)
    twist = np.array([vx, vy, wz])
    np.testing.assert_allclose(fwd @ (jac @ twist), twist, atol=1e-6 * max(1.0, cond * 1e-3))


def test_three_wheel_layout_is_accepted() -> None:
    # A symmetric three-wheel layout: wheels 120 degrees apart, axles radial.
    wheels = [
        WheelGeometry(f"w{i}", a, a, Q, 0.2, 0.05)
        for i, a in enumerate((0.0, 2 * math.pi / 3, -2 * math.pi / 3))
    ]
    jac = reference_jacobian(wheels)
    assert jac.shape == (3, 3)
    assert abs(np.linalg.det(jac)) > 1e-3


def test_singular_layouts_are_rejected() -> None:
    with pytest.raises(SingularLayoutError, match="sin\\(gamma\\) = 0"):
        reference_row(WheelGeometry("bad", 0.0, 0.0, 0.0, 0.2, 0.05))
    with pytest.raises(SingularLayoutError, match="at least 3"):
        reference_jacobian(standard_layout(0.05, 0.2, 0.2)[:2])
    # Four identical wheels at the centre: every row equal, rank 1.
    same = [WheelGeometry(f"w{i}", 0.0, math.pi / 2, Q, 0.0, 0.05) for i in range(4)]
    with pytest.raises(SingularLayoutError, match="rank"):
        reference_jacobian(same)


def test_bad_geometry_is_rejected() -> None:
    with pytest.raises(KinematicsError, match="wheel_radius_m"):
        MecanumKinematics.standard(0.0, 0.2, 0.2)
    with pytest.raises(KinematicsError, match="half_track_m"):
        MecanumKinematics.standard(0.05, 0.2, float("nan"))
    with pytest.raises(KinematicsError, match="unique"):
        reference_jacobian([WheelGeometry("a", 0, 1, Q, 0.2, 0.05)] * 3)


def test_radius_scale_changes_only_that_wheel() -> None:
    base = MecanumKinematics.standard(0.05, 0.2, 0.2)
    scaled = MecanumKinematics.standard(0.05, 0.2, 0.2, radius_scales={Wheel.REAR_LEFT: 1.1})
    diff = scaled.inverse_array(1.0, 0.0, 0.0) - base.inverse_array(1.0, 0.0, 0.0)
    assert diff.tolist()[:2] == [0.0, 0.0]
    assert diff[3] == 0.0
    assert scaled.inverse_array(1.0, 0, 0)[2] == pytest.approx(20.0 / 1.1)


@given(
    wheel=st.lists(st.floats(min_value=-100, max_value=100), min_size=4, max_size=4),
    limit=st.floats(min_value=0.1, max_value=50),
)
def test_desaturate_never_exceeds_limit_and_keeps_ratios(wheel: list[float], limit: float) -> None:
    raw = np.array(wheel)
    out, factor = desaturate(raw, limit)
    assert np.all(np.abs(out) <= limit)
    assert 0.0 < factor <= 1.0
    np.testing.assert_allclose(out, raw * factor, atol=1e-9 * max(1.0, limit))
    if np.max(np.abs(raw)) <= limit:
        assert factor == 1.0
        np.testing.assert_array_equal(out, raw)


def test_desaturate_keeps_direction_of_travel() -> None:
    kin = MecanumKinematics.standard(0.0762, 0.25, 0.22)
    twist = np.array([1.5, 1.0, 2.0])
    out, factor = desaturate(kin.inverse_array(*twist), 20.0)
    back = kin.forward_array(out)
    np.testing.assert_allclose(back, twist * factor, atol=1e-12)
    assert factor < 1.0


def test_desaturate_rejects_nan() -> None:
    with pytest.raises(KinematicsError):
        desaturate(np.array([1.0, float("nan"), 0.0, 0.0]), 10.0)
    with pytest.raises(KinematicsError):
        desaturate(np.zeros(4), 0.0)


@given(vx=speeds, vy=speeds, wz=speeds)
def test_slip_residual_is_zero_for_rigid_body_wheel_speeds(vx: float, vy: float, wz: float) -> None:
    kin = MecanumKinematics.standard(0.0762, 0.25, 0.22)
    assert kin.slip_residual(kin.inverse_array(vx, vy, wz)) < 1e-9


@given(
    vx=speeds,
    vy=speeds,
    wz=speeds,
    error=st.lists(st.floats(min_value=-5, max_value=5), min_size=4, max_size=4),
)
def test_slip_residual_equals_out_of_range_part_of_injected_error(
    vx: float, vy: float, wz: float, error: list[float]
) -> None:
    kin = MecanumKinematics.standard(0.0762, 0.25, 0.22)
    e = np.array(error)
    measured = kin.inverse_array(vx, vy, wz) + e
    # For the X layout the left null space of T is spanned by n = (1, 1, -1, -1) / 2: the part
    # of e no twist explains is (n . e) n.
    n = np.array([1.0, 1.0, -1.0, -1.0]) / 2.0
    expected = (n @ e) * n
    np.testing.assert_allclose(kin.slip_residual_vector(measured), expected, atol=1e-9)
    assert kin.slip_residual(measured) == pytest.approx(abs(n @ e), abs=1e-9)


def test_named_wheels_round_trip() -> None:
    kin = MecanumKinematics.standard(0.1, 0.3, 0.2)
    speeds_ = kin.inverse(Twist(0.0, 1.0, 0.0))
    assert speeds_ == WheelSpeeds(-10.0, 10.0, 10.0, -10.0)
    assert speeds_[Wheel.FRONT_RIGHT] == 10.0
    assert list(speeds_.as_dict()) == [w.value for w in WHEEL_ORDER]
    assert WheelSpeeds.from_mapping(speeds_.as_dict()) == speeds_
    with pytest.raises(KeyError, match="rear_right"):
        WheelSpeeds.from_mapping({"front_left": 1, "front_right": 1, "rear_left": 1})
