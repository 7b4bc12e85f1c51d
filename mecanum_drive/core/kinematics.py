"""Mecanum-wheel kinematics: inverse and forward maps, desaturation and the slip residual.

Pure functions and immutable objects, no I/O.  The model is that of Taheri, Qiao and Ghaeminezhad
(2015), corrected where its typeset equations are wrong; every equation used, and every correction,
is in docs/kinematics.md (sections K1-K6 and C1-C9).

Two conventions meet here:

* The *reference* (general) model, :func:`reference_jacobian`, counts wheel ``i``'s angular speed
  positive when its centre moves along the wheel axis ``E_i``, the rolling direction, at angle
  ``beta_i + pi/2`` from the body x axis.
* This package counts a wheel's speed positive when that wheel *rolls the robot forward* (+x).
  :func:`forward_signs` gives the per-wheel sign ``s_i = sign(-sin beta_i)`` that converts the first
  into the second; with it, the reference model on the Table 1 angles equals the closed form
  (equation 19) exactly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WHEEL_ORDER, FloatArray, Wheel, WheelSpeeds
from mecanum_drive.errors import KinematicsError, SingularLayoutError

if TYPE_CHECKING:
    from mecanum_drive.config import RobotConfig

#: |sin(gamma)| below this makes a roller parallel to its wheel axis: no lateral force, singular.
_MIN_SIN_GAMMA = 1e-9
#: Relative singular-value threshold for the rank test of T.
_RANK_RTOL = 1e-9


@dataclass(frozen=True, slots=True)
class WheelGeometry:
    """One wheel of a general mecanum layout, with the reference's angles (Fig. 3, Table 1).

    :param name: the wheel's name.
    :param alpha_rad: angle between O->P_i (body centre to wheel centre) and the body x axis.
    :param beta_rad: angle between the wheel's axle axis S_i and the body x axis.
    :param gamma_rad: roller angle, between the roller's free direction and the wheel axis E_i.
    :param distance_m: l_i, distance from the body centre to the wheel centre.
    :param radius_m: r_i, wheel radius (hub centre to roller centre).
    """

    name: str
    alpha_rad: float
    beta_rad: float
    gamma_rad: float
    distance_m: float
    radius_m: float

    @property
    def position_m(self) -> tuple[float, float]:
        """(l_ix, l_iy): wheel centre in the body frame."""
        return (
            self.distance_m * math.cos(self.alpha_rad),
            self.distance_m * math.sin(self.alpha_rad),
        )


def reference_row(wheel: WheelGeometry) -> FloatArray:
    """Row i of the corrected equation 14 (reference sign convention), 1/(r_i) units of rad/m.

    omega_i = -1/(r_i sin g_i) [cos(b_i - g_i), sin(b_i - g_i), l_i sin(b_i - g_i - a_i)] . twist
    """
    if not (math.isfinite(wheel.radius_m) and wheel.radius_m > 0.0):
        raise KinematicsError(f"wheel {wheel.name!r}: radius_m must be > 0, got {wheel.radius_m!r}")
    if not (math.isfinite(wheel.distance_m) and wheel.distance_m >= 0.0):
        raise KinematicsError(
            f"wheel {wheel.name!r}: distance_m must be >= 0, got {wheel.distance_m!r}"
        )
    for field in ("alpha_rad", "beta_rad", "gamma_rad"):
        if not math.isfinite(getattr(wheel, field)):
            raise KinematicsError(f"wheel {wheel.name!r}: {field} must be finite")
    sin_g = math.sin(wheel.gamma_rad)
    if abs(sin_g) < _MIN_SIN_GAMMA:
        raise SingularLayoutError(
            f"wheel {wheel.name!r}: sin(gamma) = 0 (gamma = {wheel.gamma_rad!r} rad): rollers "
            "parallel to the rolling direction cannot transmit a lateral force"
        )
    bg = wheel.beta_rad - wheel.gamma_rad
    k = -1.0 / (wheel.radius_m * sin_g)
    return k * np.array(
        [math.cos(bg), math.sin(bg), wheel.distance_m * math.sin(bg - wheel.alpha_rad)],
        dtype=np.float64,
    )


def reference_jacobian(wheels: Sequence[WheelGeometry]) -> FloatArray:
    """The N x 3 inverse Jacobian T of the general model, in the reference's sign convention.

    :raises SingularLayoutError: fewer than 3 wheels, a wheel with sin(gamma) = 0, or rank(T) < 3.
    """
    if len(wheels) < 3:
        raise SingularLayoutError(f"a planar twist needs at least 3 wheels, got {len(wheels)}")
    names = [w.name for w in wheels]
    if len(set(names)) != len(names):
        raise KinematicsError(f"wheel names must be unique, got {names}")
    jac = np.vstack([reference_row(w) for w in wheels])
    check_rank(jac)
    return jac


def check_rank(jac: FloatArray) -> None:
    """Raise :class:`SingularLayoutError` unless the N x 3 matrix ``jac`` has rank 3."""
    if jac.ndim != 2 or jac.shape[1] != 3 or jac.shape[0] < 3:
        raise SingularLayoutError(f"T must be N x 3 with N >= 3, got shape {jac.shape}")
    if not np.all(np.isfinite(jac)):
        raise KinematicsError("T has non-finite entries")
    sv = np.linalg.svd(jac, compute_uv=False)
    if sv[-1] <= _RANK_RTOL * sv[0]:
        raise SingularLayoutError(
            f"wheel layout is singular: rank(T) < 3 (singular values {np.array2string(sv)}); "
            "some planar twist cannot be produced or observed"
        )


def forward_signs(wheels: Sequence[WheelGeometry]) -> FloatArray:
    """Per-wheel sign ``s_i = sign(-sin beta_i)`` from the reference convention to "positive
    rolls the robot forward".  The rolling axis E_i points at ``beta_i + pi/2``; its x component is
    ``-sin beta_i``.

    :raises KinematicsError: a wheel whose rolling axis is perpendicular to x (no "forward").
    """
    signs = []
    for w in wheels:
        ex = -math.sin(w.beta_rad)
        if abs(ex) < 1e-9:
            raise KinematicsError(
                f"wheel {w.name!r}: rolling axis is perpendicular to x (beta = {w.beta_rad!r} "
                "rad), so 'positive rolls forward' is undefined for it"
            )
        signs.append(math.copysign(1.0, ex))
    return np.array(signs, dtype=np.float64)


def standard_layout(
    wheel_radius_m: float,
    half_wheelbase_m: float,
    half_track_m: float,
    radius_scales: Mapping[Wheel, float] | None = None,
) -> tuple[WheelGeometry, ...]:
    """The four-wheel X layout as general-model wheels (Table 1, for any lx, ly).

    Table 1's alpha = +-pi/4, +-3pi/4 holds only for lx = ly; in general
    ``alpha_i = atan2(+-ly, +-lx)`` and ``l_i = hypot(lx, ly)`` (docs/kinematics.md, C8).
    The rollers of the front-left and rear-right wheels sit at gamma = -pi/4, the others at
    +pi/4 (Table 1 rows 0..3 are front-left, front-right, rear-left, rear-right).
    """
    lx, ly = half_wheelbase_m, half_track_m
    dist = math.hypot(lx, ly)
    scales = radius_scales or {}
    quarter = math.pi / 4.0
    spec = {
        # name: (sign of x, sign of y, beta, gamma)   -- Table 1, rows 0..3
        Wheel.FRONT_LEFT: (1.0, 1.0, math.pi / 2.0, -quarter),
        Wheel.FRONT_RIGHT: (1.0, -1.0, -math.pi / 2.0, quarter),
        Wheel.REAR_LEFT: (-1.0, 1.0, math.pi / 2.0, quarter),
        Wheel.REAR_RIGHT: (-1.0, -1.0, -math.pi / 2.0, -quarter),
    }
    out = []
    for wheel in WHEEL_ORDER:
        sx, sy, beta, gamma = spec[wheel]
        out.append(
            WheelGeometry(
                name=wheel.value,
                alpha_rad=math.atan2(sy * ly, sx * lx),
                beta_rad=beta,
                gamma_rad=gamma,
                distance_m=dist,
                radius_m=wheel_radius_m * scales.get(wheel, 1.0),
            )
        )
    return tuple(out)


def closed_form_jacobian(
    wheel_radius_m: float, half_wheelbase_m: float, half_track_m: float
) -> FloatArray:
    """Equation 19: the 4 x 3 inverse Jacobian of the X layout, rows in :data:`WHEEL_ORDER`.

    omega_fl = (vx - vy - k wz)/r, omega_fr = (vx + vy + k wz)/r,
    omega_rl = (vx + vy - k wz)/r, omega_rr = (vx - vy + k wz)/r,   k = lx + ly.
    """
    k = half_wheelbase_m + half_track_m
    r = wheel_radius_m
    return (
        np.array([[1.0, -1.0, -k], [1.0, 1.0, k], [1.0, 1.0, -k], [1.0, -1.0, k]], dtype=np.float64)
        / r
    )


def pseudo_inverse(jac: FloatArray) -> FloatArray:
    """T+ = (T^T T)^-1 T^T, the least-squares forward map (3 x N).  Checks rank first."""
    check_rank(jac)
    gram = jac.T @ jac
    fwd: FloatArray = np.asarray(np.linalg.solve(gram, jac.T), dtype=np.float64)
    return fwd


def desaturate(speeds_radps: FloatArray, max_speed_radps: float) -> tuple[FloatArray, float]:
    """Scale all wheel speeds by one common factor so none exceeds ``max_speed_radps``.

    One factor for all wheels keeps their ratios and so the direction of travel and the
    centre of rotation.  Returns the scaled speeds and the factor (1.0 when nothing was scaled).

    :raises KinematicsError: non-finite speeds or a non-positive limit.
    """
    scaled, factor = desaturate_values(
        np.asarray(speeds_radps, dtype=np.float64).tolist(), max_speed_radps
    )
    return np.array(scaled, dtype=np.float64), factor


def desaturate_values(
    speeds_radps: Sequence[float], max_speed_radps: float
) -> tuple[list[float], float]:
    """:func:`desaturate` on plain floats (the control loop's path: no numpy overhead for four
    values)."""
    if not (math.isfinite(max_speed_radps) and max_speed_radps > 0.0):
        raise KinematicsError(f"max_speed_radps must be finite and > 0, got {max_speed_radps!r}")
    peak = 0.0
    for value in speeds_radps:
        if not math.isfinite(value):
            raise KinematicsError("wheel speeds must be finite to desaturate")
        peak = max(peak, abs(value))
    if peak <= max_speed_radps:
        return list(speeds_radps), 1.0
    factor = max_speed_radps / peak
    # Rounding must never leave a wheel a hair above its limit.
    return [
        max(-max_speed_radps, min(max_speed_radps, value * factor)) for value in speeds_radps
    ], factor


class MecanumKinematics:
    """Inverse and forward kinematics of a mecanum layout, in the "positive rolls forward" sign
    convention, with the slip residual.

    Build with :meth:`standard` (the four-wheel X layout) or :meth:`from_layout` (any layout of
    N >= 3 wheels).  Array methods use the wheel order of :attr:`names`; for the standard layout
    that is :data:`WHEEL_ORDER`.
    """

    __slots__ = ("_fwd", "_jac", "_names", "_proj", "_rows")

    def __init__(self, jacobian: FloatArray, names: Sequence[str]) -> None:
        jac = np.array(jacobian, dtype=np.float64)
        if jac.shape[0] != len(names):
            raise KinematicsError(f"{jac.shape[0]} rows of T but {len(names)} wheel names")
        self._jac = jac
        self._jac.setflags(write=False)
        self._fwd = pseudo_inverse(jac)
        self._fwd.setflags(write=False)
        # Projection onto what no rigid-body twist explains: I - T T+.
        self._proj = np.eye(jac.shape[0]) - jac @ self._fwd
        self._proj.setflags(write=False)
        self._names = tuple(names)
        self._rows: tuple[tuple[float, float, float], ...] = tuple(
            (float(r[0]), float(r[1]), float(r[2])) for r in jac.tolist()
        )

    @classmethod
    def standard(
        cls,
        wheel_radius_m: float,
        half_wheelbase_m: float,
        half_track_m: float,
        radius_scales: Mapping[Wheel, float] | None = None,
        lateral_scale: float = 1.0,
    ) -> MecanumKinematics:
        """The four-wheel X layout (equation 19), wheels in :data:`WHEEL_ORDER`.

        :param radius_scales: calibrates each wheel's effective radius (default 1.0 each).
        :param lateral_scale: the body's true vy over the rollers' kinematic vy (lateral roller
            skid, docs/kinematics.md K7): T's vy column is divided by it, so the forward map
            multiplies its vy by it and the inverse divides the commanded vy by it.
        """
        for label, value in (
            ("wheel_radius_m", wheel_radius_m),
            ("half_wheelbase_m", half_wheelbase_m),
            ("half_track_m", half_track_m),
            ("lateral_scale", lateral_scale),
        ):
            if not (math.isfinite(value) and value > 0.0):
                raise KinematicsError(f"{label} must be finite and > 0, got {value!r}")
        jac = closed_form_jacobian(1.0, half_wheelbase_m, half_track_m)
        # K7: the wheels turn for vy / lateral_scale of kinematic strafe to give vy over the
        # ground.  Scaling a column of T scales the matching row of T+ inversely and leaves
        # T T+ (the slip residual) unchanged.
        jac[:, 1] /= lateral_scale
        scales = radius_scales or {}
        radii = np.array([wheel_radius_m * scales.get(w, 1.0) for w in WHEEL_ORDER])
        if not np.all(np.isfinite(radii) & (radii > 0.0)):
            raise KinematicsError(f"effective wheel radii must be > 0, got {radii.tolist()}")
        return cls(jac / radii[:, None], [w.value for w in WHEEL_ORDER])

    @classmethod
    def from_layout(cls, wheels: Sequence[WheelGeometry]) -> MecanumKinematics:
        """Any layout of N >= 3 mecanum wheels (general model, equations 1-15, corrected)."""
        jac = reference_jacobian(wheels) * forward_signs(wheels)[:, None]
        return cls(jac, [w.name for w in wheels])

    @property
    def names(self) -> tuple[str, ...]:
        """Wheel names in array order."""
        return self._names

    @property
    def inverse_jacobian(self) -> FloatArray:
        """T (N x 3, read-only): wheel speeds (rad/s) = T @ (vx, vy, wz)."""
        return self._jac

    @property
    def forward_matrix(self) -> FloatArray:
        """T+ (3 x N, read-only): (vx, vy, wz) = T+ @ wheel speeds, least squares."""
        return self._fwd

    def inverse_values(self, vx: float, vy: float, wz: float) -> list[float]:
        """:meth:`inverse_array` on plain floats (the control loop's path)."""
        return [a * vx + b * vy + c * wz for a, b, c in self._rows]

    def inverse_array(self, vx: float, vy: float, wz: float) -> FloatArray:
        """Wheel speeds in rad/s (array order) for a body twist (m/s, m/s, rad/s)."""
        return self._jac @ np.array((vx, vy, wz), dtype=np.float64)

    def forward_array(self, speeds_radps: FloatArray) -> FloatArray:
        """Least-squares body twist (vx, vy, wz) for wheel speeds in rad/s (array order)."""
        return self._fwd @ np.asarray(speeds_radps, dtype=np.float64)

    def inverse(self, twist: Twist) -> WheelSpeeds:
        """Named wheel speeds (rad/s) for a body twist.  Four-wheel layouts only."""
        return WheelSpeeds.from_array(self.inverse_array(twist.vx, twist.vy, twist.wz))

    def forward(self, speeds: WheelSpeeds) -> Twist:
        """Least-squares body twist for named wheel speeds.  Four-wheel layouts only."""
        vx, vy, wz = self.forward_array(speeds.as_array())
        return Twist(float(vx), float(vy), float(wz))

    def slip_residual_vector(self, speeds_radps: FloatArray) -> FloatArray:
        """omega - T T+ omega (rad/s): the part of the wheel speeds no rigid-body twist explains."""
        return self._proj @ np.asarray(speeds_radps, dtype=np.float64)

    def slip_residual(self, speeds_radps: FloatArray) -> float:
        """Euclidean norm (rad/s) of :meth:`slip_residual_vector`; 0 for consistent wheels."""
        return float(np.linalg.norm(self.slip_residual_vector(speeds_radps)))


def kinematics_from_config(cfg: RobotConfig) -> MecanumKinematics:
    """The host's four-wheel model of a robot configuration: nominal radius times
    ``radius_scale``, and ``geometry.lateral_scale`` (the controller and the odometry both build
    theirs here, so they share one model)."""
    geo = cfg.geometry
    return MecanumKinematics.standard(
        geo.wheel_radius_m,
        geo.half_wheelbase_m,
        geo.half_track_m,
        radius_scales={w: c.radius_scale for w, c in cfg.wheels.items()},
        lateral_scale=geo.lateral_scale,
    )
