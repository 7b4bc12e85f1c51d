"""The wheels' joint states as the socket API tells them: speed measured, angle integrated.

The health payload (docs/api.md) gives each board's measured wheel speed
(``boards[i].measured_speed_radps``, wheel sign) and the age of that feedback, not the encoder's
position.  :class:`WheelStates` integrates the speed over the feedback times (trapezoidal), so
the angle is right to the integration error of the health rate, enough for a robot model's
spinning wheels, not for odometry (use ``odom``).  Where the daemon's health carries a board's
angle (``position_rad``) that is used instead.  The MCAP recording and the Foxglove view, inside
the daemon, take the angle from the encoder counts (:mod:`mecanum_drive.telemetry.recorder`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from mecanum_drive.core.wheels import WHEEL_ORDER


@dataclass(frozen=True, slots=True)
class JointSample:
    """The four wheels at one time, in :data:`WHEEL_ORDER`.

    :param stamp_s: the newest feedback's time (monotonic), s.
    """

    stamp_s: float
    positions_rad: tuple[float, ...]
    velocities_radps: tuple[float, ...]


class WheelStates:
    """Joint states from successive health payloads (see the module docstring)."""

    def __init__(self) -> None:
        self._angle_rad = dict.fromkeys((w.value for w in WHEEL_ORDER), 0.0)
        self._last: dict[str, tuple[float, float]] = {}  # wheel -> (sample time, speed)

    def update(self, health: Mapping[str, Any]) -> JointSample | None:
        """Take one payload; None when it has no usable board (no feedback yet)."""
        stamp = health.get("stamp_s")
        boards = {b.get("wheel"): b for b in health.get("boards") or [] if isinstance(b, Mapping)}
        if not isinstance(stamp, int | float) or not math.isfinite(stamp):
            return None
        speeds: list[float] = []
        times: list[float] = []
        for wheel in (w.value for w in WHEEL_ORDER):
            board = boards.get(wheel, {})
            speed = _number(board.get("measured_speed_radps"))
            age = _number(board.get("feedback_age_s"))
            if not (math.isfinite(speed) and math.isfinite(age)):
                return None
            sample_s = stamp - age
            position = _number(board.get("position_rad"))
            if math.isfinite(position):
                self._angle_rad[wheel] = position
            elif wheel in self._last:
                last_s, last_speed = self._last[wheel]
                if sample_s > last_s:
                    self._angle_rad[wheel] += 0.5 * (speed + last_speed) * (sample_s - last_s)
            self._last[wheel] = (sample_s, speed)
            speeds.append(speed)
            times.append(sample_s)
        return JointSample(
            max(times),
            tuple(self._angle_rad[w.value] for w in WHEEL_ORDER),
            tuple(speeds),
        )


def _number(value: Any) -> float:
    return float(value) if isinstance(value, int | float) else math.nan


def check_joint_names(names: Sequence[str]) -> str | None:
    """Why ``names`` cannot name the four wheels (in :data:`WHEEL_ORDER`), or None."""
    if len(names) != len(WHEEL_ORDER):
        return f"got {len(names)} names, expected 4 ({', '.join(w.value for w in WHEEL_ORDER)})"
    if len(set(names)) != len(names) or not all(names):
        return f"got {list(names)}, expected 4 distinct, non-empty names"
    return None
