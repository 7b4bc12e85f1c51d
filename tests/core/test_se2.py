"""Exact SE(2) integration, the body-to-odom rotation and angle wrapping."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_drive.core.se2 import Pose2D, Twist, body_to_odom, integrate, wrap_angle


def test_body_to_odom_is_a_rotation() -> None:
    # Heading 90 deg: body forward is odom +y, body left is odom -x.
    assert body_to_odom(math.pi / 2, 1.0, 0.0) == pytest.approx((0.0, 1.0))
    assert body_to_odom(math.pi / 2, 0.0, 1.0) == pytest.approx((-1.0, 0.0))
    # The reference's typeset matrix [[c, -s], [-s, c]] would give (0, -1) for the first case.


def test_integrate_full_circle_returns_to_start() -> None:
    # vx = 1 m/s, wz = 1 rad/s: a circle of radius 1 m; after 2 pi s the robot is back.
    pose = integrate(Pose2D.origin(), Twist(1.0, 0.0, 1.0), 2 * math.pi)
    assert (pose.x, pose.y) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert pose.theta == pytest.approx(0.0, abs=1e-12)


def test_integrate_quarter_arc_analytic() -> None:
    # Quarter circle radius R = v / w = 2 m to the left: ends at (R, R) heading pi/2.
    pose = integrate(Pose2D.origin(), Twist(1.0, 0.0, 0.5), math.pi)
    assert (pose.x, pose.y, pose.theta) == pytest.approx((2.0, 2.0, math.pi / 2), abs=1e-12)


def test_integrate_strafing_arc_analytic() -> None:
    # Pure lateral velocity vy while turning: the body moves on a circle of radius vy / w about
    # (-vy / w, 0); closed form x = -(vy / w)(1 - cos wt), y = (vy / w) sin wt.
    vy, w, t = 0.5, 0.25, 3.0
    pose = integrate(Pose2D.origin(), Twist(0.0, vy, w), t)
    assert pose.x == pytest.approx(-(vy / w) * (1 - math.cos(w * t)), abs=1e-12)
    assert pose.y == pytest.approx((vy / w) * math.sin(w * t), abs=1e-12)


@given(
    vx=st.floats(-2, 2),
    vy=st.floats(-2, 2),
    wz=st.floats(-3, 3),
    theta=st.floats(-math.pi, math.pi),
    n=st.integers(1, 50),
)
def test_integration_composes_exactly(
    vx: float, vy: float, wz: float, theta: float, n: int
) -> None:
    # Constant twist: n small exact steps equal one big step.
    start = Pose2D(1.0, -2.0, theta)
    one = integrate(start, Twist(vx, vy, wz), 1.0)
    many = start
    for _ in range(n):
        many = integrate(many, Twist(vx, vy, wz), 1.0 / n)
    assert (many.x, many.y) == pytest.approx((one.x, one.y), abs=1e-9)
    assert wrap_angle(many.theta - one.theta) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("wz", [0.99e-6, 1.01e-6, 1e-9, 0.0, -0.99e-6])
def test_small_angle_branch_matches_closed_form(wz: float) -> None:
    # Closed form x = (vx sin a - vy (1 - cos a)) / w with a = w t; the series branch (|a| < 1e-6)
    # must agree with it to well below a micrometre.
    vx, vy, t = 1.0, 0.3, 1.0
    pose = integrate(Pose2D.origin(), Twist(vx, vy, wz), t)
    if wz == 0.0:
        expected = (vx * t, vy * t)
    else:
        a = wz * t
        expected = (
            (vx * math.sin(a) - vy * (1 - math.cos(a))) / wz,
            (vx * (1 - math.cos(a)) + vy * math.sin(a)) / wz,
        )
    assert (pose.x, pose.y) == pytest.approx(expected, abs=1e-9)


@given(st.floats(-100, 100))
def test_wrap_angle_range(angle: float) -> None:
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    assert math.sin(wrapped) == pytest.approx(math.sin(angle), abs=1e-9)
    assert math.cos(wrapped) == pytest.approx(math.cos(angle), abs=1e-9)


def test_wrap_angle_boundaries() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
