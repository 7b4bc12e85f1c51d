"""The simulated wheel motor: first-order response, limits, encoder quantization, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_drive.sim.motor import Motor, MotorParams

TAU_S = 0.05
ACCEL = 1000.0  # high enough that the limit never binds below 50 rad/s of error (a*tau = 50)
CPR = 100.0  # counts per wheel radian


def make_motor(
    *,
    tau_s: float = TAU_S,
    accel: float = ACCEL,
    max_speed: float = 100.0,
    noise: float = 0.0,
    seed: int = 0,
) -> Motor:
    params = MotorParams(
        time_constant_s=tau_s,
        max_accel_radps2=accel,
        max_speed_radps=max_speed,
        counts_per_wheel_rad=CPR,
        velocity_noise_radps=noise,
    )
    return Motor(params, np.random.default_rng(seed))


def test_motor_first_order_step_response_matches_closed_form() -> None:
    # From rest towards 10 rad/s: omega(t) = 10 (1 - e^(-t/tau)),
    # angle(t) = 10 (t - tau (1 - e^(-t/tau))).
    motor = make_motor()
    for _ in range(137):
        motor.step(10.0, 0.001)
    t = 0.137
    assert motor.velocity_radps == pytest.approx(10.0 * (1 - math.exp(-t / TAU_S)), rel=1e-12)
    assert motor.angle_rad == pytest.approx(
        10.0 * (t - TAU_S * (1 - math.exp(-t / TAU_S))), rel=1e-12
    )


def test_motor_acceleration_limit_binds_then_exponential() -> None:
    # a = 100 rad/s^2, tau = 0.05 s: the knee is at |error| = 5 rad/s.  Target 20 from rest:
    # linear until omega = 15 (t1 = 0.15 s), then omega = 20 - 5 e^(-(t - t1)/tau).
    motor = make_motor(accel=100.0)
    motor.step(20.0, 0.1)
    assert motor.velocity_radps == pytest.approx(10.0, rel=1e-12)
    assert motor.angle_rad == pytest.approx(0.5 * 100.0 * 0.1**2, rel=1e-12)
    assert motor.acceleration_radps2 == pytest.approx(100.0)
    motor.step(20.0, 0.1)  # t = 0.2: 0.05 s linear to 15, then 0.05 s exponential
    expected = 20.0 - 5.0 * math.exp(-0.05 / TAU_S)
    assert motor.velocity_radps == pytest.approx(expected, rel=1e-12)


def test_motor_never_exceeds_acceleration_limit() -> None:
    motor = make_motor(accel=50.0)
    for target in (30.0, -30.0, 0.0, 12.0):
        for _ in range(200):
            before = motor.velocity_radps
            motor.step(target, 0.002)
            assert abs(motor.velocity_radps - before) <= 50.0 * 0.002 + 1e-12


def test_motor_speed_limit_clamps_target() -> None:
    motor = make_motor(max_speed=8.0)
    peak = 0.0
    for _ in range(2000):
        motor.step(50.0, 0.001)
        peak = max(peak, motor.velocity_radps)
    assert peak <= 8.0
    assert motor.velocity_radps == pytest.approx(8.0, abs=1e-9)


@given(
    target=st.floats(-40.0, 40.0),
    omega0=st.floats(-40.0, 40.0),
    dt1=st.floats(1e-5, 0.2),
    dt2=st.floats(1e-5, 0.2),
    accel=st.floats(10.0, 2000.0),
)
def test_motor_result_does_not_depend_on_step_size(
    target: float, omega0: float, dt1: float, dt2: float, accel: float
) -> None:
    one = make_motor(accel=accel)
    two = make_motor(accel=accel)
    for m in (one, two):
        m.step(omega0, 10.0)  # settle at omega0 (10 s = 200 tau)
    start_one, start_two = one.angle_rad, two.angle_rad
    one.step(target, dt1 + dt2)
    two.step(target, dt1)
    two.step(target, dt2)
    assert two.velocity_radps == pytest.approx(one.velocity_radps, abs=1e-9)
    assert two.angle_rad - start_two == pytest.approx(one.angle_rad - start_one, abs=1e-9)


def test_motor_encoder_is_floor_of_true_angle() -> None:
    motor = make_motor(tau_s=1e-4, accel=1e6)  # settles in well under a millisecond
    motor.step(1.0, 0.0155)  # angle = 0.0155 - 1e-4 = 0.0154 rad -> 1.54 counts -> 1
    assert motor.angle_rad == pytest.approx(0.0154, rel=1e-9)
    assert motor.encoder_counts() == 1
    motor.step(-1.0, 0.0316)  # back through zero: angle ~ -0.0163 rad -> -1.63 counts -> -2
    assert motor.angle_rad < -0.016
    assert motor.encoder_counts() == math.floor(motor.angle_rad * CPR) == -2


def test_motor_frozen_encoder_holds_count_and_loses_edges() -> None:
    motor = make_motor(tau_s=1e-4, accel=1e6)
    motor.step(1.0, 0.1)
    held = motor.encoder_counts()
    motor.freeze_encoder()
    motor.step(1.0, 0.1)  # ~10 counts pass while frozen
    assert motor.encoder_counts() == held
    assert motor.measured_velocity_radps() == 0.0
    motor.unfreeze_encoder()
    assert motor.encoder_counts() == held  # continues from the held count
    motor.step(1.0, 0.1)
    assert motor.encoder_counts() == pytest.approx(held + 10, abs=1)


def test_motor_reset_encoder_restarts_at_zero_with_same_edges() -> None:
    motor = make_motor(tau_s=1e-4, accel=1e6)
    motor.step(1.0, 0.1234)
    edges_before = math.floor(motor.angle_rad * CPR)
    motor.reset_encoder()
    assert motor.encoder_counts() == 0
    motor.step(1.0, 0.05)
    assert motor.encoder_counts() == math.floor(motor.angle_rad * CPR) - edges_before


def test_motor_velocity_noise_is_seeded_and_has_its_sigma() -> None:
    a = make_motor(noise=0.1, seed=7)
    b = make_motor(noise=0.1, seed=7)
    samples_a = np.array([a.measured_velocity_radps() for _ in range(4000)])
    samples_b = np.array([b.measured_velocity_radps() for _ in range(4000)])
    np.testing.assert_array_equal(samples_a, samples_b)
    # 4000 samples: the standard error of the sample sigma is about 0.1 / sqrt(8000) ~ 0.0011.
    assert float(np.std(samples_a)) == pytest.approx(0.1, abs=0.006)
    assert abs(float(np.mean(samples_a))) < 0.01
    assert make_motor(noise=0.0).measured_velocity_radps() == 0.0


def test_motor_current_follows_torque_and_its_sign() -> None:
    motor = make_motor(accel=100.0)
    assert motor.current_a() == 0.0  # at rest: no torque
    motor.step(20.0, 0.01)  # accelerating at the limit (100 rad/s^2), at 1 rad/s
    accelerating = motor.current_a()
    assert accelerating == pytest.approx(0.2 + 0.05 * 1.0 + 0.01 * 100.0)
    for _ in range(100):
        motor.step(20.0, 0.01)
    cruising = motor.current_a()
    assert accelerating > cruising > 0.2
    backwards = make_motor(accel=100.0)
    backwards.step(-20.0, 0.01)
    assert backwards.current_a() == pytest.approx(-accelerating)


@pytest.mark.parametrize("dt", [-0.001, math.nan, math.inf])
def test_motor_rejects_bad_dt(dt: float) -> None:
    with pytest.raises(ValueError, match="dt_s"):
        make_motor().step(1.0, dt)


def test_motor_params_reject_non_positive_values() -> None:
    with pytest.raises(ValueError, match="time_constant_s"):
        MotorParams(
            time_constant_s=0.0,
            max_accel_radps2=1.0,
            max_speed_radps=1.0,
            counts_per_wheel_rad=1.0,
        )
