"""The drive's data as ROS 2 messages, in plain data: one mapping for every sink.

Pure: each function takes the drive's plain data (the socket API's ``odometry`` and ``health``
payloads, docs/api.md, which the daemon builds the same way) and a stamp already on the target
clock (ns, :mod:`~mecanum_drive.telemetry.stamps`), and returns a ``dict`` laid out as the ROS
message: field names as in the ``.msg`` file, nested messages as dicts, arrays as lists.  The
CDR encoder of the daemon's sinks takes these dicts as they are; the ROS 2 node copies them into
rclpy messages (:mod:`mecanum_drive.ros2.convert`).

The health payload is read by key and tolerantly: a key this module does not know is ignored,
one it expects and does not find reads as "not reported".  Board fields the daemon may carry
(``bus_voltage_v``, ``motor_current_a``, ``temperature_c``, the WheelStatus signals) are shown
when present.

:data:`CHANNELS` is the one list of what the daemon's sinks write: topic and type, the same in
an MCAP file and on the Foxglove live view.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from mecanum_drive.bus.mcap_frames import FROM_BUS_TOPIC, TO_BUS_TOPIC
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.telemetry.stamps import NS_PER_S

#: The node name the statuses are filed under (``name: task``, as diagnostic_updater does).
DIAGNOSTIC_PREFIX = "mecanum_drive"
#: The wheels' joint names in :data:`~mecanum_drive.core.wheels.WHEEL_ORDER` (a URDF names its
#: wheel joints so; the ROS 2 node's ``joint_names`` parameter overrides them).
WHEEL_JOINT_NAMES: tuple[str, ...] = tuple(f"{w.value}_wheel_joint" for w in WHEEL_ORDER)
#: CAN frames carry 8 data bytes at most (classic CAN; can_msgs/msg/Frame's ``uint8[8]``).
CAN_DATA_BYTES = 8


class Level(enum.IntEnum):
    """diagnostic_msgs/msg/DiagnosticStatus levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclass(frozen=True, slots=True)
class Channel:
    """One topic the daemon's sinks write.

    :param topic: the ROS topic name.
    :param type_name: the ROS 2 message type (``package/msg/Name``).
    :param what: one line for the docs and the log.
    """

    topic: str
    type_name: str
    what: str


ODOM = Channel("/odom", "nav_msgs/msg/Odometry", "the drive's odometry (EKF), with covariance")
TF = Channel("/tf", "tf2_msgs/msg/TFMessage", "odom -> base_link from the odometry")
JOINT_STATES = Channel(
    "/joint_states", "sensor_msgs/msg/JointState", "each wheel's angle (rad) and speed (rad/s)"
)
DIAGNOSTICS = Channel(
    "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "the drive, each board, loop, link"
)
CMD_VEL = Channel(
    "/cmd_vel", "geometry_msgs/msg/TwistStamped", "the setpoint the watchdog let through"
)
CMD_VEL_OUT = Channel(
    "/cmd_vel_out",
    "geometry_msgs/msg/TwistStamped",
    "the twist commanded (limited, desaturated; zero unless ACTIVE)",
)
FROM_CAN_BUS = Channel(FROM_BUS_TOPIC, "can_msgs/msg/Frame", "every CAN frame received")
TO_CAN_BUS = Channel(TO_BUS_TOPIC, "can_msgs/msg/Frame", "every CAN frame the host sent")
GROUND_TRUTH = Channel(
    "/sim/ground_truth", "nav_msgs/msg/Odometry", "the simulator's ground truth (--simulate)"
)

#: What the daemon's sinks write, in this order (the ground truth only with ``--simulate``).
CHANNELS: tuple[Channel, ...] = (
    FROM_CAN_BUS,
    TO_CAN_BUS,
    ODOM,
    TF,
    JOINT_STATES,
    DIAGNOSTICS,
    CMD_VEL,
    CMD_VEL_OUT,
    GROUND_TRUTH,
)


