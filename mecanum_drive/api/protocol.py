"""The socket API's message schema, version 1: parse and validate requests, build replies and
events (docs/api.md is the reference).

One JSON object per SOCK_SEQPACKET packet, UTF-8.  A request is at most
:data:`MAX_REQUEST_BYTES`; a reply or an event at most :data:`MAX_MESSAGE_BYTES`.  Validation is
strict and happens here, once, at the edge: malformed JSON, a JSON ``NaN``/``Infinity`` token, a
duplicate or unknown key, a wrong type (``true`` is not a number), a non-finite or out-of-range
number all raise :class:`RequestError`, whose :meth:`RequestError.to_reply` names the field.

Pure and light: standard library only (plus :mod:`mecanum_drive.errors`, the validation layer
:mod:`mecanum_drive.schema` and the serializer :mod:`mecanum_drive.plain_data`, standard library
only too), so the client (:mod:`mecanum_drive.api.client`) and the jog tool can share the schema
without importing numpy, python-can or the control core.
"""

from __future__ import annotations

import dataclasses
import enum
import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

from mecanum_drive.errors import ConfigIssue, IssueKind, MecanumDriveError
from mecanum_drive.plain_data import dumps
from mecanum_drive.schema import Problem, Rules, parse, spec

#: The API version a server speaks; ``hello`` reports it, a client may insist on it.
API_VERSION = 1
#: Largest request packet the server accepts, bytes.
MAX_REQUEST_BYTES = 4096
#: Largest reply or event packet the server sends, bytes (a client's receive buffer size).
MAX_MESSAGE_BYTES = 65536
#: Sanity range of a pose coordinate in ``reset_odometry``, m, and of its heading, rad.
MAX_POSE_COORD_M = 1e6
MAX_POSE_THETA_RAD = 1e3
#: Largest ``age_s`` of an ``add_pose``, s (the filter's history is shorter anyway).
MAX_POSE_AGE_S = 60.0
#: Largest variance in an ``add_pose`` covariance, m^2 or rad^2.
MAX_POSE_VARIANCE = 1e6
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
    BUSY = "busy"  # set_twist while another client owns the drive (docs/api.md, "Arbitration")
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


# -- requests ------------------------------------------------------------------------------------
#
# Each request type is described once, by its dataclass: the fields (besides ``id``) are the
# keys it takes, their types and spec() metadata the validation, and the schema layer's issue
# kinds the error codes (_CODES).  parse_request reports the first problem found.


def _speaks_our_version(version: int, _ctx: object) -> Problem | None:
    if version == API_VERSION:
        return None
    return Problem(
        f"this server speaks API version {API_VERSION}, not {version}", IssueKind.UNSUPPORTED
    )


def _telemetry_rate(ctx: ParseContext) -> float:
    return ctx.max_rate_hz


def _within_telemetry_rate(rate_hz: float, ctx: ParseContext) -> Problem | None:
    if rate_hz <= ctx.max_rate_hz:
        return None
    return Problem(
        f"got {rate_hz:g}, expected 0 < rate_hz <= {ctx.max_rate_hz:g} (daemon.telemetry_hz)",
        IssueKind.OUT_OF_RANGE,
    )


def _offered(topic: Topic, ctx: ParseContext) -> Problem | None:
    if topic in ctx.topics:
        return None
    only = " (only with --simulate)" if topic is Topic.TRUTH else ""
    return Problem(
        f"topic {topic.value!r} is not offered by this server{only}", IssueKind.UNAVAILABLE
    )


@dataclass(frozen=True, slots=True)
class Hello:
    """``hello``: the server's API version and capabilities."""

    id: RequestId
    #: Refused unless it is this server's API_VERSION.
    api_version: int | None = spec(None, check=_speaks_our_version)
    #: For the log.
    client: str | None = spec(None, max_chars=MAX_ID_CHARS, blank_ok=True)


@dataclass(frozen=True, slots=True)
class SetTwist:
    """``set_twist``: a body-twist setpoint, m/s, m/s, rad/s (REP-103 ``base_link``)."""

    id: RequestId
    vx: float
    vy: float
    wz: float


@dataclass(frozen=True, slots=True)
class DriveCommand:
    """``arm``, ``disarm``, ``estop``, ``clear_faults`` (the request's type is the command)."""

    id: RequestId
    command: Command


