"""The wheels' ground contact: which body twist the four rolling wheels give, by traction.

Pure: plain matrices in, plain matrices out; no clock, no state.  The model (docs/sim.md,
"Traction") is quasi-static: the chassis has no dynamics of its own, the contacts decide.

Each wheel ``i`` rolls at ``omega_i`` (wheel sign, rad/s) and its rollers constrain the body twist
``t = (vx, vy, wz)`` by ``J_i t = omega_i`` (``J`` the inverse kinematics, one row per wheel).  A
wheel's traction ``f_i`` (1 grips, 0 none) decides how that constraint counts:

1. wheels with ``f_i = 1`` grip: their constraints hold (least squares over them, exact for three,
   the ordinary four-wheel fit when all grip);
2. wheels with ``0 < f_i < 1`` slip: they decide only what the gripping wheels leave open, by
   least squares weighted by ``f_i`` (a viscous contact: the force balance
   ``sum_i f_i J_i^T (omega_i - J_i t) = 0`` over those directions);
3. directions no wheel constrains keep the previous twist (no horizontal force acts: the body
   coasts), the nearest twist to it in the chassis's kinetic-energy metric
   ``M = diag(1, 1, rho^2)`` (Gauss's least constraint).

Each level is a least-squares problem over the solution set of the level before, so the result is
linear: ``t = A omega + B t_prev``, with ``A`` (3 x 4) and ``B`` (3 x 3) fixed while the
tractions stay the same (:func:`traction_map`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FloatArray = np.ndarray[tuple[int, ...], np.dtype[np.float64]]

#: A traction at or above this grips (a float read from YAML may miss 1.0 by a rounding).
GRIP_TRACTION = 1.0 - 1e-12

#: Singular values below this times the largest of ``J M^(-1/2)`` count as zero: an absolute
#: cut, since a projection that should vanish leaves rounding a relative one would blow up.
_RTOL = 1e-9


@dataclass(frozen=True, slots=True)
class TractionMap:
    """The body twist as a linear function of the wheels' rolling speeds and the last twist.

    :param rolling_gain: ``A``, 3 x 4: twist (m/s, m/s, rad/s) per rolling speed (rad/s).
    :param coast_gain: ``B``, 3 x 3: the part of the previous twist that carries over (zero once
        the contacts fix all three directions).
    """

    rolling_gain: FloatArray
    coast_gain: FloatArray

    @property
    def coasts(self) -> bool:
        """True when some direction of the twist is set by no wheel (it keeps its last value)."""
        return bool(np.any(self.coast_gain != 0.0))


def _pinv(matrix: FloatArray, tol: float) -> FloatArray:
    """Moore-Penrose pseudo-inverse, singular values below ``tol`` (absolute) taken as zero."""
    if matrix.size == 0:
        return np.zeros((matrix.shape[1], matrix.shape[0]))
    u, sv, vt = np.linalg.svd(matrix, full_matrices=False)
    inv = np.divide(1.0, sv, out=np.zeros_like(sv), where=sv > tol)
    result: FloatArray = (vt.T * inv) @ u.T
    return result


def traction_map(
    inverse_jacobian: FloatArray, traction: FloatArray, gyration_radius_m: float
) -> TractionMap:
    """The linear map from rolling speeds (and the last twist) to the body twist.

    :param inverse_jacobian: ``J``, 4 x 3: wheel rolling speed (rad/s) per body twist.
    :param traction: each wheel's traction fraction in [0, 1], in the rows' order.
    :param gyration_radius_m: ``rho`` of the chassis (``sqrt(I / m)``), m: how a yaw rate weighs
        against a speed where the body coasts.
    :raises ValueError: a traction outside [0, 1] or a non-positive ``rho``.
    """
    jac = np.asarray(inverse_jacobian, dtype=float)
    frac = np.asarray(traction, dtype=float)
    if frac.shape != (jac.shape[0],) or not np.all((frac >= 0.0) & (frac <= 1.0)):
        raise ValueError(f"traction must be {jac.shape[0]} fractions in [0, 1], got {frac!r}")
    if not gyration_radius_m > 0.0:
        raise ValueError(f"gyration_radius_m must be > 0, got {gyration_radius_m!r}")
    n_wheels = jac.shape[0]
    # In u = M^(1/2) t the coasting level is a plain Euclidean distance.
    scale = np.array([1.0, 1.0, gyration_radius_m])
    jac_u = jac / scale  # J M^(-1/2)
    tol = _RTOL * float(np.linalg.norm(jac_u, 2))
    grip = frac >= GRIP_TRACTION
    slip = (frac > 0.0) & ~grip
    select_grip = np.eye(n_wheels)[grip]
    weight = np.sqrt(frac[slip])[:, None]
    select_slip = weight * np.eye(n_wheels)[slip]
    a1 = jac_u[grip]
    a2 = weight * jac_u[slip]
    # Level 1: least squares over the gripping wheels (minimum norm where they leave freedom).
    p1_inv = _pinv(a1, tol)
    u1 = p1_inv @ select_grip  # 3 x 4: u1 = u1_map @ omega
    null1 = np.eye(3) - p1_inv @ a1
    # Level 2: the slipping wheels, weighted, over what level 1 leaves open.
    c = a2 @ null1
    u2 = u1 + _pinv(c, tol) @ (select_slip - a2 @ u1)
    # Level 3: what neither fixes keeps the previous twist (orthogonal projector onto it).
    stacked = np.vstack([a1, a2])
    free = np.eye(3) - _pinv(stacked, tol) @ stacked
    free[np.abs(free) < 1e-12] = 0.0
    rolling = ((np.eye(3) - free) @ u2) / scale[:, None]
    coast = (free * scale[None, :]) / scale[:, None]
    return TractionMap(rolling, coast)
