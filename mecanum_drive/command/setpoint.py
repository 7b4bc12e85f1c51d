"""Setpoint validation and the command watchdog: what may reach the limiter, and for how long.

Pure, explicit time.  A setpoint with NaN or infinity is always rejected; one beyond a configured
velocity limit is rejected or clamped (``control.out_of_range_setpoint``).  A setpoint older than
``control.cmd_timeout_s`` is replaced by zero twist.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from mecanum_drive.config import ControlConfig, LimitsConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.errors import SetpointError


@dataclass(frozen=True, slots=True)
class SetpointValidator:
    """Checks a twist setpoint against the velocity limits; rejects or clamps as configured."""

    vx_max_mps: float | None
    vy_max_mps: float | None
    wz_max_radps: float | None
    policy: Literal["reject", "clamp"] = "reject"

    @classmethod
    def from_config(cls, limits: LimitsConfig, control: ControlConfig) -> SetpointValidator:
        """From the ``limits`` and ``control`` sections."""
        return cls(
            limits.vx.velocity_mps,
            limits.vy.velocity_mps,
            limits.wz.velocity_radps,
            control.out_of_range_setpoint,
        )

    def validate(self, twist: Twist) -> tuple[Twist, bool]:
        """The twist to use and whether it was clamped.

        :raises SetpointError: NaN/inf in any field, or beyond a limit under the reject policy.
        """
        out = []
        clamped = False
        for name, value, limit, unit in (
            ("vx", twist.vx, self.vx_max_mps, "m/s"),
            ("vy", twist.vy, self.vy_max_mps, "m/s"),
            ("wz", twist.wz, self.wz_max_radps, "rad/s"),
        ):
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise SetpointError(name, value, "expected a number")
            if not math.isfinite(value):
                raise SetpointError(name, value, "expected a finite number")
            if limit is not None and abs(value) > limit:
                if self.policy == "reject":
                    raise SetpointError(
                        name, value, f"beyond the velocity limit of {limit:g} {unit}"
                    )
                out.append(math.copysign(limit, value))
                clamped = True
            else:
                out.append(float(value))
        return Twist(out[0], out[1], out[2]), clamped


class CommandWatchdog:
    """Holds the latest setpoint and replaces it by zero once it is older than the timeout."""

    __slots__ = ("_setpoint", "_stamp_s", "timeout_s")

    def __init__(self, timeout_s: float) -> None:
        if not (timeout_s > 0.0 and math.isfinite(timeout_s)):
            raise ValueError(f"timeout_s must be finite and > 0, got {timeout_s!r}")
        self.timeout_s = timeout_s
        self._setpoint = Twist.zero()
        self._stamp_s: float | None = None

    def feed(self, twist: Twist, now_s: float) -> None:
        """A new (validated) setpoint received at ``now_s``."""
        self._setpoint = twist
        self._stamp_s = now_s

    def clear(self) -> None:
        """Forget the setpoint (e.g. on a fault): the target is zero until the next feed."""
        self._setpoint = Twist.zero()
        self._stamp_s = None

    def age_s(self, now_s: float) -> float | None:
        """Seconds since the last setpoint, or None if there is none."""
        return None if self._stamp_s is None else now_s - self._stamp_s

    def target(self, now_s: float) -> tuple[Twist, bool]:
        """The target twist at ``now_s`` and whether the setpoint has timed out.

        No setpoint yet is not a timeout: the target is simply zero.
        """
        if self._stamp_s is None:
            return Twist.zero(), False
        if now_s - self._stamp_s > self.timeout_s:
            return Twist.zero(), True
        return self._setpoint, False