def time_message(stamp_ns: int) -> dict[str, int]:
    """builtin_interfaces/msg/Time of a stamp in ns (``nanosec`` in [0, 1e9))."""
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return {"sec": sec, "nanosec": nanosec}


def stamp_ns_of(time_msg: Mapping[str, int]) -> int:
    """The stamp (ns) of a builtin_interfaces/msg/Time."""
    return int(time_msg["sec"]) * NS_PER_S + int(time_msg["nanosec"])


def header(stamp_ns: int, frame_id: str) -> dict[str, Any]:
    """std_msgs/msg/Header."""
    return {"stamp": time_message(stamp_ns), "frame_id": frame_id}


def _finite(values: Iterable[Any]) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def odometry_message(
    odometry: Mapping[str, Any],
    stamp_ns: int,
    *,
    frame_id: str | None = None,
    child_frame_id: str | None = None,
) -> dict[str, Any] | None:
    """nav_msgs/msg/Odometry from the API's ``odometry`` payload (or the truth's ``pose`` and
    ``twist``, without covariance: zeros).

    :param stamp_ns: the payload's ``stamp_s`` on the target clock.
    :param frame_id: overrides the payload's ``frame_id`` (default ``odom``).
    :returns: None when a value is missing or not finite (a NaN must not reach a consumer).
    """
    pose, twist = odometry.get("pose") or {}, odometry.get("twist") or {}
    raw: list[Any] = [pose.get("x"), pose.get("y"), pose.get("theta")]
    raw += [twist.get("vx"), twist.get("vy"), twist.get("wz")]
    pose_cov = list(odometry.get("pose_covariance") or [0.0] * 36)
    twist_cov = list(odometry.get("twist_covariance") or [0.0] * 36)
    if not _finite((*raw, *pose_cov, *twist_cov)):
        return None
    if len(pose_cov) != 36 or len(twist_cov) != 36:
        return None
    x, y, theta, vx, vy, wz = (float(v) for v in raw)
    return {
        "header": header(stamp_ns, frame_id or str(odometry.get("frame_id") or "odom")),
        "child_frame_id": child_frame_id or str(odometry.get("child_frame_id") or "base_link"),
        "pose": {
            "pose": {
                "position": {"x": x, "y": y, "z": 0.0},
                "orientation": _yaw_quaternion(theta),
            },
            "covariance": [float(v) for v in pose_cov],
        },
        "twist": {
            "twist": {
                "linear": {"x": vx, "y": vy, "z": 0.0},
                "angular": {"x": 0.0, "y": 0.0, "z": wz},
            },
            "covariance": [float(v) for v in twist_cov],
        },
    }


def _yaw_quaternion(theta_rad: float) -> dict[str, float]:
    half = 0.5 * theta_rad
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


def transform_message(odom_msg: Mapping[str, Any]) -> dict[str, Any]:
    """tf2_msgs/msg/TFMessage with the one transform an odometry message implies
    (``header.frame_id`` -> ``child_frame_id``, same stamp)."""
    pose = odom_msg["pose"]["pose"]
    position = pose["position"]
    return {
        "transforms": [
            {
                "header": dict(odom_msg["header"]),
                "child_frame_id": odom_msg["child_frame_id"],
                "transform": {
                    "translation": {"x": position["x"], "y": position["y"], "z": position["z"]},
                    "rotation": dict(pose["orientation"]),
                },
            }
        ]
    }


def joint_state_message(
    stamp_ns: int,
    names: Sequence[str],
    positions_rad: Sequence[float],
    velocities_radps: Sequence[float],
) -> dict[str, Any]:
    """sensor_msgs/msg/JointState of the wheels (no effort: the boards do not report torque)."""
    return {
        "header": header(stamp_ns, ""),
        "name": list(names),
        "position": [float(p) for p in positions_rad],
        "velocity": [float(v) for v in velocities_radps],
        "effort": [],
    }


