"""The socket API's schema: every malformed, oversized, unknown, wrong-typed, non-finite or
out-of-range request is refused with the field named; valid requests parse to their values."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_drive.api.protocol import (
    API_VERSION,
    MAX_MESSAGE_BYTES,
    MAX_REQUEST_BYTES,
    REQUEST_FIELDS,
    REQUEST_TYPES,
    AddPose,
    Command,
    DriveCommand,
    ErrorCode,
    GetHealth,
    Hello,
    ParseContext,
    PoseValue,
    RequestError,
    ResetOdometry,
    SetTwist,
    Subscribe,
    Topic,
    Unsubscribe,
    encode,
    event,
    parse_request,
    planar_covariance,
    reply_error,
    reply_ok,
)

CTX = ParseContext(max_rate_hz=20.0, topics=frozenset({Topic.ODOMETRY, Topic.HEALTH}))
SIM_CTX = ParseContext(max_rate_hz=20.0, topics=frozenset(Topic))


def _packet(obj: object) -> bytes:
    return json.dumps(obj).encode()


def _refused(packet: bytes, ctx: ParseContext = CTX) -> RequestError:
    with pytest.raises(RequestError) as info:
        parse_request(packet, ctx)
    return info.value


def test_protocol_parses_every_request_type() -> None:
    assert parse_request(_packet({"type": "hello", "id": 1, "api_version": 1}), CTX) == Hello(
        1, 1, None
    )
    assert parse_request(
        _packet({"type": "set_twist", "id": "a", "vx": 0.5, "vy": -1, "wz": 0.25}), CTX
    ) == SetTwist("a", 0.5, -1.0, 0.25)
    for name in ("arm", "disarm", "estop", "clear_faults"):
        assert parse_request(_packet({"type": name}), CTX) == DriveCommand(None, Command(name))
    assert parse_request(_packet({"type": "reset_odometry", "x": 1.0}), CTX) == ResetOdometry(
        None, 1.0, 0.0, 0.0
    )
    assert parse_request(_packet({"type": "get_health", "id": 7}), CTX) == GetHealth(7)
    assert parse_request(_packet({"type": "unsubscribe"}), CTX) == Unsubscribe(None)


def test_protocol_subscribe_defaults_to_odometry_and_health_at_the_ceiling() -> None:
    sub = parse_request(_packet({"type": "subscribe"}), CTX)
    assert sub == Subscribe(None, 20.0, (Topic.ODOMETRY, Topic.HEALTH))
    sub = parse_request(
        _packet({"type": "subscribe", "rate_hz": 5, "topics": ["health", "health"]}), CTX
    )
    assert sub == Subscribe(None, 5.0, (Topic.HEALTH,))


@pytest.mark.parametrize(
    ("packet", "code", "field"),
    [
        (b"{not json", ErrorCode.MALFORMED, None),
        (b"\xff\xfe", ErrorCode.MALFORMED, None),
        (b"[1, 2]", ErrorCode.MALFORMED, None),
        (b'{"type": "arm", "type": "estop"}', ErrorCode.MALFORMED, "type"),
        (b'{"type": "set_twist", "vx": NaN, "vy": 0, "wz": 0}', ErrorCode.NOT_FINITE, None),
        (b'{"type": "set_twist", "vx": Infinity, "vy": 0, "wz": 0}', ErrorCode.NOT_FINITE, None),
        (b'{"type": "set_twist", "vx": 1e999, "vy": 0, "wz": 0}', ErrorCode.NOT_FINITE, "vx"),
        (b'{"type": "set_twist", "vx": 0, "vy": -1e999, "wz": 0}', ErrorCode.NOT_FINITE, "vy"),
        (b'{"vx": 1}', ErrorCode.MISSING_FIELD, "type"),
        (b'{"type": 3}', ErrorCode.WRONG_TYPE, "type"),
        (b'{"type": "fly"}', ErrorCode.UNKNOWN_TYPE, "type"),
        (b'{"type": "arm", "force": true}', ErrorCode.UNKNOWN_FIELD, "force"),
        (b'{"type": "set_twist", "vx": 0, "vy": 0}', ErrorCode.MISSING_FIELD, "wz"),
        (b'{"type": "set_twist", "vx": "1", "vy": 0, "wz": 0}', ErrorCode.WRONG_TYPE, "vx"),
        (b'{"type": "set_twist", "vx": true, "vy": 0, "wz": 0}', ErrorCode.WRONG_TYPE, "vx"),
        (b'{"type": "set_twist", "vx": [1], "vy": 0, "wz": 0}', ErrorCode.WRONG_TYPE, "vx"),
        (b'{"type": "set_twist", "vx": 0, "vy": 0, "wz": null}', ErrorCode.MISSING_FIELD, "wz"),
        (b'{"type": "reset_odometry", "x": 1e7}', ErrorCode.OUT_OF_RANGE, "x"),
        (b'{"type": "arm", "id": 1.5}', ErrorCode.WRONG_TYPE, "id"),
        (b'{"type": "arm", "id": true}', ErrorCode.WRONG_TYPE, "id"),
        (b'{"type": "arm", "id": 18014398509481984}', ErrorCode.OUT_OF_RANGE, "id"),
        (b'{"type": "hello", "api_version": 2}', ErrorCode.UNSUPPORTED_VERSION, "api_version"),
        (b'{"type": "hello", "api_version": "1"}', ErrorCode.WRONG_TYPE, "api_version"),
        (b'{"type": "subscribe", "rate_hz": 0}', ErrorCode.OUT_OF_RANGE, "rate_hz"),
        (b'{"type": "subscribe", "rate_hz": 21}', ErrorCode.OUT_OF_RANGE, "rate_hz"),
        (b'{"type": "subscribe", "topics": "odometry"}', ErrorCode.WRONG_TYPE, "topics"),
        (b'{"type": "subscribe", "topics": []}', ErrorCode.OUT_OF_RANGE, "topics"),
        (b'{"type": "subscribe", "topics": ["odometry", 1]}', ErrorCode.WRONG_TYPE, "topics[1]"),
        (b'{"type": "subscribe", "topics": ["weather"]}', ErrorCode.INVALID_VALUE, "topics[0]"),
        (b'{"type": "subscribe", "topics": ["truth"]}', ErrorCode.UNAVAILABLE, "topics[0]"),
    ],
)
def test_protocol_refuses_bad_requests_naming_the_field(
    packet: bytes, code: ErrorCode, field: str | None
) -> None:
    exc = _refused(packet)
    assert exc.code is code
    assert exc.field == field
    reply = exc.to_reply()
    assert reply["ok"] is False
    assert reply["error"] == {"code": code.value, "field": field, "message": exc.message}


def test_protocol_refuses_an_oversized_packet() -> None:
    packet = _packet({"type": "arm", "id": "x" * 10, "pad": " " * MAX_REQUEST_BYTES})
    assert _refused(packet).code is ErrorCode.OVERSIZED


def test_protocol_error_reply_carries_a_valid_id() -> None:
    exc = _refused(b'{"type": "set_twist", "id": 42, "vx": "fast", "vy": 0, "wz": 0}')
    assert exc.to_reply()["id"] == 42


def test_protocol_truth_topic_only_where_offered() -> None:
    sub = parse_request(_packet({"type": "subscribe", "topics": ["truth"]}), SIM_CTX)
    assert isinstance(sub, Subscribe)
    assert sub.topics == (Topic.TRUTH,)


@given(st.binary(max_size=MAX_REQUEST_BYTES + 8))
def test_protocol_arbitrary_bytes_parse_or_raise_request_error(packet: bytes) -> None:
    code: ErrorCode | None = None
    try:
        parse_request(packet, CTX)
    except RequestError as exc:  # the only exception allowed out of the parser
        code = exc.code
    assert code is None or code in ErrorCode


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=8,
)


@given(
    st.sampled_from(["set_twist", "subscribe", "reset_odometry", "hello", "arm", "bogus"]),
    st.dictionaries(
        st.sampled_from(["vx", "vy", "wz", "x", "rate_hz", "topics", "id"]), _json_values
    ),
)
def test_protocol_accepted_numbers_are_always_finite(kind: str, fields: dict[str, object]) -> None:
    packet = json.dumps({"type": kind, **fields}).encode()  # allow_nan: NaN tokens too
    try:
        request = parse_request(packet, CTX)
    except RequestError:
        return
    for name in ("vx", "vy", "wz", "x", "y", "theta", "rate_hz"):
        value = getattr(request, name, 0.0)
        assert isinstance(value, float)
        assert math.isfinite(value)


def test_protocol_encode_is_strict_json_and_bounded() -> None:
    data = encode(reply_ok(1, {"value": math.nan, "nested": [math.inf, 1.0]}))
    assert json.loads(data) == {
        "type": "reply",
        "id": 1,
        "ok": True,
        "result": {"value": None, "nested": [None, 1.0]},
    }
    assert json.loads(encode(reply_error(None, ErrorCode.INTERNAL, "x")))["error"]["field"] is None
    assert json.loads(encode(event(Topic.HEALTH, 3, {"a": 1}))) == {
        "type": "event",
        "topic": "health",
        "seq": 3,
        "data": {"a": 1},
    }
    with pytest.raises(ValueError, match="exceeds"):
        encode({"blob": "x" * MAX_MESSAGE_BYTES})
    assert API_VERSION == 1


# -- one description per request: the schema layer ------------------------------------------------


def test_protocol_allowed_keys_follow_from_each_request_dataclass() -> None:
    assert REQUEST_FIELDS == {
        "hello": ("api_version", "client"),
        "set_twist": ("vx", "vy", "wz"),
        "arm": (),
        "disarm": (),
        "estop": (),
        "clear_faults": (),
        "reset_odometry": ("x", "y", "theta"),
        "add_pose": ("pose", "covariance", "age_s", "stamp_s"),
        "get_health": (),
        "subscribe": ("rate_hz", "topics"),
        "unsubscribe": (),
    }
    for name, (cls, implied) in REQUEST_TYPES.items():
        assert {f.name for f in dataclasses.fields(cls)} == {"id", *REQUEST_FIELDS[name], *implied}


@pytest.mark.parametrize(
    ("packet", "code", "field", "words"),
    [
        (
            b'{"type": "set_twist", "vx": 0, "vy": 0, "wzz": 0}',
            ErrorCode.UNKNOWN_FIELD,
            "wzz",
            "did you mean 'wz'?",
        ),
        (b'{"type": "arm", "force": true}', ErrorCode.UNKNOWN_FIELD, "force", "allowed: type, id"),
        (b'{"type": "subscibe"}', ErrorCode.UNKNOWN_TYPE, "type", "did you mean 'subscribe'?"),
        (b'{"type": null}', ErrorCode.MISSING_FIELD, "type", "missing"),  # null is absent
        (b'{"type": "set_twist", "vx": 0, "vy": 0}', ErrorCode.MISSING_FIELD, "wz", "a number"),
        (
            b'{"type": "subscribe", "topics": ["odometyr"]}',
            ErrorCode.INVALID_VALUE,
            "topics[0]",
            "did you mean 'odometry'?",
        ),
        (
            b'{"type": "subscribe", "topics": ["health", "truth"]}',
            ErrorCode.UNAVAILABLE,
            "topics[1]",
            "only with --simulate",
        ),
        (
            b'{"type": "hello", "client": "' + b"c" * 65 + b'"}',
            ErrorCode.OUT_OF_RANGE,
            "client",
            "at most 64",
        ),
        (
            b'{"type": "arm", "id": "' + b"i" * 65 + b'"}',
            ErrorCode.OUT_OF_RANGE,
            "id",
            "at most 64",
        ),
        (b'{"type": "reset_odometry", "theta": -1e4}', ErrorCode.OUT_OF_RANGE, "theta", "-1000"),
        (
            b'{"type": "set_twist", "vx": 0, "vy": 0, "wz": 1' + b"0" * 400 + b"}",
            ErrorCode.NOT_FINITE,
            "wz",
            "finite",
        ),
    ],
)
def test_protocol_messages_name_the_problem(
    packet: bytes, code: ErrorCode, field: str, words: str
) -> None:
    exc = _refused(packet)
    assert (exc.code, exc.field) == (code, field), exc.message
    assert words in exc.message


def test_protocol_long_unknown_key_is_cut_in_the_field() -> None:
    exc = _refused(_packet({"type": "arm", "k" * 200: 1}))
    assert exc.code is ErrorCode.UNKNOWN_FIELD
    assert exc.field == "k" * 40


def test_protocol_error_reply_carries_the_id_when_only_the_type_is_bad() -> None:
    assert _refused(_packet({"type": "fly", "id": "x"})).request_id == "x"
    assert _refused(_packet({"type": "fly", "id": 1.5})).request_id is None  # the id is bad too


def test_protocol_imports_only_the_standard_library_and_its_own_light_modules() -> None:
    code = (
        "import sys, mecanum_drive.api.protocol, mecanum_drive.api.client\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('numpy', 'can', 'yaml', 'filterpy', 'cantools', 'firmware_proto')))\n"
        "print(sorted(m for m in sys.modules if m.startswith('mecanum_drive')))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    heavy, ours = result.stdout.splitlines()
    assert heavy == "[]"
    assert ours == str(
        sorted(
            [
                "mecanum_drive",
                "mecanum_drive.api",
                "mecanum_drive.api.client",
                "mecanum_drive.api.protocol",
                "mecanum_drive.errors",
                "mecanum_drive.plain_data",
                "mecanum_drive.schema",
            ]
        )
    )


_COV9 = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 3e-4]


def test_protocol_add_pose_parses_both_covariance_layouts() -> None:
    pose = {"x": 1.0, "y": -2.0, "theta": 0.5}
    parsed = parse_request(
        _packet({"type": "add_pose", "id": 9, "pose": pose, "covariance": _COV9, "age_s": 0.1}),
        CTX,
    )
    assert parsed == AddPose(9, PoseValue(1.0, -2.0, 0.5), tuple(_COV9), 0.1, None)
    # nav_msgs' 6 x 6 (x, y, z, roll, pitch, yaw): rows and columns 0, 1, 5 are the planar ones.
    cov36 = [0.0] * 36
    for i, v in ((0, 1e-4), (7, 1e-4), (14, 1e6), (21, 1e6), (28, 1e6), (35, 3e-4)):
        cov36[i] = v
    parsed36 = parse_request(
        _packet({"type": "add_pose", "pose": pose, "covariance": cov36, "stamp_s": 12.5}), CTX
    )
    assert isinstance(parsed36, AddPose)
    assert parsed36.stamp_s == 12.5
    assert planar_covariance(parsed36.covariance) == planar_covariance(_COV9)


_ORIGIN = {"x": 0.0, "y": 0.0, "theta": 0.0}
_NOT_PD = [1e-4, 0, 0, 0, -1e-4, 0, 0, 0, 1e-4]
_NOT_SYMMETRIC = [1e-4, 1e-5, 0, 0, 1e-4, 0, 0, 0, 1e-4]


@pytest.mark.parametrize(
    ("fields", "code", "field"),
    [
        ({"covariance": _COV9}, ErrorCode.MISSING_FIELD, "pose"),
        ({"pose": {"x": 0, "y": 0}, "covariance": _COV9}, ErrorCode.MISSING_FIELD, "pose.theta"),
        ({"pose": _ORIGIN}, ErrorCode.MISSING_FIELD, "covariance"),
        ({"pose": _ORIGIN, "covariance": [1e-4] * 10}, ErrorCode.INVALID_VALUE, "covariance"),
        ({"pose": _ORIGIN, "covariance": _NOT_PD}, ErrorCode.INVALID_VALUE, "covariance"),
        ({"pose": _ORIGIN, "covariance": _NOT_SYMMETRIC}, ErrorCode.INVALID_VALUE, "covariance"),
        ({"pose": _ORIGIN, "covariance": _COV9, "age_s": -1.0}, ErrorCode.OUT_OF_RANGE, "age_s"),
        (
            {"pose": _ORIGIN, "covariance": _COV9, "age_s": 0.1, "stamp_s": 5.0},
            ErrorCode.INVALID_VALUE,
            "stamp_s",
        ),
    ],
)
def test_protocol_add_pose_errors_name_the_field(
    fields: dict[str, object], code: ErrorCode, field: str
) -> None:
    with pytest.raises(RequestError) as info:
        parse_request(_packet({"type": "add_pose", "id": "p1", **fields}), CTX)
    reply = info.value.to_reply()
    assert reply["id"] == "p1"
    assert reply["error"]["code"] == code.value
    assert reply["error"]["field"] == field
