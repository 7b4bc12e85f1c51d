"""The calibration fit: wheel radius scales, lx + ly and the lateral scale from driven legs.

Pure: the legs' wheel rotations and true displacements go in, the fitted geometry comes out; no
clock, bus or file (``mecanum-drive calibrate`` drives the legs: docs/calibration.md).

Each wheel rolls ``g_i = r rho_i dphi_i`` over the ground in a leg (``dphi_i`` its rotation,
positive rolls forward).  Four wheels that disagree with any rigid motion slip (a wrong radius
makes them disagree); with equal traction the body follows the least-squares twist of the four
(the forward map, docs/kinematics.md K3 and K7), so the time integral ``U = (Ux, Uy, Ut)`` of the
body twist over the leg obeys

    sum_i g_i = 4 Ux,   sum_i a_i g_i = 4 sigma Uy,   sum_i b_i g_i = 4 k Ut,
    a = (-1, 1, 1, -1), b = (-1, 1, -1, 1),  k = lx + ly,  sigma = 1 / lateral_scale

three equations per leg, linear in ``(rho_1..4, sigma, k)``, solved by least squares over all
legs (docs/calibration.md, C1-C3).  The fourth combination of the wheels (front pair against rear
pair) is what slips and is not used.  ``U`` follows from the leg's displacement in its start
frame by the SE(2) logarithm (exact when the twist keeps its direction over the leg, as a
commanded leg's ramp does).  A leg whose translation is unknown (an IMU gives only the angle)
gives only the last equation.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mecanum_drive.core.se2 import Twist, arc_displacement
from mecanum_drive.core.wheels import WHEEL_ORDER, FloatArray
from mecanum_drive.errors import MecanumDriveError

#: Signs of vy and of k wz in each wheel's row of equation 19, in WHEEL_ORDER.
_VY_SIGN = (-1.0, 1.0, 1.0, -1.0)
_WZ_SIGN = (-1.0, 1.0, -1.0, 1.0)
#: A fit whose (column-normalised) design matrix has a larger condition number is refused.
DEFAULT_MAX_CONDITION = 1000.0
#: The SE(2) logarithm is refused this close to a full turn (no translation is observable).
_MIN_ARC_GAIN = 0.2


class CalibrationError(MecanumDriveError, ValueError):
    """The legs cannot give a trustworthy fit (ill-conditioned, a bad or faulty leg)."""


class FitParameter(enum.StrEnum):
    """What a fit may estimate; the others stay at the given geometry's values."""

    RADIUS_SCALES = "radius_scales"
    LX_PLUS_LY = "lx_plus_ly"
    LATERAL_SCALE = "lateral_scale"


ALL_PARAMETERS = frozenset(FitParameter)


@dataclass(frozen=True, slots=True)
class LegMotion:
    """The true displacement of one leg in the frame the robot had at its start.

    :param dtheta_rad: heading change, rad, not wrapped (a 270 degree turn is 4.71).
    :param dx_m: forward displacement, m; None (with ``dy_m``) when unknown.
    :param dy_m: leftward displacement, m; None (with ``dx_m``) when unknown.
    """

    dtheta_rad: float
    dx_m: float | None = None
    dy_m: float | None = None

    def __post_init__(self) -> None:
        if (self.dx_m is None) != (self.dy_m is None):
            raise CalibrationError("a leg's dx_m and dy_m are known together or not at all")
        for label, value in (
            ("dtheta_rad", self.dtheta_rad),
            ("dx_m", self.dx_m),
            ("dy_m", self.dy_m),
        ):
            if value is not None and not math.isfinite(value):
                raise CalibrationError(f"a leg's {label} must be finite, got {value!r}")

    @property
    def translation_known(self) -> bool:
        return self.dx_m is not None


