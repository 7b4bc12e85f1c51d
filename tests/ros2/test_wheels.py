"""The wheels' joint states from the health payload: speed as measured, angle integrated."""

from __future__ import annotations

import pytest

from mecanum_drive.ros2.wheels import WheelStates, check_joint_names

WHEELS = ("front_left", "front_right", "rear_left", "rear_right")


def _health(stamp_s: float, speed: float, **extra: object) -> dict[str, object]:
    return {
        "stamp_s": stamp_s,
        "boards": [
            {"wheel": w, "measured_speed_radps": speed, "feedback_age_s": 0.01, **extra}
            for w in WHEELS
        ],
    }


def test_the_angle_integrates_the_speed_over_the_feedback_times() -> None:
    states = WheelStates()
    first = states.update(_health(10.0, 2.0))
    assert first is not None
    assert first.positions_rad == (0.0,) * 4
    assert first.stamp_s == pytest.approx(9.99)  # the feedback's time, not the payload's
    # 0.5 s later at 4 rad/s: trapezoid (2 + 4) / 2 * 0.5 = 1.5 rad.
    second = states.update(_health(10.5, 4.0))
    assert second is not None
    assert second.positions_rad == pytest.approx((1.5,) * 4)
    assert second.velocities_radps == (4.0,) * 4


def test_an_angle_in_the_payload_is_used_as_it_is() -> None:
    states = WheelStates()
    sample = states.update(_health(1.0, 0.0, position_rad=3.25))
    assert sample is not None
    assert sample.positions_rad == (3.25,) * 4


def test_no_sample_before_every_board_has_feedback() -> None:
    health = _health(1.0, 0.0)
    health["boards"][2]["feedback_age_s"] = None  # type: ignore[index]
    assert WheelStates().update(health) is None
    assert WheelStates().update({"stamp_s": None}) is None


def test_joint_names_must_name_four_distinct_wheels() -> None:
    assert check_joint_names(["a", "b", "c", "d"]) is None
    assert "expected 4" in (check_joint_names(["a", "b"]) or "")
    assert "distinct" in (check_joint_names(["a", "a", "c", "d"]) or "")
