"""The socket API's message schema, version 1: parse and validate requests, build replies and
events (docs/api.md is the reference).

One JSON object per SOCK_SEQPACKET packet, UTF-8.  A request is at most
:data:`MAX_REQUEST_BYTES`; a reply or an event at most :data:`MAX_MESSAGE_BYTES`.  Validation is
strict and happens here, once, at the edge: malformed JSON, a JSON ``NaN``/``Infinity`` token, a
duplicate or unknown key, a wrong type (``true`` is not a number), a non-finite or out-of-range
number all raise :class:`RequestError`, whose :meth:`RequestError.to_reply` names the field.

Pure and light: standard library only (plus :mod:`mecanum_drive.errors` and the serializer,
:mod:`mecanum_drive.plain_data`), so the client (:mod:`mecanum_drive.api.client`) and the jog
tool can share the schema without importing numpy, python-can or the control core.
"""

from __future__ import annotations

import enum
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeAlias

from mecanum_drive.errors import MecanumDriveError
from mecanum_drive.plain_data import dumps

#: The API version a server speaks; ``hello`` reports it, a client may insist on it.
API_VERSION = 1
#: Largest request packet the server accepts, bytes.
MAX_REQUEST_BYTES = 4096
#: Largest reply or event packet the server sends, bytes (a client's receive buffer size).
MAX_MESSAGE_BYTES = 65536
#: Sanity range of a pose coordinate in ``reset_odometry``, m, and of its heading, rad.
MAX_POSE_COORD_M = 1e6
MAX_POSE_THETA_RAD = 1e3
#: Longest string id, and the largest magnitude of an integer id (exact in a double).
MAX_ID_CHARS = 64
MAX_ID_INT = 2**53
MAX_TOPICS = 8

RequestId: TypeAlias = int | str | None


class ErrorCode(enum.StrEnum):
    """The ``error.code`` of a failed request (docs/api.md, "Errors")."""

    MALFORMED = "malformed"  # not UTF-8 JSON, not an object, duplicate key
    OVERSIZED = "oversized"  # packet longer than MAX_REQUEST_BYTES
    UNKNOWN_TYPE = "unknown_type"
    MISSING_FIELD = "missing_field"
    UNKNOWN_FIELD = "unknown_field"
    WRONG_TYPE = "wrong_type"
    NOT_FINITE = "not_finite"  # NaN, Infinity (as a token or by overflow)
    OUT_OF_RANGE = "out_of_range"  # includes setpoints the control loop refuses
    INVALID_VALUE = "invalid_value"  # e.g. an unknown topic name
    UNSUPPORTED_VERSION = "unsupported_version"
    UNAVAILABLE = "unavailable"  # e.g. the truth topic when not simulating
    TOO_MANY_CLIENTS = "too_many_clients"
    INTERNAL = "internal"
    # Client-side only (never sent by a server): see mecanum_drive.api.client.
    TIMEOUT = "timeout"
    CONNECTION = "connection"


class RequestError(MecanumDriveError, ValueError):
    """A request the server refuses: its code, the field at fault (None: the whole packet)."""

    def __init__(
        self, code: ErrorCode, message: str, field: str | None = None, request_id: RequestId = None
    ) -> None:
        self.code = code
        self.field = field
        self.message = message
        self.request_id = request_id
        where = f" ({field})" if field else ""
        super().__init__(f"{code.value}{where}: {message}")

    def to_reply(self) -> dict[str, Any]:
        """The error reply for this request."""
        return reply_error(self.request_id, self.code, self.message, self.field)


class Topic(enum.StrEnum):
    """What a subscription streams."""

    ODOMETRY = "odometry"
    HEALTH = "health"
    TRUTH = "truth"  # the simulator's ground truth; only with --simulate


class Command(enum.StrEnum):
    """The drive requests without parameters (the drive state machine's requests)."""

    ARM = "arm"
    DISARM = "disarm"
    ESTOP = "estop"
    CLEAR_FAULTS = "clear_faults"


_COMMANDS = frozenset(c.value for c in Command)


# -- requests ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Hello:
    """``hello``: the server's API version and capabilities."""

    id: RequestId
    api_version: int | None
    client: str | None


@dataclass(frozen=True, slots=True)
class SetTwist:
    """``set_twist``: a body-twist setpoint, m/s, m/s, rad/s (REP-103 ``base_link``)."""

    id: RequestId
    vx: float
    vy: float
    wz: float


