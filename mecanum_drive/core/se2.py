"""Planar rigid-body geometry: poses, body-to-odom rotation and exact SE(2) integration.

Conventions (REP-103/105): the body frame ``base_link`` has x forward, y left, z up; the pose is
that of ``base_link`` in ``odom``; angles are counter-clockwise positive, in radians, and wrapped
to the interval (-pi, pi].  Equations: docs/kinematics.md, section "SE(2) integration".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Below this |wz * dt| (rad) the closed-form arc is replaced by its series expansion.
_SMALL_ANGLE_RAD = 1e-6


@dataclass(frozen=True, slots=True)
class Twist:
    """Body twist in the REP-103 body frame: ``vx``, ``vy`` in m/s, ``wz`` in rad/s."""

    vx: float
    vy: float
    wz: float

    def as_tuple(self) -> tuple[float, float, float]:
        """``(vx, vy, wz)``."""
        return (self.vx, self.vy, self.wz)

    def is_finite(self) -> bool:
        """True when no component is NaN or infinite."""
        return math.isfinite(self.vx) and math.isfinite(self.vy) and math.isfinite(self.wz)

    @classmethod
    def zero(cls) -> Twist:
        """The robot at rest."""
        return cls(0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class Pose2D:
    """Pose of the body in the odom frame: ``x``, ``y`` in m, ``theta`` in rad (wrapped)."""

    x: float
    y: float
    theta: float

    @classmethod
    def origin(cls) -> Pose2D:
        """The odom origin."""
        return cls(0.0, 0.0, 0.0)


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to the interval (-pi, pi]."""
    wrapped = math.remainder(angle_rad, math.tau)  # in [-pi, pi]
    return math.pi if wrapped == -math.pi else wrapped


def body_to_odom(theta_rad: float, vx: float, vy: float) -> tuple[float, float]:
    """Rotate a body-frame velocity (m/s) into the odom frame for heading ``theta_rad``.

    This is R(theta) = [[cos, -sin], [sin, cos]]; the reference's global-frame matrix has the sign
    of its second row's first entry wrong (docs/kinematics.md, correction C7).
    """
    c = math.cos(theta_rad)
    s = math.sin(theta_rad)
    return (c * vx - s * vy, s * vx + c * vy)


def arc_displacement(twist: Twist, dt_s: float) -> tuple[float, float, float]:
    """Displacement ``(dx, dy, dtheta)`` in the *starting* body frame after moving with a constant
    body twist for ``dt_s`` seconds (exact: the body moves on a circular arc).

    dx = (vx sin(w dt) - vy (1 - cos(w dt))) / w,  dy = (vx (1 - cos(w dt)) + vy sin(w dt)) / w;
    a fourth-order series replaces the quotients when |w dt| is tiny.
    """
    dtheta = twist.wz * dt_s
    if abs(dtheta) < _SMALL_ANGLE_RAD:
        # sin(a)/a ~ 1 - a^2/6, (1 - cos a)/a ~ a/2 - a^3/24
        s_over = 1.0 - dtheta * dtheta / 6.0
        c_over = dtheta / 2.0 - dtheta**3 / 24.0
    else:
        s_over = math.sin(dtheta) / dtheta
        c_over = (1.0 - math.cos(dtheta)) / dtheta
    dx = (twist.vx * s_over - twist.vy * c_over) * dt_s
    dy = (twist.vx * c_over + twist.vy * s_over) * dt_s
    return (dx, dy, dtheta)


def integrate(pose: Pose2D, twist: Twist, dt_s: float) -> Pose2D:
    """Pose after moving with a constant body ``twist`` for ``dt_s`` seconds, exactly in SE(2)."""
    dx, dy, dtheta = arc_displacement(twist, dt_s)
    ox, oy = body_to_odom(pose.theta, dx, dy)
    return Pose2D(pose.x + ox, pose.y + oy, wrap_angle(pose.theta + dtheta))