def twist_stamped_message(
    stamp_ns: int, frame_id: str, twist: Mapping[str, float]
) -> dict[str, Any]:
    """geometry_msgs/msg/TwistStamped of a body twist ``{vx, vy, wz}``."""
    return {
        "header": header(stamp_ns, frame_id),
        "twist": {
            "linear": {"x": float(twist["vx"]), "y": float(twist["vy"]), "z": 0.0},
            "angular": {"x": 0.0, "y": 0.0, "z": float(twist["wz"])},
        },
    }


def can_frame_message(
    stamp_ns: int,
    channel: str,
    *,
    arbitration_id: int,
    data: bytes,
    dlc: int,
    is_extended_id: bool,
    is_remote_frame: bool,
    is_error_frame: bool,
) -> dict[str, Any]:
    """can_msgs/msg/Frame (``data`` padded to its eight bytes; ``dlc`` says how many count)."""
    payload = bytes(data[:CAN_DATA_BYTES])
    return {
        "header": header(stamp_ns, channel),
        "id": int(arbitration_id),
        "is_rtr": bool(is_remote_frame),
        "is_extended": bool(is_extended_id),
        "is_error": bool(is_error_frame),
        "dlc": int(dlc),
        "data": payload + bytes(CAN_DATA_BYTES - len(payload)),
    }


# -- diagnostics -----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class DiagnosticLimits:
    """The configured limits a board's ages are judged by.

    :param status_timeout_s: ``health.status_timeout_s``.
    :param feedback_timeout_s: ``health.feedback_timeout_s``.
    """

    status_timeout_s: float
    feedback_timeout_s: float


def diagnostic_status(
    level: Level,
    name: str,
    message: str,
    hardware_id: str,
    values: Mapping[str, Any],
) -> dict[str, Any]:
    """diagnostic_msgs/msg/DiagnosticStatus; values as strings (:func:`format_value`)."""
    return {
        "level": int(level),
        "name": name,
        "message": message,
        "hardware_id": hardware_id,
        "values": [{"key": k, "value": format_value(v)} for k, v in values.items()],
    }