@dataclass(frozen=True, slots=True)
class ResetOdometry:
    """``reset_odometry``: re-anchor the odometry pose, m, m, rad."""

    id: RequestId
    x: float = spec(0.0, ge=-MAX_POSE_COORD_M, le=MAX_POSE_COORD_M)
    y: float = spec(0.0, ge=-MAX_POSE_COORD_M, le=MAX_POSE_COORD_M)
    theta: float = spec(0.0, ge=-MAX_POSE_THETA_RAD, le=MAX_POSE_THETA_RAD)


def _pose_covariance(values: tuple[float, ...], _ctx: object) -> Problem | None:
    """9 floats (3 x 3 over x, y, theta) or 36 (nav_msgs' 6 x 6), symmetric positive definite."""
    if len(values) not in (9, 36):
        return Problem(
            f"got {len(values)} numbers, expected 9 (3 x 3 over x, y, theta) or 36 "
            "(6 x 6 over x, y, z, roll, pitch, yaw, row-major)"
        )
    cov = planar_covariance(values)
    (a, b, c), (b2, d, e), (c2, e2, f) = cov
    scale = max(abs(v) for row in cov for v in row)
    if scale > MAX_POSE_VARIANCE:
        return Problem(
            f"got a variance or covariance of {scale:g}, expected at most {MAX_POSE_VARIANCE:g}",
            IssueKind.OUT_OF_RANGE,
        )
    if max(abs(b - b2), abs(c - c2), abs(e - e2)) > 1e-9 * scale:
        return Problem("got a matrix that is not symmetric, expected a covariance")
    # Sylvester's criterion: all leading principal minors positive.
    minor2 = a * d - b * b
    det = a * (d * f - e * e) - b * (b * f - c * e) + c * (b * e - c * d)
    if not (a > 0.0 and minor2 > 0.0 and det > 0.0):
        return Problem("got a matrix that is not positive definite, expected a covariance")
    return None