@dataclass(frozen=True, slots=True)
class DriveCommand:
    """``arm``, ``disarm``, ``estop``, ``clear_faults``."""

    id: RequestId
    command: Command


@dataclass(frozen=True, slots=True)
class ResetOdometry:
    """``reset_odometry``: re-anchor the odometry pose, m, m, rad."""

    id: RequestId
    x: float
    y: float
    theta: float


@dataclass(frozen=True, slots=True)
class GetHealth:
    """``get_health``: the health snapshot."""

    id: RequestId


@dataclass(frozen=True, slots=True)
class Subscribe:
    """``subscribe``: stream ``topics`` at ``rate_hz`` (replaces an earlier subscription)."""

    id: RequestId
    rate_hz: float
    topics: tuple[Topic, ...]


@dataclass(frozen=True, slots=True)
class Unsubscribe:
    """``unsubscribe``: stop streaming."""

    id: RequestId


ParsedRequest: TypeAlias = (
    Hello | SetTwist | DriveCommand | ResetOdometry | GetHealth | Subscribe | Unsubscribe
)

#: Request type -> the keys it allows besides ``type`` and ``id``.
REQUEST_FIELDS: Mapping[str, tuple[str, ...]] = {
    "hello": ("api_version", "client"),
    "set_twist": ("vx", "vy", "wz"),
    "arm": (),
    "disarm": (),
    "estop": (),
    "clear_faults": (),
    "reset_odometry": ("x", "y", "theta"),
    "get_health": (),
    "subscribe": ("rate_hz", "topics"),
    "unsubscribe": (),
}


@dataclass(frozen=True, slots=True)
class ParseContext:
    """What validation depends on in this server.

    :param max_rate_hz: the highest subscription rate (``daemon.telemetry_hz``), Hz.
    :param topics: the topics this server offers (``truth`` only when simulating).
    """

    max_rate_hz: float
    topics: frozenset[Topic]


class _NonFiniteTokenError(ValueError):
    def __init__(self, token: str) -> None:
        super().__init__(token)
        self.token = token


class _DuplicateKeyError(ValueError):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _refuse_constant(token: str) -> Any:
    raise _NonFiniteTokenError(token)


def _unique_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    obj: dict[str, Any] = {}
    for key, value in pairs:
        if key in obj:
            raise _DuplicateKeyError(key)
        obj[key] = value
    return obj


_DECODER = json.JSONDecoder(parse_constant=_refuse_constant, object_pairs_hook=_unique_object)


