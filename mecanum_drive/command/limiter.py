"""Twist limiting: per-axis velocity, acceleration, deceleration and jerk limits, explicit dt.

Applied to the body twist before inverse kinematics (as ros2_controllers' drive controllers do);
wheel desaturation (:func:`mecanum_drive.core.kinematics.desaturate`) follows inverse kinematics.

Per axis, for a target ``u`` and the current velocity ``v`` (docs/control.md, "Limiter"):

* ``|v| <= velocity`` always;
* while ``|v|`` grows, ``|dv/dt| <= acceleration``; while it shrinks, ``|dv/dt| <= deceleration``;
* with a jerk limit ``J``, ``|d2v/dt2| <= J`` too, and the approach to the target is planned so
  that it is reached *without overshoot*: the acceleration ``a`` chosen for a step must leave room
  to ramp it back to zero at the jerk limit before the target, ``a^2 / (2 J) + a dt <= |u - v|``.
  A target on the other side of zero is approached through zero (come to rest first), so that a
  stop never reverses the robot.

Each limit is optional (None = off).  Pure: no clock, ``dt_s`` is passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mecanum_drive.config import AngularAxisLimits, LimitsConfig, LinearAxisLimits
from mecanum_drive.core.se2 import Twist


@dataclass(frozen=True, slots=True)
class AxisLimits:
    """Limits of one axis in its units (m/s or rad/s, and their derivatives); None = off."""

    velocity: float | None = None
    acceleration: float | None = None
    deceleration: float | None = None
    jerk: float | None = None

    @classmethod
    def from_config(cls, cfg: LinearAxisLimits | AngularAxisLimits) -> AxisLimits:
        """From one ``limits.<axis>`` section."""
        if isinstance(cfg, LinearAxisLimits):
            return cls(
                cfg.velocity_mps, cfg.acceleration_mps2, cfg.deceleration_mps2, cfg.jerk_mps3
            )
        return cls(
            cfg.velocity_radps, cfg.acceleration_radps2, cfg.deceleration_radps2, cfg.jerk_radps3
        )


def _cap(limit: float | None) -> float:
    return math.inf if limit is None else limit


class AxisLimiter:
    """Velocity/acceleration/deceleration/jerk limiter of one axis (see module docstring)."""

    __slots__ = ("_acc", "_dec", "_jerk", "_vmax", "accel", "limits", "velocity")

    def __init__(self, limits: AxisLimits) -> None:
        self.limits = limits
        self._vmax = _cap(limits.velocity)
        self._acc = _cap(limits.acceleration)
        self._dec = _cap(limits.deceleration)
        self._jerk = _cap(limits.jerk)
        #: Current (limited) velocity and the acceleration of the last step.
        self.velocity = 0.0
        self.accel = 0.0

    def reset(self, velocity: float = 0.0) -> None:
        """Set the current velocity (e.g. after a hard stop) and zero the acceleration."""
        self.velocity = max(-self._vmax, min(self._vmax, velocity))
        self.accel = 0.0

    def step(self, target: float, dt_s: float) -> float:
        """Advance by ``dt_s`` seconds towards ``target``; return the limited velocity.

        A non-positive or non-finite ``dt_s`` leaves the velocity unchanged.  ``target`` must be
        finite (setpoints are validated before they reach the limiter).
        """
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            return self.velocity
        v = self.velocity
        u = max(-self._vmax, min(self._vmax, target))
        # A target across zero is approached through zero: come to rest first.
        if v != 0.0 and u != 0.0 and (u > 0.0) != (v > 0.0):
            u = 0.0
        error = u - v
        if error == 0.0 and self.accel == 0.0:
            return v
        direction = 1.0 if error > 0.0 else -1.0
        # Moving away from zero (|v| grows) or towards it (|v| shrinks)?
        speeding_up = v == 0.0 or (v > 0.0) == (direction > 0.0)
        a_limit = self._acc if speeding_up else self._dec
        # Largest acceleration magnitude that reaches the target in this step without passing it.
        a_mag = min(a_limit, abs(error) / dt_s)
        jerk = self._jerk
        if math.isfinite(jerk):
            # Leave room to ramp |a| back to zero at the jerk limit before the target.
            a_plan = jerk * (math.sqrt(dt_s * dt_s + 2.0 * abs(error) / jerk) - dt_s)
            a_mag = min(a_mag, a_plan)
            a_new = direction * a_mag
            # Jerk bound on the change of acceleration; never beyond the acceleration limits.
            a_new = max(self.accel - jerk * dt_s, min(self.accel + jerk * dt_s, a_new))
        else:
            a_new = direction * a_mag
        v_new = v + a_new * dt_s
        # Never pass zero in one step when the step started slowing down (a stop never reverses).
        if not speeding_up and v != 0.0 and (v_new > 0.0) != (v > 0.0) and v_new != 0.0:
            v_new = 0.0
            a_new = -v / dt_s
        v_new = max(-self._vmax, min(self._vmax, v_new))
        self.accel = (v_new - v) / dt_s
        self.velocity = v_new
        return v_new


class TwistLimiter:
    """Limits a body twist per axis (vx, vy, wz) with :class:`AxisLimiter`."""

    __slots__ = ("vx", "vy", "wz")

    def __init__(self, vx: AxisLimits, vy: AxisLimits, wz: AxisLimits) -> None:
        self.vx = AxisLimiter(vx)
        self.vy = AxisLimiter(vy)
        self.wz = AxisLimiter(wz)

    @classmethod
    def from_config(cls, cfg: LimitsConfig) -> TwistLimiter:
        """From the ``limits`` section."""
        return cls(
            AxisLimits.from_config(cfg.vx),
            AxisLimits.from_config(cfg.vy),
            AxisLimits.from_config(cfg.wz),
        )

    @property
    def twist(self) -> Twist:
        """The current limited twist."""
        return Twist(self.vx.velocity, self.vy.velocity, self.wz.velocity)

    def step(self, target: Twist, dt_s: float) -> Twist:
        """Advance all three axes by ``dt_s`` towards ``target``."""
        return Twist(
            self.vx.step(target.vx, dt_s),
            self.vy.step(target.vy, dt_s),
            self.wz.step(target.wz, dt_s),
        )

    def reset(self, twist: Twist | None = None) -> None:
        """Set the current twist (default zero), e.g. after a hard stop."""
        t = twist or Twist.zero()
        self.vx.reset(t.vx)
        self.vy.reset(t.vy)
        self.wz.reset(t.wz)

    def is_at_rest(self) -> bool:
        """True when every axis is at zero velocity."""
        return self.vx.velocity == 0.0 and self.vy.velocity == 0.0 and self.wz.velocity == 0.0
