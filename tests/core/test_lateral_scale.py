"""The host's lateral-skid factor ``geometry.lateral_scale`` in the kinematics (docs K7)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_drive.config import RobotConfig
from mecanum_drive.core.kinematics import (
    MecanumKinematics,
    desaturate_values,
    kinematics_from_config,
)
from mecanum_drive.errors import KinematicsError

speeds = st.floats(min_value=-3.0, max_value=3.0)
scales = st.floats(min_value=0.5, max_value=1.2)


def _pair(scale: float) -> tuple[MecanumKinematics, MecanumKinematics]:
    return (
        MecanumKinematics.standard(0.0762, 0.25, 0.22),
        MecanumKinematics.standard(0.0762, 0.25, 0.22, lateral_scale=scale),
    )


def test_lateral_scale_multiplies_the_forward_vy() -> None:
    # A pure strafe's wheel speeds at scale 1: (-v, v, v, -v) / r gives vy = v.  At 0.88 the
    # same wheel speeds mean 0.88 v over the ground; vx and wz stay 0.
    plain, skid = _pair(0.88)
    wheels = plain.inverse_array(0.0, 0.5, 0.0)
    np.testing.assert_allclose(skid.forward_array(wheels), [0.0, 0.44, 0.0], atol=1e-12)


def test_lateral_scale_divides_the_commanded_vy() -> None:
    # To strafe 0.44 m/s over the ground at scale 0.88 the wheels turn as for 0.5 m/s.
    plain, skid = _pair(0.88)
    np.testing.assert_allclose(
        skid.inverse_array(0.1, 0.44, 0.3), plain.inverse_array(0.1, 0.5, 0.3), rtol=1e-12
    )


@given(speeds, speeds, speeds, scales)
def test_lateral_scale_round_trip_and_slip_residual(
    vx: float, vy: float, wz: float, scale: float
) -> None:
    plain, skid = _pair(scale)
    wheels = skid.inverse_array(vx, vy, wz)
    np.testing.assert_allclose(skid.forward_array(wheels), [vx, vy, wz], atol=1e-9)
    # The residual projection I - T T+ does not depend on the scale: the slip gate sees the same.
    w = np.array([1.0, -2.0, 0.5, 3.0])
    np.testing.assert_allclose(skid.slip_residual_vector(w), plain.slip_residual_vector(w))


def test_lateral_scale_is_validated() -> None:
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(KinematicsError, match="lateral_scale"):
            MecanumKinematics.standard(0.0762, 0.25, 0.22, lateral_scale=bad)


def test_config_lateral_scale_reaches_the_host_model(robot_config: RobotConfig) -> None:
    assert robot_config.geometry.lateral_scale == 1.0  # the documented default
    cfg = robot_config.replace(
        geometry=dataclasses.replace(robot_config.geometry, lateral_scale=0.88)
    )
    kin = kinematics_from_config(cfg)
    np.testing.assert_allclose(
        kin.forward_array(kinematics_from_config(robot_config).inverse_array(0.0, 1.0, 0.0)),
        [0.0, 0.88, 0.0],
        atol=1e-12,
    )


def test_lateral_scale_strafe_still_saturates_within_the_wheel_limit(
    robot_config: RobotConfig,
) -> None:
    # A strafe at the vy limit (1 m/s) with scale 0.5 needs 2 m/s of kinematic strafe:
    # |w| = 2 / 0.0762 = 26.2 rad/s > 20 rad/s, so desaturation scales all four by one factor
    # and none exceeds max_wheel_speed_radps; the direction (pure strafe) is kept.
    cfg = robot_config.replace(
        geometry=dataclasses.replace(robot_config.geometry, lateral_scale=0.5)
    )
    kin = kinematics_from_config(cfg)
    limit = cfg.control.max_wheel_speed_radps
    wheels, factor = desaturate_values(kin.inverse_values(0.0, 1.0, 0.0), limit)
    assert factor < 1.0
    assert max(abs(w) for w in wheels) <= limit
    vx, vy, wz = kin.forward_array(np.array(wheels))
    assert abs(vx) < 1e-12
    assert abs(wz) < 1e-12
    assert vy == pytest.approx(factor * 1.0)