@dataclass(frozen=True, slots=True)
class Leg:
    """One driven leg.

    :param name: its name in the sequence (``forward``, ``strafe_left``, ...).
    :param wheel_rotation_rad: each wheel's rotation over the leg, rad, positive rolls the robot
        forward, in :data:`WHEEL_ORDER`.
    :param motion: the leg's true displacement.
    """

    name: str
    wheel_rotation_rad: tuple[float, float, float, float]
    motion: LegMotion


@dataclass(frozen=True, slots=True)
class Geometry:
    """The calibrated quantities of the four-wheel X layout.

    :param wheel_radius_m: the nominal radius (not fitted: the scales are relative to it).
    :param radius_scales: each wheel's effective radius over the nominal, in WHEEL_ORDER.
    :param lx_plus_ly_m: the effective half wheelbase plus half track, m.
    :param lateral_scale: true strafe over the rollers' kinematic strafe (docs K7).
    """

    wheel_radius_m: float
    radius_scales: tuple[float, float, float, float]
    lx_plus_ly_m: float
    lateral_scale: float = 1.0


@dataclass(frozen=True, slots=True)
class CalibrationFit:
    """The result of :func:`fit_geometry`.

    :param geometry: the fitted geometry (unfitted quantities as given).
    :param fitted: what was estimated.
    :param leg_residuals_m: RMS of each leg's four rolling-distance residuals, m.
    :param residual_m: RMS over every equation, m.
    :param condition: condition number of the column-normalised design matrix.
    :param path_m: the rolling distance of the wheels over all legs (mean |r rho dphi|
        summed), m: what the residuals compare with.
    """

    geometry: Geometry
    fitted: frozenset[FitParameter]
    leg_residuals_m: tuple[float, ...]
    residual_m: float
    condition: float
    path_m: float


def twist_integral(motion: LegMotion) -> tuple[float | None, float | None, float]:
    """The leg's body-twist integral ``(Ux, Uy, Ut)`` from its start-frame displacement: the
    SE(2) logarithm (``dx, dy = V(Ut) (Ux, Uy)``, V the arc matrix of
    :func:`~mecanum_drive.core.se2.arc_displacement`).

    :raises CalibrationError: a turn too close to a whole number of turns (V is singular).
    """
    ut = motion.dtheta_rad
    if motion.dx_m is None or motion.dy_m is None:
        return None, None, ut
    col_x = arc_displacement(Twist(1.0, 0.0, ut), 1.0)
    col_y = arc_displacement(Twist(0.0, 1.0, ut), 1.0)
    arc = np.array([[col_x[0], col_y[0]], [col_x[1], col_y[1]]])
    gain = float(np.linalg.svd(arc, compute_uv=False)[-1])
    if gain < _MIN_ARC_GAIN:
        raise CalibrationError(
            f"a turn of {math.degrees(ut):.0f} deg is too close to a whole turn: its "
            "translation cannot be told from the path (turn less, e.g. 180 deg)"
        )
    ux, uy = np.linalg.solve(arc, [motion.dx_m, motion.dy_m])
    return float(ux), float(uy), ut