def decode_object(packet: bytes, *, max_bytes: int) -> dict[str, Any]:
    """One packet as a JSON object: strict (no NaN/Infinity tokens, no duplicate keys).

    :raises RequestError: oversized, not UTF-8, not JSON, not an object.
    """
    if len(packet) > max_bytes:
        raise RequestError(
            ErrorCode.OVERSIZED,
            f"packet longer than {max_bytes} bytes (got at least {len(packet)})",
        )
    try:
        text = packet.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RequestError(
            ErrorCode.MALFORMED, f"not UTF-8: {exc.reason} at byte {exc.start}"
        ) from None
    try:
        obj = _DECODER.decode(text)
    except _NonFiniteTokenError as exc:
        raise RequestError(
            ErrorCode.NOT_FINITE, f"JSON token {exc.token} is not allowed; send finite numbers"
        ) from None
    except _DuplicateKeyError as exc:
        raise RequestError(ErrorCode.MALFORMED, f"duplicate key {exc.key!r}", exc.key) from None
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, int digit limit, nesting
        raise RequestError(ErrorCode.MALFORMED, f"not valid JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise RequestError(ErrorCode.MALFORMED, f"expected a JSON object, got {_json_type(obj)}")
    return obj


def parse_request(packet: bytes, ctx: ParseContext) -> ParsedRequest:
    """Validate one request packet.

    :raises RequestError: naming the field at fault; ``request_id`` is set when the id itself
        was valid, so the error reply can carry it.
    """
    obj = decode_object(packet, max_bytes=MAX_REQUEST_BYTES)
    request_id = _parse_id(obj)
    try:
        return _parse_body(obj, request_id, ctx)
    except RequestError as exc:
        exc.request_id = request_id
        raise


def _parse_id(obj: Mapping[str, Any]) -> RequestId:
    if "id" not in obj:
        return None
    value = obj["id"]
    if value is None:
        return None
    if isinstance(value, str):
        if len(value) > MAX_ID_CHARS:
            raise RequestError(
                ErrorCode.OUT_OF_RANGE, f"expected at most {MAX_ID_CHARS} characters", "id"
            )
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        if abs(value) > MAX_ID_INT:
            raise RequestError(ErrorCode.OUT_OF_RANGE, f"expected |id| <= 2^53, got {value}", "id")
        return value
    raise RequestError(
        ErrorCode.WRONG_TYPE,
        f"expected an integer, a string or null, got {_json_type(value)}",
        "id",
    )


def _parse_body(obj: Mapping[str, Any], request_id: RequestId, ctx: ParseContext) -> ParsedRequest:
    if "type" not in obj:
        raise RequestError(ErrorCode.MISSING_FIELD, "every request needs a type", "type")
    kind = obj["type"]
    if not isinstance(kind, str):
        raise RequestError(
            ErrorCode.WRONG_TYPE, f"expected a string, got {_json_type(kind)}", "type"
        )
    allowed = REQUEST_FIELDS.get(kind)
    if allowed is None:
        raise RequestError(
            ErrorCode.UNKNOWN_TYPE,
            f"unknown request type {kind[:40]!r}; expected one of {', '.join(REQUEST_FIELDS)}",
            "type",
        )
    for key in obj:
        if key not in allowed and key not in ("type", "id"):
            extra = f"; {kind} takes {', '.join(allowed)}" if allowed else f"; {kind} takes none"
            raise RequestError(ErrorCode.UNKNOWN_FIELD, f"unknown field{extra}", key[:40])
    if kind == "set_twist":
        return SetTwist(
            request_id,
            _number(obj, "vx", required=True),
            _number(obj, "vy", required=True),
            _number(obj, "wz", required=True),
        )
    if kind in _COMMANDS:
        return DriveCommand(request_id, Command(kind))
    if kind == "reset_odometry":
        lim_m, lim_rad = MAX_POSE_COORD_M, MAX_POSE_THETA_RAD
        return ResetOdometry(
            request_id,
            _number(obj, "x", lo=-lim_m, hi=lim_m),
            _number(obj, "y", lo=-lim_m, hi=lim_m),
            _number(obj, "theta", lo=-lim_rad, hi=lim_rad),
        )
    if kind == "get_health":
        return GetHealth(request_id)
    if kind == "subscribe":
        return _parse_subscribe(obj, request_id, ctx)
    if kind == "unsubscribe":
        return Unsubscribe(request_id)
    assert kind == "hello"
    return _parse_hello(obj, request_id)


def _parse_hello(obj: Mapping[str, Any], request_id: RequestId) -> Hello:
    version: int | None = None
    if obj.get("api_version") is not None:
        raw = obj["api_version"]
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise RequestError(
                ErrorCode.WRONG_TYPE, f"expected an integer, got {_json_type(raw)}", "api_version"
            )
        if raw != API_VERSION:
            raise RequestError(
                ErrorCode.UNSUPPORTED_VERSION,
                f"this server speaks API version {API_VERSION}, not {raw}",
                "api_version",
            )
        version = raw
    client: str | None = None
    if obj.get("client") is not None:
        raw = obj["client"]
        if not isinstance(raw, str):
            raise RequestError(
                ErrorCode.WRONG_TYPE, f"expected a string, got {_json_type(raw)}", "client"
            )
        if len(raw) > MAX_ID_CHARS:
            raise RequestError(
                ErrorCode.OUT_OF_RANGE, f"expected at most {MAX_ID_CHARS} characters", "client"
            )
        client = raw
    return Hello(request_id, version, client)


def _parse_subscribe(obj: Mapping[str, Any], request_id: RequestId, ctx: ParseContext) -> Subscribe:
    rate = ctx.max_rate_hz
    if obj.get("rate_hz") is not None:
        rate = _number(obj, "rate_hz")
        if not 0.0 < rate <= ctx.max_rate_hz:
            raise RequestError(
                ErrorCode.OUT_OF_RANGE,
                f"got {rate:g}, expected 0 < rate_hz <= {ctx.max_rate_hz:g} (daemon.telemetry_hz)",
                "rate_hz",
            )
    topics: tuple[Topic, ...] = (Topic.ODOMETRY, Topic.HEALTH)
    if obj.get("topics") is not None:
        raw = obj["topics"]
        if not isinstance(raw, list):
            raise RequestError(
                ErrorCode.WRONG_TYPE, f"expected a list of strings, got {_json_type(raw)}", "topics"
            )
        if not 1 <= len(raw) <= MAX_TOPICS:
            raise RequestError(
                ErrorCode.OUT_OF_RANGE,
                f"expected 1 to {MAX_TOPICS} topics, got {len(raw)}",
                "topics",
            )
        chosen: list[Topic] = []
        for i, name in enumerate(raw):
            where = f"topics[{i}]"
            if not isinstance(name, str):
                raise RequestError(
                    ErrorCode.WRONG_TYPE, f"expected a string, got {_json_type(name)}", where
                )
            try:
                topic = Topic(name)
            except ValueError:
                names = ", ".join(t.value for t in Topic)
                raise RequestError(
                    ErrorCode.INVALID_VALUE, f"unknown topic {name[:40]!r}; expected {names}", where
                ) from None
            if topic not in ctx.topics:
                raise RequestError(
                    ErrorCode.UNAVAILABLE,
                    f"topic {topic.value!r} is not offered by this server"
                    + (" (only with --simulate)" if topic is Topic.TRUTH else ""),
                    where,
                )
            if topic not in chosen:
                chosen.append(topic)
        topics = tuple(chosen)
    return Subscribe(request_id, rate, topics)


def _number(
    obj: Mapping[str, Any],
    name: str,
    *,
    required: bool = False,
    lo: float | None = None,
    hi: float | None = None,
) -> float:
    if name not in obj or obj[name] is None:
        if required:
            raise RequestError(ErrorCode.MISSING_FIELD, "required number", name)
        return 0.0
    raw = obj[name]
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise RequestError(ErrorCode.WRONG_TYPE, f"expected a number, got {_json_type(raw)}", name)
    try:
        value = float(raw)
    except OverflowError:  # a huge JSON integer
        value = math.inf if raw > 0 else -math.inf
    if not math.isfinite(value):
        raise RequestError(ErrorCode.NOT_FINITE, f"expected a finite number, got {value!r}", name)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise RequestError(
            ErrorCode.OUT_OF_RANGE, f"got {value:g}, expected {lo:g} <= {name} <= {hi:g}", name
        )
    return value


def _json_type(value: object) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__


# -- replies and events --------------------------------------------------------------------------


def reply_ok(request_id: RequestId, result: Mapping[str, Any]) -> dict[str, Any]:
    """A successful reply."""
    return {"type": "reply", "id": request_id, "ok": True, "result": dict(result)}


def reply_error(
    request_id: RequestId, code: ErrorCode, message: str, field: str | None = None
) -> dict[str, Any]:
    """A failed reply: ``error`` names the code, the field at fault (or null) and why."""
    return {
        "type": "reply",
        "id": request_id,
        "ok": False,
        "error": {"code": code.value, "field": field, "message": message},
    }


def event(topic: Topic, seq: int, data: Mapping[str, Any]) -> dict[str, Any]:
    """A subscription event; ``seq`` counts this client's events of all topics (gaps: drops)."""
    return {"type": "event", "topic": topic.value, "seq": seq, "data": dict(data)}


#: The tail of an :func:`event`'s encoding with empty ``data`` (``data`` is its last key).
_EMPTY_DATA_TAIL = b'"data":{}}'


def encode_event(topic: Topic, seq: int, data: bytes) -> bytes:
    """:func:`encode` of :func:`event`, around ``data``, the payload already encoded: a topic's
    payload is encoded once per tick, whatever the number of its subscribers.

    :raises ValueError: longer than :data:`MAX_MESSAGE_BYTES`.
    """
    envelope = encode(event(topic, seq, {}))
    packet = envelope[: -len(_EMPTY_DATA_TAIL)] + b'"data":' + data + b"}"
    if len(packet) > MAX_MESSAGE_BYTES:
        raise ValueError(f"message of {len(packet)} bytes exceeds {MAX_MESSAGE_BYTES}")
    return packet


def encode(message: Mapping[str, Any]) -> bytes:
    """One message as a packet: :func:`~mecanum_drive.plain_data.dumps`, compact strict JSON
    (non-finite floats as null, dataclasses and enums as plain data).

    :raises ValueError: longer than :data:`MAX_MESSAGE_BYTES` (a server bug, not user input).
    """
    data = dumps(message).encode("utf-8")
    if len(data) > MAX_MESSAGE_BYTES:
        raise ValueError(f"message of {len(data)} bytes exceeds {MAX_MESSAGE_BYTES}")
    return data
