"""The node's ``pose`` topic without a graph: a PoseWithCovarianceStamped as add_pose fields."""

from __future__ import annotations

import math

import pytest

from tests.ros2.conftest import require

require("rclpy", "geometry_msgs")

from geometry_msgs.msg import PoseWithCovarianceStamped  # noqa: E402

from mecanum_drive.api.protocol import planar_covariance  # noqa: E402
from mecanum_drive.ros2.convert import (  # noqa: E402
    pose_fields,
    ros_to_monotonic_s,
    yaw_from_quaternion,
)
from mecanum_drive.telemetry.stamps import StampMap  # noqa: E402


@pytest.mark.parametrize("yaw", [0.0, 0.5, -2.0, math.pi - 1e-9, -math.pi / 2])
def test_yaw_from_quaternion_is_the_rotation_about_z(yaw: float) -> None:
    assert yaw_from_quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)) == pytest.approx(
        yaw, abs=1e-12
    )


def test_pose_fields_move_the_stamp_to_the_drive_clock() -> None:
    # ROS time = monotonic + 1.7e18 ns (an epoch clock); stamp 1.7e9 s + 12.25 s on ROS time.
    clock = StampMap(1_700_000_000 * 1_000_000_000)
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = "odom"
    msg.header.stamp.sec = 1_700_000_012
    msg.header.stamp.nanosec = 250_000_000
    msg.pose.pose.position.x = 1.5
    msg.pose.pose.position.y = -0.25
    msg.pose.pose.orientation.z = math.sin(0.3)
    msg.pose.pose.orientation.w = math.cos(0.3)
    cov = [0.0] * 36
    cov[0], cov[1], cov[6], cov[7], cov[35] = 1e-4, 1e-5, 1e-5, 2e-4, 3e-4
    msg.pose.covariance = cov
    fields = pose_fields(msg, clock)
    assert fields.stamp_s == pytest.approx(12.25)
    assert ros_to_monotonic_s(clock.to_ns(12.25), clock) == pytest.approx(12.25)
    assert (fields.x, fields.y) == (1.5, -0.25)
    assert fields.theta == pytest.approx(0.6)
    # The daemon reads rows and columns x, y, yaw of the 36.
    assert planar_covariance(fields.covariance) == (
        (1e-4, 1e-5, 0.0),
        (1e-5, 2e-4, 0.0),
        (0.0, 0.0, 3e-4),
    )
    msg.header.stamp.sec = 0
    msg.header.stamp.nanosec = 0
    assert pose_fields(msg, clock).stamp_s is None  # unstamped: now