def planar_covariance(values: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
    """The 3 x 3 covariance over (x, y, theta) of 9 floats, or of nav_msgs' 36 (row-major over
    x, y, z, roll, pitch, yaw: rows and columns 0, 1, 5)."""
    if len(values) == 9:
        idx, width = (0, 1, 2), 3
    else:
        idx, width = (0, 1, 5), 6
    return tuple(
        (values[width * i + idx[0]], values[width * i + idx[1]], values[width * i + idx[2]])
        for i in idx
    )


@dataclass(frozen=True, slots=True)
class PoseValue:
    """A planar pose of ``child_frame_id`` in the odometry's ``frame_id``, m, m, rad."""

    x: float = spec(ge=-MAX_POSE_COORD_M, le=MAX_POSE_COORD_M)
    y: float = spec(ge=-MAX_POSE_COORD_M, le=MAX_POSE_COORD_M)
    theta: float = spec(ge=-MAX_POSE_THETA_RAD, le=MAX_POSE_THETA_RAD)


@dataclass(frozen=True, slots=True)
class AddPose:
    """``add_pose``: an absolute pose measurement (a camera tag, a lidar matcher, motion
    capture), fused by the odometry at the time it was taken (docs/odometry.md, P1-P4).

    The time is ``age_s`` (how long before the daemon read the request the pose was taken) or
    ``stamp_s`` (the daemon's monotonic clock, the odometry topic's ``stamp_s``); neither: now.
    """

    id: RequestId
    pose: PoseValue
    covariance: tuple[float, ...] = spec(min_items=9, max_items=36, check=_pose_covariance)
    age_s: float | None = spec(None, ge=0.0, le=MAX_POSE_AGE_S)
    stamp_s: float | None = spec(None, ge=0.0)


REQUEST_RULES = Rules()


@REQUEST_RULES.on(AddPose)
def _one_time_base(age_s: float | None, stamp_s: float | None) -> Iterator[ConfigIssue]:
    if age_s is not None and stamp_s is not None:
        yield ConfigIssue(
            "stamp_s",
            f"got both age_s ({age_s:g}) and stamp_s ({stamp_s:g}), expected one of them",
            IssueKind.CONFLICT,
        )


@dataclass(frozen=True, slots=True)
class GetHealth:
    """``get_health``: the health snapshot."""

    id: RequestId


@dataclass(frozen=True, slots=True)
class Subscribe:
    """``subscribe``: stream ``topics`` at ``rate_hz`` (replaces an earlier subscription)."""

    id: RequestId
    #: Default and ceiling: the server's ``daemon.telemetry_hz``.
    rate_hz: float = spec(gt=0.0, check=_within_telemetry_rate, default_from=_telemetry_rate)
    #: Repeats are dropped (the first stays); only the topics this server offers.
    topics: tuple[Topic, ...] = spec(
        (Topic.ODOMETRY, Topic.HEALTH),
        min_items=1,
        max_items=MAX_TOPICS,
        distinct=True,
        each=_offered,
    )


@dataclass(frozen=True, slots=True)
class Unsubscribe:
    """``unsubscribe``: stop streaming."""

    id: RequestId


ParsedRequest: TypeAlias = (
    Hello | SetTwist | DriveCommand | ResetOdometry | AddPose | GetHealth | Subscribe | Unsubscribe
)

#: Request type -> its dataclass and the fields its type gives (not keys of the packet).
REQUEST_TYPES: Mapping[str, tuple[type[ParsedRequest], Mapping[str, Any]]] = {
    "hello": (Hello, {}),
    "set_twist": (SetTwist, {}),
    **{command.value: (DriveCommand, {"command": command}) for command in Command},
    "reset_odometry": (ResetOdometry, {}),
    "add_pose": (AddPose, {}),
    "get_health": (GetHealth, {}),
    "subscribe": (Subscribe, {}),
    "unsubscribe": (Unsubscribe, {}),
}

#: Request type -> the keys it allows besides ``type`` and ``id`` (from its dataclass).
REQUEST_FIELDS: Mapping[str, tuple[str, ...]] = {
    name: tuple(f.name for f in dataclasses.fields(cls) if f.name != "id" and f.name not in given)
    for name, (cls, given) in REQUEST_TYPES.items()
}


@dataclass(frozen=True, slots=True, kw_only=True)
class _Envelope:
    """The keys every request has: its ``type`` (which dataclass reads the rest) and ``id``."""

    #: Read first: an error reply carries it when it is valid.  (A valid id parses to itself.)
    id: int | str | None = spec(  # RequestId
        None, ge=-MAX_ID_INT, le=MAX_ID_INT, max_chars=MAX_ID_CHARS, blank_ok=True
    )
    type: str = spec(choices=REQUEST_TYPES)


@dataclass(frozen=True, slots=True)
class ParseContext:
    """What validation depends on in this server.

    :param max_rate_hz: the highest subscription rate (``daemon.telemetry_hz``), Hz.
    :param topics: the topics this server offers (``truth`` only when simulating).
    """

    max_rate_hz: float
    topics: frozenset[Topic]


#: The error code of each kind of problem (an unknown ``type`` is ``unknown_type``).
_CODES: Mapping[IssueKind, ErrorCode] = {
    IssueKind.UNKNOWN_KEY: ErrorCode.UNKNOWN_FIELD,
    IssueKind.MISSING: ErrorCode.MISSING_FIELD,
    IssueKind.WRONG_TYPE: ErrorCode.WRONG_TYPE,
    IssueKind.NOT_FINITE: ErrorCode.NOT_FINITE,
    IssueKind.OUT_OF_RANGE: ErrorCode.OUT_OF_RANGE,
    IssueKind.INVALID_VALUE: ErrorCode.INVALID_VALUE,
    IssueKind.UNSUPPORTED: ErrorCode.UNSUPPORTED_VERSION,
    IssueKind.UNAVAILABLE: ErrorCode.UNAVAILABLE,
    IssueKind.CONFLICT: ErrorCode.INVALID_VALUE,
}
#: Longest field name echoed in an error (an unknown key may be as long as the packet).
_MAX_FIELD_CHARS = 40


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

    :raises RequestError: for the first problem found, naming the field at fault;
        ``request_id`` is set when the id itself was valid, so the error reply can carry it.
    """
    obj = decode_object(packet, max_bytes=MAX_REQUEST_BYTES)
    envelope = parse(_Envelope, obj, strict=False, absent_if_null=True)
    if envelope.value is None:
        id_failed = any(issue.path == "id" for issue in envelope.issues)
        raise _refusal(envelope.issues, None if id_failed else obj.get("id"))
    request_id = envelope.value.id
    cls, given = REQUEST_TYPES[envelope.value.type]
    body = parse(
        cls,
        obj,
        context=ctx,
        given={"id": request_id, **given},
        shared=("type", "id"),
        absent_if_null=True,
        rules=REQUEST_RULES,
    )
    if body.value is None:
        raise _refusal(body.issues, request_id)
    return body.value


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
    return type(value).__name__


def _refusal(issues: Sequence[ConfigIssue], request_id: RequestId) -> RequestError:
    """The error for the first of ``issues``."""
    issue = issues[0]
    code = _CODES[issue.kind]
    if issue.path == "type" and issue.kind is IssueKind.INVALID_VALUE:
        code = ErrorCode.UNKNOWN_TYPE
    return RequestError(code, issue.message, issue.path[:_MAX_FIELD_CHARS], request_id)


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
