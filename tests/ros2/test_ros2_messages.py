"""The telemetry mapping against the real ROS 2 messages (the ros2 extra): the schema texts are
the installed ``.msg`` files' fields, and a message encoded by the daemon's CDR encoder decodes,
with rclpy's own type support, to what the node builds from the same data."""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path
from typing import Any

import pytest

from mecanum_drive.telemetry import messages as m
from mecanum_drive.telemetry.schemas import DEFINITIONS
from tests.ros2.conftest import require


def _fields(text: str) -> list[str]:
    out = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if line:
            out.append(re.sub(r"\s+", " ", line))
    return out


def test_schema_definitions_match_the_installed_msg_files() -> None:
    require("rclpy")
    share = Path(sys.prefix) / "share"
    checked = []
    for name, text in DEFINITIONS.items():
        package, msg = name.split("/")
        path = share / package / "msg" / f"{msg}.msg"
        if not path.exists():
            continue  # tf2_msgs, can_msgs: no wheel (docs/ros2.md)
        ours = _fields(text)
        theirs = [f for f in _fields(path.read_text()) if "=" not in f or f in ours]
        assert ours == theirs, name
        checked.append(name)
    assert len(checked) >= 15, checked


def _samples() -> list[tuple[str, str, dict[str, Any]]]:
    odometry = {
        "pose": {"x": 1.5, "y": -0.25, "theta": 0.3},
        "twist": {"vx": 0.2, "vy": 0.0, "wz": 0.1},
        "pose_covariance": [0.001 * i for i in range(36)],
        "twist_covariance": [math.pi] * 36,
    }
    odom = m.odometry_message(odometry, 1_700_000_000_123_456_789)
    assert odom is not None
    health = {"state": "FAULT", "reason": "rear_right: x", "boards": [{"wheel": "rear_right"}]}
    statuses = m.drive_statuses(health, "robot", m.DiagnosticLimits(0.35, 0.2))
    return [
        ("nav_msgs.msg", "Odometry", odom),
        (
            "sensor_msgs.msg",
            "JointState",
            m.joint_state_message(5, ["a", "b"], [1.0, 2.0], [3.0, 4.0]),
        ),
        ("diagnostic_msgs.msg", "DiagnosticArray", m.diagnostic_array_message(9, statuses)),
        (
            "geometry_msgs.msg",
            "TwistStamped",
            m.twist_stamped_message(7, "base_link", {"vx": 1.0, "vy": 2.0, "wz": 3.0}),
        ),
    ]


@pytest.mark.parametrize("index", range(4))
def test_cdr_bytes_decode_with_rclpy_to_what_the_node_publishes(index: int) -> None:
    require("rclpy", "mcap_ros2")
    import importlib

    from rclpy.serialization import deserialize_message

    from mecanum_drive.ros2.convert import to_ros
    from mecanum_drive.telemetry.cdr import CdrEncoder

    module, name, data = _samples()[index]
    cls = getattr(importlib.import_module(module), name)
    type_name = f"{module.split('.')[0]}/msg/{name}"
    decoded = deserialize_message(CdrEncoder().encode(type_name, data), cls)
    assert decoded == to_ros(cls, data)
