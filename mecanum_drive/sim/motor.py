"""The motor model of one simulated wheel: velocity dynamics, encoder and sensor readings.

Pure: every method takes an explicit ``dt_s``; no clock, no thread.  All quantities are in the
*board's* sign (``board = direction * wheel``) and on the wheel side of the gearbox: velocities in
rad/s of the wheel, the angle in rad of the wheel, the encoder in counts of the motor encoder.

Velocity dynamics (docs/sim.md, "Motor model"): a first-order response to the target speed,

    d omega / dt = (target - omega) / tau,

whose acceleration is capped at ``max_accel_radps2``: while ``|target - omega| > a_max * tau`` the
speed changes at exactly ``a_max``, after that it follows the exponential.  Both phases are
integrated in closed form, speed *and* angle, so the result does not depend on the step size.
The target is clamped to ``max_speed_radps``; since the response never overshoots, the speed
never exceeds it either.

Encoder: the count is ``floor(angle * counts_per_rad)`` of the true accumulated angle, as a
quadrature counter that counts edges it has passed.  A frozen encoder holds its count (the counts
moved while frozen are lost, as with a loose connector); a reset (board reboot) makes the current
position count 0, with the same edges as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mecanum_drive.config import SimConfig, WheelConfig

#: A speed this close to its target is snapped onto it (rad/s): the exponential would take
#: forever to get there exactly; the angle error is below 1e-12 rad per second.
SETTLED_RADPS = 1e-12


@dataclass(frozen=True, slots=True)
class MotorParams:
    """Physical parameters of one wheel motor.

    :param time_constant_s: first-order time constant of the speed response, s (> 0).
    :param max_accel_radps2: acceleration limit at the wheel, rad/s^2 (> 0).
    :param max_speed_radps: speed limit at the wheel, rad/s (> 0).
    :param counts_per_wheel_rad: encoder counts per radian of wheel rotation (> 0).
    :param velocity_noise_radps: 1-sigma Gaussian noise of the velocity measurement, rad/s.
    :param friction_current_a: current against Coulomb friction while turning, A.
    :param current_per_radps_a: current per rad/s of wheel speed (viscous friction), A.
    :param current_per_radps2_a: current per rad/s^2 of wheel acceleration (inertia), A.
    """

    time_constant_s: float
    max_accel_radps2: float
    max_speed_radps: float
    counts_per_wheel_rad: float
    velocity_noise_radps: float = 0.0
    friction_current_a: float = 0.2
    current_per_radps_a: float = 0.05
    current_per_radps2_a: float = 0.01

    def __post_init__(self) -> None:
        for name in (
            "time_constant_s",
            "max_accel_radps2",
            "max_speed_radps",
            "counts_per_wheel_rad",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"MotorParams.{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(self.velocity_noise_radps) and self.velocity_noise_radps >= 0.0):
            raise ValueError(
                f"MotorParams.velocity_noise_radps must be >= 0, got {self.velocity_noise_radps!r}"
            )

    @classmethod
    def from_config(cls, sim: SimConfig, wheel: WheelConfig) -> MotorParams:
        """The parameters of one wheel from the ``sim`` section and its ``wheels.<name>`` entry."""
        return cls(
            time_constant_s=sim.motor_time_constant_s,
            max_accel_radps2=sim.max_wheel_accel_radps2,
            max_speed_radps=sim.max_wheel_speed_radps,
            counts_per_wheel_rad=wheel.counts_per_wheel_rad,
            velocity_noise_radps=sim.velocity_noise_radps,
        )


class Motor:
    """One wheel motor with its encoder (board sign, wheel side), advanced by :meth:`step`."""

    __slots__ = (
        "_accel_radps2",
        "_angle_rad",
        "_encoder_offset",
        "_frozen_count",
        "_noise_pool",
        "_params",
        "_rng",
        "_spin_gain",
        "_velocity_radps",
    )

    def __init__(self, params: MotorParams, rng: np.random.Generator) -> None:
        self._params = params
        self._rng = rng
        self._velocity_radps = 0.0
        self._accel_radps2 = 0.0
        self._angle_rad = 0.0
        #: Raw edge count that reads as 0 (changed by a reset and by an unfreeze).
        self._encoder_offset = 0
        self._frozen_count: int | None = None
        self._noise_pool: list[float] = []
        #: The drive's speed over its target (1 + ``Slip.spin``): 1 while the wheel grips.
        self._spin_gain = 1.0

    @property
    def params(self) -> MotorParams:
        """The motor's parameters."""
        return self._params

    @property
    def velocity_radps(self) -> float:
        """True wheel speed, rad/s (board sign)."""
        return self._velocity_radps

    @property
    def acceleration_radps2(self) -> float:
        """Mean wheel acceleration over the last step, rad/s^2 (board sign)."""
        return self._accel_radps2

    @property
    def angle_rad(self) -> float:
        """True accumulated wheel angle since power-up, rad (board sign)."""
        return self._angle_rad

    def settled(self, target_radps: float) -> bool:
        """True when the speed equals ``target_radps`` (clamped to the limit) exactly: stepping
        towards it keeps the speed constant."""
        limit = self._params.max_speed_radps
        return self._velocity_radps == min(max(target_radps * self._spin_gain, -limit), limit)

    @property
    def spin(self) -> float:
        """How far the drive over-runs its target (0: it holds it), a fraction."""
        return self._spin_gain - 1.0

    def set_spin(self, spin: float) -> None:
        """From now on the speed tends to ``(1 + spin)`` times the target (a wheel on a
        slippery patch whose drive cannot hold its speed without the ground's load;
        docs/sim.md, "Traction").

        :raises ValueError: ``spin`` not finite or below 0.
        """
        if not (math.isfinite(spin) and spin >= 0.0):
            raise ValueError(f"spin must be finite and >= 0, got {spin!r}")
        self._spin_gain = 1.0 + spin

    @property
    def encoder_frozen(self) -> bool:
        """True while the encoder is frozen."""
        return self._frozen_count is not None

    def step(self, target_radps: float, dt_s: float) -> float:
        """Advance by ``dt_s`` seconds towards ``target_radps`` (rad/s, clamped to the speed
        limit); return the wheel angle travelled in this step, rad.

        :raises ValueError: a negative or non-finite ``dt_s``, or a non-finite target.
        """
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")
        if not math.isfinite(target_radps):
            raise ValueError(f"target_radps must be finite, got {target_radps!r}")
        if dt_s == 0.0:
            return 0.0
        p = self._params
        target = min(max(target_radps * self._spin_gain, -p.max_speed_radps), p.max_speed_radps)
        omega0 = self._velocity_radps
        omega, travelled = _respond(omega0, target, dt_s, p.time_constant_s, p.max_accel_radps2)
        if abs(target - omega) <= SETTLED_RADPS:
            omega = target  # settled: from here on the speed is exactly constant
        self._velocity_radps = omega
        self._accel_radps2 = (omega - omega0) / dt_s
        self._angle_rad += travelled
        return travelled

    def encoder_counts(self) -> int:
        """The encoder count (unbounded integer; the wire wraps it to int32)."""
        if self._frozen_count is not None:
            return self._frozen_count
        return self._raw_edges() - self._encoder_offset

    def measured_velocity_radps(self) -> float:
        """A velocity measurement, rad/s: the true speed plus Gaussian noise; 0 from a frozen
        encoder (the board derives speed from encoder edges).  Draws from the generator."""
        if self._frozen_count is not None:
            return 0.0
        sigma = self._params.velocity_noise_radps
        if sigma <= 0.0:
            return self._velocity_radps
        if not self._noise_pool:  # drawn in batches: one numpy call per 256 samples
            self._noise_pool = self._rng.normal(0.0, sigma, 256).tolist()
            self._noise_pool.reverse()
        return self._velocity_radps + self._noise_pool.pop()

    def current_a(self) -> float:
        """Motor current, A, positive when driving in the positive direction: Coulomb friction
        (while turning), viscous friction and inertia (torque is proportional to current)."""
        p = self._params
        omega = self._velocity_radps
        coulomb = math.copysign(p.friction_current_a, omega) if omega != 0.0 else 0.0
        return coulomb + p.current_per_radps_a * omega + p.current_per_radps2_a * self._accel_radps2

    def freeze_encoder(self) -> None:
        """The encoder stops counting and holds its present count."""
        if self._frozen_count is None:
            self._frozen_count = self.encoder_counts()

    def unfreeze_encoder(self) -> None:
        """The encoder counts again, on from the held count (the edges missed are lost)."""
        if self._frozen_count is not None:
            self._encoder_offset = self._raw_edges() - self._frozen_count
            self._frozen_count = None

    def reset_encoder(self) -> None:
        """The count restarts at 0 at the present position (a board reset); unfreezes."""
        self._frozen_count = None
        self._encoder_offset = self._raw_edges()

    def _raw_edges(self) -> int:
        return math.floor(self._angle_rad * self._params.counts_per_wheel_rad)


def _respond(
    omega0: float, target: float, dt_s: float, tau_s: float, max_accel: float
) -> tuple[float, float]:
    """Speed after ``dt_s`` and angle travelled, closed form (see the module docstring)."""
    error = target - omega0
    omega = omega0
    travelled = 0.0
    remaining = dt_s
    knee = max_accel * tau_s  # |error| above which the acceleration limit binds
    if abs(error) > knee:
        direction = math.copysign(1.0, error)
        t_limited = (abs(error) - knee) / max_accel
        t1 = min(t_limited, remaining)
        accel = direction * max_accel
        travelled += omega * t1 + 0.5 * accel * t1 * t1
        omega += accel * t1
        remaining -= t1
        if remaining <= 0.0:
            return omega, travelled
        omega = target - direction * knee  # exactly on the knee (no rounding drift)
        error = target - omega
    # Exponential phase: omega(t) = target - error * exp(-t / tau).
    one_minus_decay = -math.expm1(-remaining / tau_s)  # 1 - exp(-t/tau), exact for small t
    travelled += target * remaining - error * tau_s * one_minus_decay
    omega = target - error * (1.0 - one_minus_decay)
    return omega, travelled
