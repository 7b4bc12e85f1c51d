"""The pure mapping from the drive's plain data to ROS-shaped messages, the schema texts, and the
monotonic-to-ROS stamp map."""

from __future__ import annotations

import math

import pytest

from mecanum_drive.telemetry import messages as m
from mecanum_drive.telemetry.schemas import dependencies, schema_text
from mecanum_drive.telemetry.stamps import StampMap

LIMITS = m.DiagnosticLimits(status_timeout_s=0.35, feedback_timeout_s=0.2)


def _odometry(**changes: object) -> dict[str, object]:
    data: dict[str, object] = {
        "stamp_s": 12.5,
        "frame_id": "odom",
        "child_frame_id": "base_link",
        "initialized": True,
        "pose": {"x": 1.0, "y": -2.0, "theta": math.pi / 2},
        "twist": {"vx": 0.5, "vy": 0.1, "wz": -0.2},
        "pose_covariance": [float(i) for i in range(36)],
        "twist_covariance": [float(-i) for i in range(36)],
    }
    data.update(changes)
    return data


def _board(wheel: str = "rear_right", **changes: object) -> dict[str, object]:
    board: dict[str, object] = {
        "wheel": wheel,
        "node_id": 3,
        "status_age_s": 0.05,
        "feedback_age_s": 0.005,
        "state": "ARMED",
        "faults": [],
        "armed": True,
        "rejected_frames": 0,
        "measured_speed_radps": 1.5,
    }
    board.update(changes)
    return board


def test_time_message_splits_nanoseconds() -> None:
    assert m.time_message(1_700_000_000_123_456_789) == {
        "sec": 1_700_000_000,
        "nanosec": 123_456_789,
    }
    assert m.stamp_ns_of(m.time_message(42)) == 42


def test_odometry_message_lays_out_pose_twist_and_covariance() -> None:
    msg = m.odometry_message(_odometry(), 7_000_000_001)
    assert msg is not None
    assert msg["header"] == {"stamp": {"sec": 7, "nanosec": 1}, "frame_id": "odom"}
    assert msg["child_frame_id"] == "base_link"
    pose = msg["pose"]["pose"]
    assert pose["position"] == {"x": 1.0, "y": -2.0, "z": 0.0}
    # A quarter turn about z: (0, 0, sin(pi/4), cos(pi/4)).
    assert pose["orientation"]["z"] == pytest.approx(math.sqrt(0.5))
    assert pose["orientation"]["w"] == pytest.approx(math.sqrt(0.5))
    assert msg["twist"]["twist"] == {
        "linear": {"x": 0.5, "y": 0.1, "z": 0.0},
        "angular": {"x": 0.0, "y": 0.0, "z": -0.2},
    }
    assert msg["pose"]["covariance"][35] == 35.0
    assert msg["twist"]["covariance"][35] == -35.0


def test_odometry_message_frame_ids_can_be_overridden() -> None:
    msg = m.odometry_message(_odometry(), 0, frame_id="world_odom", child_frame_id="chassis")
    assert msg is not None
    assert (msg["header"]["frame_id"], msg["child_frame_id"]) == ("world_odom", "chassis")


@pytest.mark.parametrize(
    "changes",
    [
        {"pose": {"x": None, "y": 0.0, "theta": 0.0}},  # the API sends NaN as null
        {"twist": {"vx": math.inf, "vy": 0.0, "wz": 0.0}},
        {"pose_covariance": [math.nan] * 36},
        {"twist_covariance": [0.0] * 35},
    ],
)
def test_odometry_message_refuses_what_a_consumer_must_not_get(changes: dict[str, object]) -> None:
    assert m.odometry_message(_odometry(**changes), 0) is None


def test_transform_message_is_the_odometry_pose() -> None:
    odom = m.odometry_message(_odometry(), 5)
    assert odom is not None
    (tf,) = m.transform_message(odom)["transforms"]
    assert tf["header"] == odom["header"]
    assert tf["child_frame_id"] == "base_link"
    assert tf["transform"]["translation"] == {"x": 1.0, "y": -2.0, "z": 0.0}
    assert tf["transform"]["rotation"] == odom["pose"]["pose"]["orientation"]


def test_can_frame_message_pads_data_to_eight_bytes() -> None:
    msg = m.can_frame_message(
        3,
        "can0",
        arbitration_id=0x123,
        data=b"\x01\x02",
        dlc=2,
        is_extended_id=False,
        is_remote_frame=False,
        is_error_frame=False,
    )
    assert msg["data"] == b"\x01\x02" + bytes(6)
    assert (msg["id"], msg["dlc"], msg["header"]["frame_id"]) == (0x123, 2, "can0")


def test_format_value_writes_numbers_lists_and_missing_values() -> None:
    assert m.format_value(None) == "n/a"
    assert m.format_value(True) == "true"
    assert m.format_value(0.123456789) == "0.123457"
    assert m.format_value(["A", "B"]) == "A,B"
    assert m.format_value([]) == "none"
    assert m.format_value({"x": 1}) == "x=1"


def _levels(health: dict[str, object]) -> dict[str, int]:
    return {s["name"]: s["level"] for s in m.drive_statuses(health, "robot", LIMITS)}


