"""The reply and event side of the API's schema: the envelopes and their encoding (docs/api.md,
"Replies" and "Events")."""

from __future__ import annotations

import json
import math

import pytest

from mecanum_drive.api.protocol import (
    MAX_MESSAGE_BYTES,
    ErrorCode,
    Topic,
    encode,
    encode_event,
    event,
    reply_error,
    reply_ok,
)
from mecanum_drive.core.se2 import Pose2D


def test_encode_event_is_encode_of_event_around_the_encoded_payload() -> None:
    data = {"pose": Pose2D(1.0, -2.0, math.nan), "name": 'quo"ted'}
    expected = encode(event(Topic.ODOMETRY, 41, data))
    assert encode_event(Topic.ODOMETRY, 41, encode(data)) == expected
    assert json.loads(expected) == {
        "type": "event",
        "topic": "odometry",
        "seq": 41,
        "data": {"pose": {"x": 1.0, "y": -2.0, "theta": None}, "name": 'quo"ted'},
    }


def test_encode_event_refuses_an_oversized_event() -> None:
    payload = encode({"blob": "x" * (MAX_MESSAGE_BYTES - 20)})  # fits alone, not in an event
    with pytest.raises(ValueError, match="exceeds"):
        encode_event(Topic.HEALTH, 1, payload)


def test_encode_writes_enums_and_dataclasses_as_plain_data() -> None:
    message = reply_ok(3, {"topic": Topic.TRUTH, "pose": Pose2D(0.0, 0.0, math.inf)})
    assert encode(message) == (
        b'{"type":"reply","id":3,"ok":true,'
        b'"result":{"topic":"truth","pose":{"x":0.0,"y":0.0,"theta":null}}}'
    )
    refused = json.loads(encode(reply_error("a", ErrorCode.OUT_OF_RANGE, "why", "vx")))
    assert refused["error"] == {"code": "out_of_range", "field": "vx", "message": "why"}