def fit_geometry(
    legs: Sequence[Leg],
    prior: Geometry,
    parameters: Collection[FitParameter] = ALL_PARAMETERS,
    *,
    max_condition: float = DEFAULT_MAX_CONDITION,
) -> CalibrationFit:
    """Least squares of the rolling constraints over ``legs`` (module docstring, C1-C3).

    :param prior: the geometry the unfitted quantities are taken from (the configuration's).
    :param parameters: what to estimate.
    :param max_condition: refuse a fit whose scaled design matrix is worse conditioned.
    :raises CalibrationError: no legs or parameters, a non-finite input, or an ill-conditioned
        fit (the legs do not observe what is asked: say which).
    """
    chosen = frozenset(parameters)
    if not legs:
        raise CalibrationError("no legs to fit")
    if not chosen:
        raise CalibrationError("nothing to fit")
    radius = prior.wheel_radius_m
    fit_rho = FitParameter.RADIUS_SCALES in chosen
    fit_sigma = FitParameter.LATERAL_SCALE in chosen
    fit_k = FitParameter.LX_PLUS_LY in chosen
    names: list[str] = []
    if fit_rho:
        names += [f"radius_scale.{w.value}" for w in WHEEL_ORDER]
    if fit_sigma:
        names.append("lateral_scale")
    if fit_k:
        names.append("lx_plus_ly")
    col_sigma = 4 if fit_rho else 0
    col_k = col_sigma + (1 if fit_sigma else 0)
    sigma0 = 1.0 / prior.lateral_scale
    rows: list[list[float]] = []
    rhs: list[float] = []
    leg_rows: list[list[int]] = []
    path = 0.0
    for leg in legs:
        if not all(math.isfinite(a) for a in leg.wheel_rotation_rad):
            raise CalibrationError(f"leg {leg.name!r}: a wheel rotation is not finite")
        ux, uy, ut = twist_integral(leg.motion)
        rolled = [radius * a for a in leg.wheel_rotation_rad]
        path += sum(abs(d) for d in rolled) / 4.0
        mine = []
        # C2: sum_i c_i r dphi_i rho_i - 4 U = 0 for (c, U) = (1, Ux), (a, sigma Uy), (b, k Ut);
        # a leg of unknown translation gives only the last.
        for signs, measured, fitted, col, fixed in (
            ((1.0, 1.0, 1.0, 1.0), ux, False, -1, 1.0),
            (_VY_SIGN, uy, fit_sigma, col_sigma, sigma0),
            (_WZ_SIGN, ut, fit_k, col_k, prior.lx_plus_ly_m),
        ):
            if measured is None:
                continue
            row = [0.0] * len(names)
            target = 0.0
            for i in range(4):
                term = signs[i] * rolled[i]
                if fit_rho:
                    row[i] = term
                else:
                    target -= term * prior.radius_scales[i]
            if fitted:
                row[col] = -4.0 * measured
            else:
                target += 4.0 * measured * fixed
            mine.append(len(rows))
            rows.append(row)
            rhs.append(target)
        leg_rows.append(mine)
    design = np.array(rows, dtype=np.float64)
    y = np.array(rhs, dtype=np.float64)
    prior_values = {
        **{f"radius_scale.{w.value}": prior.radius_scales[i] for i, w in enumerate(WHEEL_ORDER)},
        "lateral_scale": sigma0,
        "lx_plus_ly": prior.lx_plus_ly_m,
    }
    solution, condition = _solve(design, y, names, [prior_values[n] for n in names], max_condition)
    # Residuals as mean rolling distance per wheel (the equations are sums over four), m.
    residuals = (design @ solution - y) / 4.0
    per_leg = tuple(
        float(math.sqrt(np.mean(residuals[idx] ** 2))) if idx else 0.0 for idx in leg_rows
    )
    values = dict(zip(names, solution.tolist(), strict=True))
    scales = prior.radius_scales
    if fit_rho:
        scales = (
            values["radius_scale.front_left"],
            values["radius_scale.front_right"],
            values["radius_scale.rear_left"],
            values["radius_scale.rear_right"],
        )
    lateral_scale = prior.lateral_scale
    if fit_sigma:
        if not values["lateral_scale"] > 0.0:
            raise CalibrationError(
                f"the strafe legs give 1/lateral_scale = {values['lateral_scale']:.4g}, not > 0: "
                "did the robot strafe the other way?"
            )
        lateral_scale = 1.0 / values["lateral_scale"]
    k = values.get("lx_plus_ly", prior.lx_plus_ly_m)
    geometry = Geometry(radius, scales, k, lateral_scale)
    _check_plausible(geometry)
    return CalibrationFit(
        geometry=geometry,
        fitted=chosen,
        leg_residuals_m=per_leg,
        residual_m=float(math.sqrt(np.mean(residuals**2))),
        condition=condition,
        path_m=path,
    )