def test_a_healthy_active_drive_is_ok_everywhere() -> None:
    wheels = ("front_left", "front_right", "rear_left", "rear_right")
    health = {
        "state": "ACTIVE",
        "reason": "all boards armed",
        "boards": [_board(w) for w in wheels],
        "loop": {"loop_hz": 100.0, "lateness_p99_s": 0.001},
        "link": {"bus_off": False},
        "receiver_alive": True,
    }
    levels = _levels(health)
    assert set(levels.values()) == {m.Level.OK}
    assert len(levels) == 4 + 3  # drive, four boards, loop, link


def test_a_silent_board_is_an_error_and_the_fault_drive_too() -> None:
    health = {
        "state": "FAULT",
        "reason": "rear_right: status stale (0.400 s > 0.35 s)",
        "boards": [_board(status_age_s=0.4, feedback_age_s=0.4), _board("front_left")],
    }
    statuses = {s["name"]: s for s in m.drive_statuses(health, "robot", LIMITS)}
    assert statuses["mecanum_drive: drive"]["level"] == m.Level.ERROR
    silent = statuses["mecanum_drive: board rear_right"]
    assert silent["level"] == m.Level.ERROR
    assert silent["message"].startswith("status stale (0.400 s > 0.35 s)")
    assert silent["hardware_id"] == "robot/node3"
    assert statuses["mecanum_drive: board front_left"]["level"] == m.Level.OK


def test_board_levels_stale_fault_and_feedback() -> None:
    assert (
        _levels({"state": "DISABLED", "boards": [_board(status_age_s=None)]})[
            "mecanum_drive: board rear_right"
        ]
        == m.Level.STALE
    )
    faulted = _board(faults=["OVER_TEMPERATURE"], state="FAULT")
    statuses = m.drive_statuses({"state": "DISABLED", "boards": [faulted]}, "r", LIMITS)
    assert statuses[1]["level"] == m.Level.ERROR
    assert statuses[1]["message"] == "fault OVER_TEMPERATURE; board in FAULT"
    # Feedback only matters while the drive drives.
    quiet = _board(feedback_age_s=1.0)
    assert _levels({"state": "DISABLED", "boards": [quiet]})["mecanum_drive: board rear_right"] == 0
    assert _levels({"state": "ACTIVE", "boards": [quiet]})["mecanum_drive: board rear_right"] == 2


def test_board_status_shows_the_wheel_status_signals_when_present() -> None:
    board = _board(bus_voltage_v=24.25, temperature_c=41.0, some_future_key="ignored")
    statuses = m.drive_statuses({"state": "ACTIVE", "boards": [board]}, "r", LIMITS)
    values = {kv["key"]: kv["value"] for kv in statuses[1]["values"]}
    assert values["bus_voltage_v"] == "24.25"
    assert values["temperature_c"] == "41"
    assert values["motor_current_a"] == "n/a"  # not reported by this daemon
    assert "some_future_key" not in values


def test_estop_is_a_warning_and_unknown_states_stale() -> None:
    assert _levels({"state": "ESTOP"})["mecanum_drive: drive"] == m.Level.WARN
    assert _levels({})["mecanum_drive: drive"] == m.Level.STALE
    assert _levels({"state": "ACTIVE", "receiver_alive": False})["mecanum_drive: drive"] == 2


def test_loop_and_link_levels() -> None:
    late = {"state": "ACTIVE", "loop": {"loop_hz": 100.0, "lateness_p99_s": 0.02}}
    assert _levels(late)["mecanum_drive: control loop"] == m.Level.WARN
    bus_off = {"state": "ACTIVE", "link": {"bus_off": True}}
    assert _levels(bus_off)["mecanum_drive: CAN link"] == m.Level.ERROR


def test_schema_text_concatenates_dependencies_as_rosbag2_does() -> None:
    text = schema_text("nav_msgs/msg/Odometry")
    assert text.startswith("std_msgs/Header header\nstring child_frame_id\n")
    sections = text.split("=" * 80 + "\n")
    names = [s.splitlines()[0] for s in sections[1:]]
    assert names == [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: geometry_msgs/PoseWithCovariance",
        "MSG: geometry_msgs/Pose",
        "MSG: geometry_msgs/Point",
        "MSG: geometry_msgs/Quaternion",
        "MSG: geometry_msgs/TwistWithCovariance",
        "MSG: geometry_msgs/Twist",
        "MSG: geometry_msgs/Vector3",
    ]


def test_every_channel_type_has_a_complete_definition() -> None:
    for channel in m.CHANNELS:
        dependencies(channel.type_name)  # raises KeyError on a missing definition
        assert schema_text(channel.type_name).endswith("\n")


def test_stamp_map_reads_the_offset_between_the_tightest_reads() -> None:
    # Three tries; the second has the tightest monotonic reads (100, 110) around its target
    # read (5000): offset 5000 - 105.  The others were preempted (gaps of 900 and 50 ns).
    reads = iter([0, 900, 100, 110, 200, 250])
    targets = iter([4000, 5000, 6000])
    stamps = StampMap.read(lambda: next(targets), lambda: next(reads))
    assert stamps.offset_ns == 4895
    assert stamps.to_ns(2.0) == 2_000_004_895
    with pytest.raises(ValueError, match="finite"):
        stamps.to_ns(math.nan)
