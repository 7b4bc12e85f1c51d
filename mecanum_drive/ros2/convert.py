"""Plain data (:mod:`mecanum_drive.telemetry.messages`' dicts) into rclpy messages, and an
incoming absolute pose into the daemon's ``add_pose`` fields.

One generic copy, driven by each message class's own field table (rosidl's ``SLOT_TYPES``): a
dict fills a nested message, a list of dicts becomes a sequence of that field's message type, a
``byte`` field takes an int, everything else is assigned as it is.  A key the message does not
have is an error (the mapping and the message definitions must agree: tests/ros2 checks it).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

from mecanum_drive.telemetry.stamps import NS_PER_S, StampMap


@cache
def _slot_types(cls: Any) -> dict[str, Any]:
    fields = cls.get_fields_and_field_types()
    return dict(zip(fields, cls.SLOT_TYPES, strict=True))


@cache
def _message_class(namespaces: tuple[str, ...], name: str) -> type:
    cls: type = getattr(importlib.import_module(".".join(namespaces)), name)
    return cls


def to_ros(cls: type, data: Mapping[str, Any]) -> Any:
    """A new ``cls`` message with the fields of ``data``.

    :raises KeyError: a key ``cls`` has no field for.
    """
    msg = cls()
    fill(msg, data)
    return msg


def fill(msg: Any, data: Mapping[str, Any]) -> None:
    """Set ``msg``'s fields from ``data`` (see the module docstring)."""
    cls: Any = type(msg)  # a rosidl message class (hashable, as every class)
    slots = _slot_types(cls)
    for key, value in data.items():
        slot = slots[key]
        if isinstance(value, Mapping):
            fill(getattr(msg, key), value)
            continue
        if isinstance(value, list) and value and isinstance(value[0], Mapping):
            element: Any = slot.value_type  # a sequence of messages: its element's type
            item_cls = _message_class(tuple(element.namespaces), element.name)
            setattr(msg, key, [to_ros(item_cls, item) for item in value])
        elif getattr(slot, "typename", None) in ("byte", "octet") and isinstance(value, int):
            setattr(msg, key, bytes([value]))
        else:
            setattr(msg, key, value)


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """The rotation about z of a quaternion (x, y, z, w), rad in (-pi, pi] (REP-103: the
    planar heading of an orientation whose roll and pitch are ~0)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def ros_to_monotonic_s(stamp_ns: int, clock: StampMap) -> float:
    """A ROS-time stamp (ns) on the drive's monotonic clock (s): :meth:`StampMap.to_ns` back."""
    return (stamp_ns - clock.offset_ns) / NS_PER_S


@dataclass(frozen=True, slots=True)
class PoseFields:
    """A ``geometry_msgs/PoseWithCovarianceStamped`` as ``add_pose`` fields.

    :param stamp_s: on the drive's monotonic clock, or None for an unstamped message (now).
    """

    x: float
    y: float
    theta: float
    covariance: tuple[float, ...]
    stamp_s: float | None


def pose_fields(msg: Any, clock: StampMap) -> PoseFields:
    """The fields of an incoming pose message (its frame is the caller's to check)."""
    stamp = msg.header.stamp
    stamp_ns = int(stamp.sec) * NS_PER_S + int(stamp.nanosec)
    pose = msg.pose.pose
    q = pose.orientation
    return PoseFields(
        float(pose.position.x),
        float(pose.position.y),
        yaw_from_quaternion(float(q.x), float(q.y), float(q.z), float(q.w)),
        tuple(float(v) for v in msg.pose.covariance),
        None if stamp_ns == 0 else ros_to_monotonic_s(stamp_ns, clock),
    )
