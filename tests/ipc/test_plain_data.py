"""The one serializer (mecanum_drive.plain_data): dataclasses, enums, enum keys, tuples, NaN, and
the payloads built on it (the health snapshot, the truth sample) keeping their JSON."""

from __future__ import annotations

import enum
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_proto.messages import BoardState, FaultFlags
from mecanum_drive.api.protocol import Topic
from mecanum_drive.bus.port import LinkStats, RxSnapshot
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Pose2D, Twist
from mecanum_drive.core.wheels import Wheel
from mecanum_drive.plain_data import dumps, to_plain
from mecanum_drive.runtime.loop import DriveLoop
from mecanum_drive.sim.robot import SimulatedRobot


class Colour(enum.Enum):
    RED = 1


@dataclass(frozen=True, slots=True)
class Inner:
    twist: Twist
    speeds: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class Outer:
    name: str
    inner: Inner
    by_wheel: dict[Wheel, int]
    state: BoardState
    faults: FaultFlags
    missing: float | None


def test_plain_data_dataclasses_become_dicts_in_field_order() -> None:
    value = Outer(
        name="x",
        inner=Inner(Twist(0.1, -0.2, math.nan), (1.0, math.inf, -math.inf)),
        by_wheel={Wheel.REAR_LEFT: 3, Wheel.FRONT_LEFT: 1},
        state=BoardState.FAULT,
        faults=FaultFlags.ESTOP | FaultFlags.OVER_CURRENT,
        missing=None,
    )
    plain = to_plain(value)
    assert plain == {
        "name": "x",
        "inner": {"twist": {"vx": 0.1, "vy": -0.2, "wz": None}, "speeds": [1.0, None, None]},
        "by_wheel": {"rear_left": 3, "front_left": 1},  # the mapping's order, not sorted
        "state": "FAULT",
        "faults": ["OVER_CURRENT", "ESTOP"],  # lowest bit first
        "missing": None,
    }
    assert list(plain) == ["name", "inner", "by_wheel", "state", "faults", "missing"]


def test_plain_data_enums_read_the_same_everywhere() -> None:
    # A string enum by value, a flag by its members' names, any other enum by name.
    assert to_plain(Wheel.FRONT_RIGHT) == "front_right"
    assert to_plain(Topic.TRUTH) == "truth"
    assert to_plain(BoardState.IDLE) == "IDLE"
    assert to_plain(Colour.RED) == "RED"
    assert to_plain(FaultFlags(0)) == []
    assert to_plain({Topic.HEALTH: 1, 7: 2, "k": 3}) == {"health": 1, "7": 2, "k": 3}


@pytest.mark.parametrize(
    "bad",
    [{1, 2}, b"raw", object(), {(1, 2): 0}, {None: 1}, {True: 1}, {FaultFlags.ESTOP: 1}, Inner],
)
def test_plain_data_refuses_what_has_no_defined_form(bad: object) -> None:
    with pytest.raises(TypeError, match="no plain form"):
        to_plain(bad)


def test_plain_data_dumps_is_compact_strict_json() -> None:
    text = dumps({"a": [math.nan, 1.5], "b": Pose2D(1.0, 2.0, 0.5)})
    assert text == '{"a":[null,1.5],"b":{"x":1.0,"y":2.0,"theta":0.5}}'
    json.loads(text, parse_constant=lambda token: pytest.fail(f"token {token} written"))


_plain_leaves = st.none() | st.booleans() | st.integers() | st.text(max_size=5) | st.floats()
_plain_trees = st.recursive(
    _plain_leaves,
    lambda children: (
        st.lists(children, max_size=4)
        | st.tuples(children, children)
        | st.dictionaries(st.text(max_size=5) | st.sampled_from(Wheel), children, max_size=4)
    ),
    max_leaves=20,
)


@given(_plain_trees)
def test_plain_data_always_gives_strict_json_and_is_idempotent(value: Any) -> None:
    plain = to_plain(value)
    assert to_plain(plain) == plain
    assert json.loads(dumps(value)) == plain  # every float in it is finite: == holds


class _QuietHardware:
    """A hardware port with nothing received: every board age unknown, timing windows empty."""

    def send(self, messages: Sequence[object]) -> int:
        return len(messages)

    def snapshot(self) -> RxSnapshot:
        return RxSnapshot({}, {}, None, 1.0, LinkStats(decode_errors={"CrcError": 2}))

    def close(self) -> None:
        pass


def test_health_snapshot_to_dict_keeps_its_shape(robot_config: RobotConfig) -> None:
    loop = DriveLoop(robot_config, _QuietHardware(), clock=lambda: 1.0, realtime=False)
    data = loop.health().to_dict()
    assert list(data) == [
        "stamp_s",
        "state",
        "reason",
        "boards",
        "target",
        "commanded",
        "wheel_speeds",
        "link",
        "setpoints",
        "loop",
        "receiver_alive",
        "realtime",
    ]
    assert data["state"] == "DISABLED"
    assert [b["wheel"] for b in data["boards"]] == [w.value for w in Wheel]
    assert data["boards"][0]["status_age_s"] is None
    assert data["link"]["decode_errors"] == {"CrcError": 2}
    assert data["loop"]["lateness_p50_s"] is None  # NaN: no cycle ran yet
    assert list(data["wheel_speeds"]) == [w.value for w in Wheel]
    assert isinstance(data["realtime"], list)
    json.loads(dumps(data))


def test_truth_sample_as_dict_keeps_the_truth_log_line(robot_config: RobotConfig) -> None:
    robot = SimulatedRobot(robot_config)
    robot.step(10.0)
    data = robot.truth().as_dict()
    assert list(data) == ["t", "pose", "twist", "distance_m", "wheels"]
    assert data["t"] == 10.0
    assert data["pose"] == {"x": 0.0, "y": 0.0, "theta": 0.0}
    assert data["twist"] == {"vx": 0.0, "vy": 0.0, "wz": 0.0}
    assert list(data["wheels"]) == [w.value for w in Wheel]
    assert data["wheels"]["front_left"] == {
        "node_id": robot_config.wheels[Wheel.FRONT_LEFT].node_id,
        "state": "IDLE",
        "faults": [],
        "speed_radps": 0.0,
        "ground_speed_radps": 0.0,
        "target_radps": 0.0,
        "angle_rad": 0.0,
        "encoder_counts": 0,
        "ground_fraction": 1.0,
        "encoder_frozen": False,
        "down": False,
    }
