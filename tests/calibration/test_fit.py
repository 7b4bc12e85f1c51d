"""The calibration fit (mecanum_drive/core/calibration.py) on synthetic legs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mecanum_drive.core.calibration import (
    CalibrationError,
    FitParameter,
    Geometry,
    Leg,
    LegMotion,
    fit_geometry,
    geometry_patch,
    twist_integral,
)
from mecanum_drive.core.kinematics import MecanumKinematics
from mecanum_drive.core.se2 import Twist, arc_displacement
from mecanum_drive.core.wheels import WHEEL_ORDER

R = 0.0762
NOMINAL = Geometry(R, (1.0, 1.0, 1.0, 1.0), 0.47, 1.0)
#: 3 % on two wheels, lx + ly 5 % long, 12 % lateral skid.
TRUE = Geometry(R, (1.03, 1.0, 0.97, 1.0), 0.47 * 1.05, 0.88)
#: Twist integrals (Ux m, Uy m, Ut rad) of the default sequence: 1 m, 1 m, 180 deg each way.
SEQUENCE = {
    "forward": (1.0, 0.0, 0.0),
    "back": (-1.0, 0.0, 0.0),
    "strafe_left": (0.0, 1.0, 0.0),
    "strafe_right": (0.0, -1.0, 0.0),
    "rotate_ccw": (0.0, 0.0, math.pi),
    "rotate_cw": (0.0, 0.0, -math.pi),
}


def _kinematics(geo: Geometry) -> MecanumKinematics:
    # lx : ly = 0.25 : 0.22 as in the default configuration.
    lx = geo.lx_plus_ly_m * 0.25 / 0.47
    scales = dict(zip(WHEEL_ORDER, geo.radius_scales, strict=True))
    return MecanumKinematics.standard(
        geo.wheel_radius_m, lx, geo.lx_plus_ly_m - lx, scales, lateral_scale=geo.lateral_scale
    )


def _leg(name: str, u: tuple[float, float, float], true: Geometry, *, known: bool = True) -> Leg:
    """A leg commanded as the twist integral ``u`` by the host's nominal model: the wheels turn
    as NOMINAL's inverse says, and the true robot, whose wheels then disagree, moves by the
    least-squares twist of the wheels' rolling over the ground (equal traction)."""
    rot = _kinematics(NOMINAL).inverse_array(*u)
    # The least squares over the ground: each wheel's rolling r rho dphi weighs the same.
    g = [true.wheel_radius_m * s * a for s, a in zip(true.radius_scales, rot, strict=True)]
    ux = sum(g) / 4.0
    uy = true.lateral_scale * (-g[0] + g[1] + g[2] - g[3]) / 4.0
    ut = (-g[0] + g[1] - g[2] + g[3]) / (4.0 * true.lx_plus_ly_m)
    dx, dy, dth = arc_displacement(Twist(ux, uy, ut), 1.0)
    motion = LegMotion(dth, dx, dy) if known else LegMotion(dth)
    return Leg(name, (rot[0], rot[1], rot[2], rot[3]), motion)


def _legs(true: Geometry, drift: float = 0.0) -> list[Leg]:
    # A little drift in every leg (wrong geometry never drives a pure leg).
    return [
        _leg(n, (ux + drift * 0.3, uy - drift * 0.2, ut + drift), true)
        for n, (ux, uy, ut) in SEQUENCE.items()
    ]


def test_fit_recovers_the_true_geometry_exactly() -> None:
    fit = fit_geometry(_legs(TRUE, drift=0.03), NOMINAL)
    np.testing.assert_allclose(fit.geometry.radius_scales, TRUE.radius_scales, rtol=1e-10)
    assert fit.geometry.lx_plus_ly_m == pytest.approx(TRUE.lx_plus_ly_m, rel=1e-10)
    assert fit.geometry.lateral_scale == pytest.approx(0.88, rel=1e-10)
    assert fit.residual_m < 1e-12
    assert max(fit.leg_residuals_m) < 1e-12
    # The default sequence separates the six unknowns well.
    assert fit.condition < 10.0


