"""The ROS 2 message definitions the sinks write, as ``ros2msg`` schema text.

An MCAP file (and a Foxglove channel) carries each message type's definition with its
dependencies concatenated, as rosbag2 writes them: the type's own fields, then for every type it
uses a line of ``=`` and ``MSG: package/Name`` followed by that type's fields.  The definitions
below are those of ROS 2's interface packages (comments and constants that do not change the
layout left out, except ``DiagnosticStatus``' levels), and ``can_msgs/msg/Frame`` of
ros-industrial's ``ros_canopen`` as ros2_socketcan publishes it.  tests/telemetry checks them
against the installed ``.msg`` files where the ROS wheels are installed.
"""

from __future__ import annotations

import re
from functools import cache

#: Field definitions by ``package/Name``.  A type without a package is of the same package.
DEFINITIONS: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation",
    "geometry_msgs/PoseWithCovariance": "Pose pose\nfloat64[36] covariance",
    "geometry_msgs/Twist": "Vector3 linear\nVector3 angular",
    "geometry_msgs/TwistWithCovariance": "Twist twist\nfloat64[36] covariance",
    "geometry_msgs/TwistStamped": "std_msgs/Header header\nTwist twist",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation",
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\nTransform transform"
    ),
    "nav_msgs/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist"
    ),
    "sensor_msgs/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort"
    ),
    "diagnostic_msgs/KeyValue": "string key\nstring value",
    "diagnostic_msgs/DiagnosticStatus": (
        "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\n"
        "byte level\nstring name\nstring message\nstring hardware_id\nKeyValue[] values"
    ),
    "diagnostic_msgs/DiagnosticArray": "std_msgs/Header header\nDiagnosticStatus[] status",
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms",
    "can_msgs/Frame": (
        "std_msgs/Header header\nuint32 id\nbool is_rtr\nbool is_extended\nbool is_error\n"
        "uint8 dlc\nuint8[8] data"
    ),
}

PRIMITIVES = frozenset(
    (
        *("bool", "byte", "char", "float32", "float64", "string", "wstring"),
        *("int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64"),
    )
)
_SEPARATOR = "=" * 80


def short_name(type_name: str) -> str:
    """``nav_msgs/msg/Odometry`` -> ``nav_msgs/Odometry`` (the key of :data:`DEFINITIONS`)."""
    parts = type_name.split("/")
    return f"{parts[0]}/{parts[-1]}"


def dependencies(type_name: str) -> list[str]:
    """The types ``type_name`` uses, directly or not, in first-use order (depth first).

    :raises KeyError: a type without a definition here.
    """
    order: list[str] = []

    def visit(name: str) -> None:
        package = name.split("/", maxsplit=1)[0]
        for line in DEFINITIONS[name].splitlines():
            field_type = re.split(r"[\s\[<]", line.strip(), maxsplit=1)[0]
            if field_type in PRIMITIVES or "=" in line.split()[1]:
                continue
            used = field_type if "/" in field_type else f"{package}/{field_type}"
            if used not in order:
                order.append(used)
                visit(used)

    visit(short_name(type_name))
    return order


@cache
def schema_text(type_name: str) -> str:
    """The concatenated ``ros2msg`` definition of ``type_name`` (``pkg/msg/Name`` or
    ``pkg/Name``), as rosbag2 writes it into an MCAP schema record."""
    name = short_name(type_name)
    parts = [DEFINITIONS[name]]
    for used in dependencies(name):
        parts.append(f"{_SEPARATOR}\nMSG: {used}\n{DEFINITIONS[used]}")
    return "\n".join(parts) + "\n"