def _solve(
    design: FloatArray,
    y: FloatArray,
    names: Sequence[str],
    scales: Sequence[float],
    max_condition: float,
) -> tuple[FloatArray, float]:
    """Least squares with each column scaled by its parameter's prior value (each column is
    then the rolling distance, m, that a 100 % change of its parameter makes; a nuisance
    translation's column is per metre).  The condition number of that matrix compares
    parameters in one unit, so a leg too short to observe its parameter shows as a large one."""
    if design.shape[0] < design.shape[1]:
        raise CalibrationError(
            f"{design.shape[0]} equations for {design.shape[1]} unknowns: drive more legs"
        )
    col_scale = np.ones(design.shape[1])
    col_scale[: len(scales)] = scales
    scaled = design * col_scale
    for j, name in enumerate(names):
        if not np.any(scaled[:, j]):
            raise CalibrationError(f"no leg observes {name} (drive the legs that move it)")
    sv = np.linalg.svd(scaled, compute_uv=False)
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf
    if not condition <= max_condition:
        raise CalibrationError(
            f"the fit is ill-conditioned (condition {condition:.3g} > {max_condition:g}): the "
            "legs do not separate " + ", ".join(names) + " (drive every leg of the sequence, "
            "with distances and angles well above the measurement error)"
        )
    z, *_ = np.linalg.lstsq(scaled, y, rcond=None)
    solution: FloatArray = np.asarray(z * col_scale, dtype=np.float64)
    return solution, condition


def _check_plausible(geometry: Geometry) -> None:
    if not all(math.isfinite(s) and s > 0.0 for s in geometry.radius_scales):
        raise CalibrationError(
            f"fitted radius scales {[round(s, 4) for s in geometry.radius_scales]} are not all "
            "> 0: a wheel's rotation has the wrong sign (wheels.<name>.direction?)"
        )
    if not (math.isfinite(geometry.lx_plus_ly_m) and geometry.lx_plus_ly_m > 0.0):
        raise CalibrationError(
            f"fitted lx + ly = {geometry.lx_plus_ly_m:.4g} m is not > 0: did the robot turn "
            "the other way?"
        )


def geometry_patch(
    fit: CalibrationFit,
    half_wheelbase_m: float,
    half_track_m: float,
    current: Mapping[str, float],
    *,
    digits: int = 4,
) -> dict[str, dict[str, object]]:
    """The configuration keys the fit changes, as nested plain data (``geometry`` and
    ``wheels``), rounded to ``digits`` decimals (radius and lateral scales) or 0.1 mm
    (lengths).  lx + ly is split keeping the configured ratio lx : ly (the legs observe only
    the sum: docs/calibration.md).

    :param current: the configuration's values by dotted key (``geometry.half_track_m``,
        ``wheels.front_left.radius_scale``, ...); a key whose rounded value equals it is left
        out.
    """
    geo = fit.geometry
    values: dict[str, float] = {}
    if FitParameter.LX_PLUS_LY in fit.fitted:
        ratio = geo.lx_plus_ly_m / (half_wheelbase_m + half_track_m)
        values["geometry.half_wheelbase_m"] = round(half_wheelbase_m * ratio, 4)
        values["geometry.half_track_m"] = round(half_track_m * ratio, 4)
    if FitParameter.LATERAL_SCALE in fit.fitted:
        values["geometry.lateral_scale"] = round(geo.lateral_scale, digits)
    if FitParameter.RADIUS_SCALES in fit.fitted:
        for wheel, scale in zip(WHEEL_ORDER, geo.radius_scales, strict=True):
            values[f"wheels.{wheel.value}.radius_scale"] = round(scale, digits)
    patch: dict[str, dict[str, object]] = {}
    for key, value in values.items():
        if key in current and round(current[key], 4) == value:
            continue
        section, _, rest = key.partition(".")
        node: dict[str, object] = patch.setdefault(section, {})
        *parents, leaf = rest.split(".")
        for parent in parents:
            child = node.setdefault(parent, {})
            assert isinstance(child, dict)
            node = child
        node[leaf] = value
    return patch