def diagnostic_array_message(
    stamp_ns: int, statuses: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """diagnostic_msgs/msg/DiagnosticArray."""
    return {"header": header(stamp_ns, ""), "status": [dict(s) for s in statuses]}


def format_value(value: Any) -> str:
    """A KeyValue's value: numbers to 6 significant digits, None as ``n/a``, lists joined."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list | tuple):
        return ",".join(format_value(v) for v in value) or "none"
    if isinstance(value, Mapping):
        return ",".join(f"{k}={format_value(v)}" for k, v in value.items()) or "none"
    return str(value)


def drive_statuses(
    health: Mapping[str, Any], robot_name: str, limits: DiagnosticLimits
) -> list[dict[str, Any]]:
    """The drive's diagnostics from a health payload: the drive, each board, the control loop and
    the CAN link, in that order."""
    state = str(health.get("state", "unknown"))
    statuses = [_drive_status(health, state, robot_name)]
    for board in health.get("boards") or []:
        if isinstance(board, Mapping):
            statuses.append(_board_status(board, state, robot_name, limits))
    statuses.append(_loop_status(health.get("loop") or {}, robot_name))
    statuses.append(_link_status(health.get("link") or {}, robot_name))
    return statuses


_DRIVE_LEVELS = {
    "DISABLED": Level.OK,
    "ARMING": Level.OK,
    "ACTIVE": Level.OK,
    "ESTOP": Level.WARN,  # a safe, latched state somebody asked for, not a fault of the drive
    "FAULT": Level.ERROR,
}


def _drive_status(health: Mapping[str, Any], state: str, robot_name: str) -> dict[str, Any]:
    level = _DRIVE_LEVELS.get(state, Level.STALE)
    alive = health.get("receiver_alive")
    if alive is False:
        level = Level.ERROR
    setpoints = health.get("setpoints") or {}
    commanded = health.get("commanded") or {}
    values: dict[str, Any] = {
        "state": state,
        "reason": health.get("reason"),
        "receiver_alive": alive,
        "setpoints_rejected": setpoints.get("rejected"),
        "setpoints_clamped": setpoints.get("clamped"),
        "setpoint_timeouts": setpoints.get("timeouts"),
        "last_rejection": setpoints.get("last_rejection"),
        "setpoint_age_s": setpoints.get("age_s"),
        "commanded_vx_mps": commanded.get("vx"),
        "commanded_vy_mps": commanded.get("vy"),
        "commanded_wz_radps": commanded.get("wz"),
    }
    return diagnostic_status(
        level,
        f"{DIAGNOSTIC_PREFIX}: drive",
        f"{state}: {health.get('reason', '')}",
        robot_name,
        values,
    )


#: Board fields shown as they come, when the health carries them (WheelStatus signals).
_BOARD_EXTRAS = ("bus_voltage_v", "motor_current_a", "temperature_c", "firmware_major")


def _board_status(
    board: Mapping[str, Any], drive_state: str, robot_name: str, limits: DiagnosticLimits
) -> dict[str, Any]:
    wheel = str(board.get("wheel", "?"))
    status_age = board.get("status_age_s")
    feedback_age = board.get("feedback_age_s")
    faults = list(board.get("faults") or [])
    board_state = board.get("state")
    driving = drive_state in ("ARMING", "ACTIVE")
    problems: list[str] = []
    level = Level.OK
    if status_age is None:
        level, problems = Level.STALE, ["no status received"]
    else:
        if status_age > limits.status_timeout_s:
            problems.append(f"status stale ({status_age:.3f} s > {limits.status_timeout_s:g} s)")
        if faults:
            problems.append(f"fault {'|'.join(str(f) for f in faults)}")
        if board_state == "FAULT":
            problems.append("board in FAULT")
        if driving and (feedback_age is None or feedback_age > limits.feedback_timeout_s):
            problems.append("feedback stale")
        if problems:
            level = Level.ERROR
    values: dict[str, Any] = {
        "node_id": board.get("node_id"),
        "board_state": board_state,
        "faults": faults,
        "armed": board.get("armed"),
        "status_age_s": status_age,
        "feedback_age_s": feedback_age,
        "measured_speed_radps": board.get("measured_speed_radps"),
        "rejected_frames": board.get("rejected_frames"),
    }
    for key in _BOARD_EXTRAS:
        values[key] = board.get(key)
    message = "; ".join(problems) if problems else str(board_state or "ok")
    return diagnostic_status(
        level,
        f"{DIAGNOSTIC_PREFIX}: board {wheel}",
        message,
        f"{robot_name}/node{board.get('node_id')}",
        values,
    )


def _number(value: Any) -> float:
    """A number from the payload, or NaN (missing, null, not a number)."""
    return float(value) if isinstance(value, int | float) else math.nan


def _loop_status(loop: Mapping[str, Any], robot_name: str) -> dict[str, Any]:
    loop_hz = _number(loop.get("loop_hz"))
    late99 = _number(loop.get("lateness_p99_s"))
    level = Level.OK
    message = "on time"
    # Later than a whole period at p99: the loop is not keeping its rate.
    if loop_hz > 0 and late99 > 1.0 / loop_hz:
        level, message = Level.WARN, f"p99 lateness {late99 * 1e3:.1f} ms > one period"
    if loop.get("cycle_errors"):
        level, message = Level.WARN, f"{loop.get('cycle_errors')} cycle errors"
    return diagnostic_status(
        level, f"{DIAGNOSTIC_PREFIX}: control loop", message, robot_name, dict(loop)
    )


def _link_status(link: Mapping[str, Any], robot_name: str) -> dict[str, Any]:
    level, message = Level.OK, "ok"
    if link.get("bus_off"):
        level, message = Level.ERROR, "bus off"
    elif link.get("last_error"):
        message = f"last error: {link.get('last_error')}"
    return diagnostic_status(
        level, f"{DIAGNOSTIC_PREFIX}: CAN link", message, robot_name, dict(link)
    )
