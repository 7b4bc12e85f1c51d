"""The planar constant-twist EKF: state transition, its Jacobian and the covariance updates.

This is the only module that imports filterpy (untyped).  filterpy's ``ExtendedKalmanFilter``
holds the state ``x`` and covariance ``P``; everything it is asked to do goes through the typed
methods of :class:`PlanarEkf`.  filterpy's own ``predict()`` is linear (``x = F x``), so the
prediction is always done here, exactly in SE(2).  The twist update runs either through
filterpy's generic ``update()`` (``backend="filterpy"``) or through the same Joseph-form
equations written with preallocated numpy buffers and a closed-form 3 x 3 inverse
(``backend="numpy"``, the default: several times cheaper per step, same numbers to rounding).

State (odom frame, REP-105), indices :data:`IX` ... :data:`IWZ`::

    x = (x, y, theta, vx, vy, wz)

pose of ``base_link`` in ``odom`` (m, m, rad in (-pi, pi]) and the body twist in ``base_link``
(m/s, m/s, rad/s), held constant over each prediction interval.  With an IMU the state grows a
seventh entry, the gyro's yaw-rate bias ``b`` (rad/s, index :data:`IB`), a random walk that the
IMU measures as ``wz + b``.  Equations E1-E8: docs/odometry.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from mecanum_drive.core.se2 import Pose2D, Twist, arc_displacement, wrap_angle
from mecanum_drive.core.wheels import FloatArray

STATE_DIM = 6
IX, IY, ITH, IVX, IVY, IWZ = range(STATE_DIM)
#: Index of the gyro-bias state (present when the filter has ``dim == STATE_DIM_WITH_BIAS``).
IB = STATE_DIM
STATE_DIM_WITH_BIAS = STATE_DIM + 1
#: Below this |wz dt| the arc coefficients' derivatives use their Taylor series.
_SERIES_ANGLE_RAD = 1e-2

Backend = Literal["numpy", "filterpy"]


def arc_coefficients(angle_rad: float) -> tuple[float, float, float, float]:
    """``(S, C, dS/da, dC/da)`` with ``S = sin(a)/a`` and ``C = (1 - cos a)/a`` (docs E2).

    Series expansions near ``a = 0`` keep all four accurate to rounding.
    """
    a = angle_rad
    if abs(a) < _SERIES_ANGLE_RAD:
        a2 = a * a
        s = 1.0 - a2 / 6.0 + a2 * a2 / 120.0
        c = a * (0.5 - a2 / 24.0 + a2 * a2 / 720.0)
        ds = a * (-1.0 / 3.0 + a2 / 30.0 - a2 * a2 / 840.0)
        dc = 0.5 - a2 / 8.0 + a2 * a2 / 144.0
        return s, c, ds, dc
    sin_a = math.sin(a)
    cos_a = math.cos(a)
    s = sin_a / a
    c = (1.0 - cos_a) / a
    ds = (a * cos_a - sin_a) / (a * a)
    dc = (a * sin_a - 1.0 + cos_a) / (a * a)
    return s, c, ds, dc


def transition(state: Sequence[float] | FloatArray, dt_s: float) -> FloatArray:
    """The state after ``dt_s`` seconds of constant body twist, integrated exactly in SE(2).

    The pose moves along the arc of :func:`mecanum_drive.core.se2.arc_displacement`; the twist is
    unchanged (random walk: its change is process noise).  Equation E1.
    """
    x, y, th, vx, vy, wz = (float(v) for v in state)
    dx, dy, dth = arc_displacement(Twist(vx, vy, wz), dt_s)
    c, s = math.cos(th), math.sin(th)
    return np.array(
        (x + c * dx - s * dy, y + s * dx + c * dy, wrap_angle(th + dth), vx, vy, wz),
        dtype=np.float64,
    )


def transition_jacobian(state: Sequence[float] | FloatArray, dt_s: float) -> FloatArray:
    """F = d transition / d state (6 x 6), analytic (equation E3)."""
    jac = np.eye(STATE_DIM)
    _fill_jacobian(
        jac, float(state[ITH]), float(state[IVX]), float(state[IVY]), float(state[IWZ]), dt_s
    )
    return jac


def _fill_jacobian(jac: FloatArray, th: float, vx: float, vy: float, wz: float, dt: float) -> None:
    """Write the non-identity entries of F into ``jac`` (which must hold I elsewhere)."""
    s_c, c_c, ds_c, dc_c = arc_coefficients(wz * dt)
    # Displacement in the starting body frame: dx = (vx S - vy C) dt, dy = (vx C + vy S) dt.
    dx = (vx * s_c - vy * c_c) * dt
    dy = (vx * c_c + vy * s_c) * dt
    # d(dx, dy)/d(vx, vy, wz); da/dwz = dt.
    ddx_dvx, ddx_dvy, ddx_dwz = s_c * dt, -c_c * dt, (vx * ds_c - vy * dc_c) * dt * dt
    ddy_dvx, ddy_dvy, ddy_dwz = c_c * dt, s_c * dt, (vx * dc_c + vy * ds_c) * dt * dt
    c, s = math.cos(th), math.sin(th)
    # Rows x, y; columns theta, vx, vy, wz (E3).  One slice assignment: cheaper than eight.
    jac[IX : IY + 1, ITH : IWZ + 1] = (
        (
            -s * dx - c * dy,
            c * ddx_dvx - s * ddy_dvx,
            c * ddx_dvy - s * ddy_dvy,
            c * ddx_dwz - s * ddy_dwz,
        ),
        (
            c * dx - s * dy,
            s * ddx_dvx + c * ddy_dvx,
            s * ddx_dvy + c * ddy_dvy,
            s * ddx_dwz + c * ddy_dwz,
        ),
    )
    jac[ITH, IWZ] = dt


#: A symmetric 3 x 3 matrix as its upper triangle ``(m00, m01, m02, m11, m12, m22)``.
Sym3 = tuple[float, float, float, float, float, float]
Vec3 = tuple[float, float, float]


def inverse_sym3(m: Sym3) -> tuple[Sym3, float]:
    """Inverse and determinant of a symmetric 3 x 3 matrix by cofactors, in plain floats.

    Returns ``(inverse, det)``; the inverse is meaningless unless ``det > 0`` (the caller checks:
    a positive definite input has a positive determinant).
    """
    a, b, c, d, e, f = m
    co_a = d * f - e * e
    co_b = c * e - b * f
    co_c = b * e - c * d
    det = a * co_a + b * co_b + c * co_c
    k = 1.0 / det if det != 0.0 else math.inf
    inv: Sym3 = (
        co_a * k,
        co_b * k,
        co_c * k,
        (a * f - c * c) * k,
        (b * c - a * e) * k,
        (a * d - b * b) * k,
    )
    return inv, det


def quadratic_form3(m: Sym3, v: Vec3) -> float:
    """``v^T M v`` for a symmetric 3 x 3 ``M`` (upper triangle) and a 3-vector ``v``."""
    a, b, c, d, e, f = m
    y0, y1, y2 = v
    form = a * y0 * y0 + d * y1 * y1 + f * y2 * y2
    form += 2.0 * (b * y0 * y1 + c * y0 * y2 + e * y1 * y2)
    return form


def sym3_to_array(m: Sym3) -> FloatArray:
    """The full 3 x 3 array of an upper triangle."""
    a, b, c, d, e, f = m
    return np.array(((a, b, c), (b, d, e), (c, e, f)), dtype=np.float64)


@dataclass(slots=True)
class TwistInnovation:
    """A twist measurement against the current prior (docs E5), in plain floats.

    :param z: measured twist (vx, vy, wz), m/s, m/s, rad/s.
    :param r: its covariance (upper triangle).
    :param y: innovation ``z - H x``.
    :param s_inv: inverse of the innovation covariance ``S = P_tt + R`` (upper triangle).
    :param d2: squared Mahalanobis distance ``y^T S^-1 y`` (chi-square, 3 dof); inf when S is
        not positive definite.
    """

    z: Vec3
    r: Sym3
    y: Vec3
    s_inv: Sym3
    d2: float


class PlanarEkf:
    """filterpy's ``ExtendedKalmanFilter`` behind typed methods, with an exact SE(2) prediction.

    :param initial_covariance_diag: the six variances of the initial ``P``.
    :param covariance_caps: the six largest variances allowed; a larger one is scaled back with
        its row and column (a congruence, so ``P`` stays positive definite).  This bounds the
        covariance during long gaps instead of letting it overflow.
    :param backend: ``"numpy"`` (default) or ``"filterpy"`` for the twist update, see module.
    :param dim: :data:`STATE_DIM` (6), or :data:`STATE_DIM_WITH_BIAS` (7) with a gyro bias.

    The numpy path writes into preallocated buffers (two for ``P``, used in turn, so no step
    allocates a 6 x 6 array); ``kf.P`` always refers to the current one.
    """

    __slots__ = (
        "_a",
        "_b",
        "_b_a",
        "_b_gain",
        "_backend",
        "_bm",
        "_caps",
        "_diag_views",
        "_dim",
        "_dx",
        "_eye_twist",
        "_f",
        "_f_t",
        "_h",
        "_kf",
        "_m",
        "_m_p",
        "_m_r",
        "_p_bufs",
        "_tmp",
        "clamps",
    )

    def __init__(
        self,
        initial_covariance_diag: Sequence[float],
        covariance_caps: Sequence[float],
        backend: Backend = "numpy",
        dim: int = STATE_DIM,
    ) -> None:
        if backend not in ("numpy", "filterpy"):
            raise ValueError(f"backend must be 'numpy' or 'filterpy', got {backend!r}")
        if dim not in (STATE_DIM, STATE_DIM_WITH_BIAS):
            raise ValueError(f"dim must be {STATE_DIM} or {STATE_DIM_WITH_BIAS}, got {dim!r}")
        if len(initial_covariance_diag) != dim or len(covariance_caps) != dim:
            raise ValueError(f"initial_covariance_diag and covariance_caps need {dim} values each")
        if not all(
            math.isfinite(v) and v > 0.0 for v in (*initial_covariance_diag, *covariance_caps)
        ):
            raise ValueError("variances must be finite and > 0")
        self._backend: Backend = backend
        self._dim = dim
        n = dim
        kf: Any = ExtendedKalmanFilter(dim_x=n, dim_z=3)
        self._p_bufs = (np.zeros((n, n)), np.zeros((n, n)))
        kf.x = np.zeros(n)
        kf.P = self._p_bufs[0]
        kf.P[...] = np.diag(np.asarray(initial_covariance_diag, dtype=np.float64))
        self._kf = kf
        self._caps = tuple(float(v) for v in covariance_caps)
        self._f = np.eye(n)
        self._f_t = self._f.T  # a view: follows every write into F
        self._diag_views = tuple(buf.reshape(-1)[:: n + 1] for buf in self._p_bufs)
        # Joseph form as one product: (I-KH) P (I-KH)^T + K R K^T = B M B^T with
        # B = [I-KH | K] (n x n+3) and M = diag(P, R).  H = [0 I 0] leaves all columns of I-KH
        # but the twist's those of I, so only B's twist and gain columns change per update.
        self._b = np.zeros((n, n + 3))
        self._b[:, :n] = np.eye(n)
        self._b_a = self._b[:, IVX : IWZ + 1]
        self._b_gain = self._b[:, n:]
        self._m = np.zeros((n + 3, n + 3))
        self._m_p = self._m[:n, :n]
        self._m_r = self._m[n:, n:]
        self._bm = np.zeros((n, n + 3))
        self._eye_twist = np.eye(n)[:, IVX : IWZ + 1].copy()
        self._a = np.eye(n)
        self._dx = np.zeros(n)
        self._tmp = np.zeros((n, n))
        self._h = np.zeros((3, n))
        self._h[:, IVX : IWZ + 1] = np.eye(3)
        #: Variances scaled back to their cap so far.
        self.clamps = 0

    # ---------------------------------------------------------------- state access

    @property
    def backend(self) -> Backend:
        """Which code path runs the twist update."""
        return self._backend

    @property
    def dim(self) -> int:
        """Length of the state: 6, or 7 with the gyro bias."""
        return self._dim

    @property
    def has_bias(self) -> bool:
        """True when the state holds the gyro's yaw-rate bias."""
        return self._dim == STATE_DIM_WITH_BIAS

    @property
    def gyro_bias_radps(self) -> float | None:
        """The estimated gyro yaw-rate bias, rad/s; None without the bias state."""
        return float(self._kf.x[IB]) if self._dim == STATE_DIM_WITH_BIAS else None

    @property
    def x(self) -> FloatArray:
        """The state vector (6 or 7,), read-only view."""
        view: FloatArray = self._kf.x.view()
        view.setflags(write=False)
        return view

    @property
    def p(self) -> FloatArray:
        """The covariance (6 x 6 or 7 x 7), read-only view."""
        view: FloatArray = self._kf.P.view()
        view.setflags(write=False)
        return view

    @property
    def pose(self) -> Pose2D:
        """The pose part of the state."""
        x, y, th = self._kf.x[:3].tolist()
        return Pose2D(x, y, th)

    @property
    def twist(self) -> Twist:
        """The twist part of the state."""
        vx, vy, wz = self._kf.x[IVX : IWZ + 1].tolist()
        return Twist(vx, vy, wz)

    def twist_values(self) -> Vec3:
        """``(vx, vy, wz)`` of the state as plain floats."""
        vx, vy, wz = self._kf.x[IVX : IWZ + 1].tolist()
        return (vx, vy, wz)

    def copy_state(self) -> tuple[FloatArray, FloatArray]:
        """Copies of the state and covariance (for :meth:`set_state`)."""
        return (self._kf.x.copy(), self._kf.P.copy())

    def set_state(self, x: Sequence[float] | FloatArray, p: FloatArray) -> None:
        """Replace state and covariance (theta is wrapped, P symmetrised)."""
        state = np.array(x, dtype=np.float64).reshape(self._dim)
        state[ITH] = wrap_angle(float(state[ITH]))
        cov = np.array(p, dtype=np.float64).reshape(self._dim, self._dim)
        out = self._spare()
        out[...] = 0.5 * (cov + cov.T)
        self._kf.x = state
        self._kf.P = out

    def set_pose(self, pose: Pose2D, variances: Sequence[float]) -> None:
        """Put the pose to ``pose`` with the given (x, y, theta) variances and no correlation
        with the twist; the twist and its covariance are kept."""
        kf = self._kf
        kf.x[IX] = pose.x
        kf.x[IY] = pose.y
        kf.x[ITH] = wrap_angle(pose.theta)
        kf.P[:3, :] = 0.0
        kf.P[:, :3] = 0.0
        for i, var in enumerate(variances):
            kf.P[i, i] = float(var)

    def _spare(self) -> FloatArray:
        """The covariance buffer that ``kf.P`` is not."""
        first, second = self._p_bufs
        return second if self._kf.P is first else first

    # ---------------------------------------------------------------- prediction (E1-E4)

    def predict(self, dt_s: float, q_diag: Sequence[float]) -> None:
        """Move the state ``dt_s`` seconds ahead: exact SE(2) arc, ``P = F P F^T + Q``.

        :param q_diag: the process-noise variances (one per state) accumulated over this
            interval.
        """
        kf = self._kf
        x, y, th, vx, vy, wz = kf.x[:STATE_DIM].tolist()
        dx, dy, dth = arc_displacement(Twist(vx, vy, wz), dt_s)
        c, s = math.cos(th), math.sin(th)
        f = self._f
        _fill_jacobian(f, th, vx, vy, wz, dt_s)
        kf.x[:3] = (x + c * dx - s * dy, y + s * dx + c * dy, wrap_angle(th + dth))
        out = self._spare()
        np.matmul(f, kf.P, out=self._tmp)
        np.matmul(self._tmp, self._f_t, out=out)
        # Symmetrise (rounding) and add Q on the diagonal.
        np.add(out, out.T, out=self._tmp)
        np.multiply(self._tmp, 0.5, out=out)
        diagonal = self._diag_views[0 if out is self._p_bufs[0] else 1]
        diagonal += q_diag
        kf.P = out
        self._bound()

    def _bound(self) -> None:
        """Scale back any variance above its cap (with its row and column)."""
        p = self._kf.P
        diag = p.diagonal().tolist()
        caps = self._caps
        for i in range(self._dim):
            if diag[i] > caps[i]:
                scale = math.sqrt(caps[i] / diag[i])
                p[i, :] *= scale
                p[:, i] *= scale
                self.clamps += 1

    # ---------------------------------------------------------------- twist update (E5-E6)

    def twist_innovation(self, z: Vec3, r: Sym3) -> TwistInnovation:
        """Innovation of a measured twist ``z`` (covariance ``r``) against the prior."""
        kf = self._kf
        (p33, p34, p35), (_, p44, p45), (_, _, p55) = kf.P[IVX : IWZ + 1, IVX : IWZ + 1].tolist()
        vx, vy, wz = kf.x[IVX : IWZ + 1].tolist()
        y: Vec3 = (z[0] - vx, z[1] - vy, z[2] - wz)
        r0, r1, r2, r3, r4, r5 = r
        s_inv, det = inverse_sym3((p33 + r0, p34 + r1, p35 + r2, p44 + r3, p45 + r4, p55 + r5))
        d2 = quadratic_form3(s_inv, y) if det > 0.0 else math.inf
        return TwistInnovation(z, r, y, s_inv, d2)

    def update_twist(self, innovation: TwistInnovation, r_scale: float = 1.0) -> None:
        """Fuse a twist measurement, Joseph form ``P = (I-KH) P (I-KH)^T + K R K^T``.

        :param r_scale: inflate the measurement covariance by this factor (>= 1) to down-weight
            a doubtful measurement; ``S^-1`` is recomputed then.
        """
        r_tri = innovation.r
        s_inv_tri = innovation.s_inv
        kf = self._kf
        if r_scale != 1.0:
            r_tri = (
                r_tri[0] * r_scale,
                r_tri[1] * r_scale,
                r_tri[2] * r_scale,
                r_tri[3] * r_scale,
                r_tri[4] * r_scale,
                r_tri[5] * r_scale,
            )
            s_inv_tri = self.twist_innovation(innovation.z, r_tri).s_inv
        if self._backend == "filterpy":
            kf.update(np.array(innovation.z), self._h_jacobian, self._hx, R=sym3_to_array(r_tri))
        else:
            p = kf.P
            r0, r1, r2, r3, r4, r5 = r_tri
            s0, s1, s2, s3, s4, s5 = s_inv_tri
            gain = self._b_gain
            np.matmul(p[:, IVX : IWZ + 1], ((s0, s1, s2), (s1, s3, s4), (s2, s4, s5)), out=gain)
            np.matmul(gain, innovation.y, out=self._dx)
            kf.x += self._dx
            np.subtract(self._eye_twist, gain, out=self._b_a)  # I - K H
            self._m_p[...] = p
            self._m_r[...] = ((r0, r1, r2), (r1, r3, r4), (r2, r4, r5))
            out = self._spare()
            np.matmul(self._b, self._m, out=self._bm)
            np.matmul(self._bm, self._b.T, out=out)
            kf.P = out
        kf.x[ITH] = wrap_angle(float(kf.x[ITH]))

    def yaw_rate_d2(self, yaw_rate_radps: float, variance: float) -> float:
        """Squared Mahalanobis distance (1 dof) of a yaw-rate measurement against the prior.

        The gyro measures ``wz + b`` when the state holds its bias (E7), else ``wz``.
        """
        y, s = self._yaw_rate_innovation(yaw_rate_radps, variance)
        return y * y / s

    def _yaw_rate_innovation(self, yaw_rate_radps: float, variance: float) -> tuple[float, float]:
        """Innovation ``w - h x`` and its variance ``h P h^T + var`` of a gyro rate (E7)."""
        p = self._kf.P
        x = self._kf.x
        if self._dim == STATE_DIM_WITH_BIAS:
            s = float(p[IWZ, IWZ] + 2.0 * p[IWZ, IB] + p[IB, IB]) + variance
            return yaw_rate_radps - float(x[IWZ] + x[IB]), s
        return yaw_rate_radps - float(x[IWZ]), float(p[IWZ, IWZ]) + variance

    def update_yaw_rate(
        self, yaw_rate_radps: float, variance: float, *, freeze_bias: bool = False
    ) -> None:
        """Fuse a yaw-rate measurement (h = e_wz, plus e_b with the bias state), Joseph form.

        :param freeze_bias: leave the bias where it is (its gain set to zero, E7): for a rate
            that the wheels cannot confirm, which says nothing about the bias.  The Joseph form
            keeps ``P`` exact for any gain.
        """
        kf = self._kf
        p = kf.P
        y, s = self._yaw_rate_innovation(yaw_rate_radps, variance)
        with_bias = self._dim == STATE_DIM_WITH_BIAS
        frozen = with_bias and freeze_bias
        if frozen:
            # The bias as a known constant: h = e_wz, its uncertainty added to the noise, so
            # the update neither moves the bias nor correlates it with the twist.
            variance += float(p[IB, IB])
            s = float(p[IWZ, IWZ]) + variance
            gain = p[:, IWZ] / s
            gain[IB] = 0.0
        else:
            ph = p[:, IWZ] + p[:, IB] if with_bias else p[:, IWZ]
            gain = ph / s  # (n,)
        kf.x += gain * y
        a = self._a
        a[...] = 0.0
        a.reshape(-1)[:: self._dim + 1] = 1.0
        a[:, IWZ] -= gain
        if with_bias and not frozen:
            a[:, IB] -= gain
        out = self._spare()
        np.matmul(a, p, out=self._tmp)
        np.matmul(self._tmp, a.T, out=out)
        out += variance * np.outer(gain, gain)
        kf.P = out
        kf.x[ITH] = wrap_angle(float(kf.x[ITH]))

    def update_linear(self, y: FloatArray, h: FloatArray, r: FloatArray) -> None:
        """Fuse a linearised measurement: innovation ``y`` (m,), Jacobian ``h`` (m x n) and
        covariance ``r`` (m x m), Joseph form (E8; used for absolute poses, which are rare, so
        this allocates).  The caller has gated the innovation."""
        kf = self._kf
        p = kf.P
        s = h @ p @ h.T + r
        gain = np.linalg.solve(s, h @ p).T  # P H^T S^-1 (S symmetric)
        kf.x += gain @ y
        a = np.eye(self._dim) - gain @ h
        out = self._spare()
        out[...] = a @ p @ a.T + gain @ r @ gain.T
        out += out.T
        out *= 0.5
        kf.P = out
        kf.x[ITH] = wrap_angle(float(kf.x[ITH]))

    def is_finite(self) -> bool:
        """True when state and covariance hold no NaN or infinity."""
        return math.isfinite(sum(self._kf.x.tolist()) + float(self._kf.P.sum()))

    def _h_jacobian(self, _x: Any) -> FloatArray:
        return self._h

    @staticmethod
    def _hx(x: Any) -> FloatArray:
        twist: FloatArray = np.asarray(x, dtype=np.float64)[IVX : IWZ + 1]
        return twist