def test_twist_integral_inverts_the_arc() -> None:
    dx, dy, dth = arc_displacement(Twist(0.2, -0.1, 2.5), 1.0)
    ux, uy, ut = twist_integral(LegMotion(dth, dx, dy))
    assert (ux, uy, ut) == pytest.approx((0.2, -0.1, 2.5), abs=1e-12)
    with pytest.raises(CalibrationError, match="whole turn"):
        twist_integral(LegMotion(2 * math.pi, 0.0, 0.0))


def test_fit_without_strafe_legs_is_refused_as_ill_conditioned() -> None:
    legs = [leg for leg in _legs(TRUE) if not leg.name.startswith("strafe")]
    with pytest.raises(CalibrationError, match="lateral_scale"):
        fit_geometry(legs, NOMINAL)


def test_fit_with_tiny_strafe_is_refused_as_ill_conditioned() -> None:
    legs = [leg for leg in _legs(TRUE) if not leg.name.startswith("strafe")]
    legs.append(_leg("strafe_left", (0.0, 1e-6, 0.0), TRUE))
    with pytest.raises(CalibrationError, match="ill-conditioned"):
        fit_geometry(legs, NOMINAL)


def test_fit_of_lx_plus_ly_only_from_yaw_alone() -> None:
    # An IMU gives the rotation legs' angle only: their translations are unknowns of their own.
    true = Geometry(R, NOMINAL.radius_scales, 0.47 * 1.05, 1.0)
    legs = [
        _leg("rotate_ccw", (0.01, -0.02, math.pi), true, known=False),
        _leg("rotate_cw", (-0.01, 0.0, -math.pi), true, known=False),
    ]
    fit = fit_geometry(legs, NOMINAL, {FitParameter.LX_PLUS_LY})
    assert fit.geometry.lx_plus_ly_m == pytest.approx(0.4935, rel=1e-9)
    assert fit.geometry.radius_scales == NOMINAL.radius_scales
    # Radius scales cannot come from yaw alone: the scale of the translation is unknown.
    with pytest.raises(CalibrationError):
        fit_geometry(legs, NOMINAL)


def test_fit_refuses_a_wheel_turning_the_wrong_way() -> None:
    legs = _legs(TRUE)
    flipped = [
        Leg(leg.name, (-leg.wheel_rotation_rad[0], *leg.wheel_rotation_rad[1:]), leg.motion)
        for leg in legs
    ]
    with pytest.raises(CalibrationError, match="direction"):
        fit_geometry(flipped, NOMINAL)


def test_leg_residual_names_the_inconsistent_leg() -> None:
    legs = _legs(TRUE)
    bad = legs[0]
    legs[0] = Leg(bad.name, bad.wheel_rotation_rad, LegMotion(0.0, 1.1, 0.0))
    fit = fit_geometry(legs, NOMINAL)
    assert int(np.argmax(fit.leg_residuals_m)) == 0


def test_patch_has_only_the_changed_keys_and_keeps_lx_ly_ratio() -> None:
    fit = fit_geometry(_legs(Geometry(R, (1.03, 1.0, 1.0, 1.0), 0.47 * 1.05, 1.0)), NOMINAL)
    current = {
        "geometry.half_wheelbase_m": 0.25,
        "geometry.half_track_m": 0.22,
        "geometry.lateral_scale": 1.0,
        **{f"wheels.{w}.radius_scale": 1.0 for w in ("front_left", "front_right", "rear_left")},
        "wheels.rear_right.radius_scale": 1.0,
    }
    patch = geometry_patch(fit, 0.25, 0.22, current)
    # lx + ly = 0.4935 split 0.25 : 0.22 -> 0.2625, 0.231.
    assert patch == {
        "geometry": {"half_wheelbase_m": 0.2625, "half_track_m": 0.231},
        "wheels": {"front_left": {"radius_scale": 1.03}},
    }
