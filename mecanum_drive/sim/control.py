"""The simulator's control socket: inject faults into a running ``mecanum-drive sim``.

A scenario file fixes every fault before the simulation starts; a test that wants a board to go
silent *now* (while the daemon drives) sends it here instead.  AF_UNIX ``SOCK_SEQPACKET``, one
JSON object per packet, one reply per request (docs/sim.md, "Control socket"):

``{"op": "inject", "fault": "silence", "wheel": "rear_right", "duration_s": 3}``
    Apply a fault: the fields of a scenario event, with ``after_s`` (seconds from now,
    default 0) in place of ``at_s``.  Reply ``{"ok": true, "op": "inject", "injected":
    [{"wheel", "fault", "at_s"}]}`` (``at_s``: the simulation time it applies, from the start).
``{"op": "truth"}``
    The ground truth now, as one ``--truth-log`` line (``elapsed_s`` included).
``{"op": "faults"}``
    The fault log so far: ``[{"t_s", "event", "wheel", "what"}]``.
``{"op": "ping"}``
    ``{"ok": true, "op": "ping"}``.

A bad request changes nothing and gets ``{"ok": false, "error": {"code": ..., "message": ...,
"issues": [{"key": ..., "message": ...}]}}``; every problem of an event is listed, each with its
key, as in a scenario file.  Codes: ``bad_json``, ``too_large``, ``bad_request``.

:func:`parse_control_request` is pure; :class:`SimControlServer` is the thread that serves the
socket against a :class:`~mecanum_drive.sim.runner.SimRunner`; :func:`sim_request` is the client.
"""

from __future__ import annotations

import json
import logging
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from mecanum_drive.errors import ConfigIssue, MecanumDriveError
from mecanum_drive.ipc.packet_server import (
    BindProblem,
    Connection,
    PacketServer,
    PeerCredentials,
    SendResult,
    SocketBindError,
    bind_packet_socket,
)
from mecanum_drive.plain_data import dumps
from mecanum_drive.schema import parse
from mecanum_drive.sim.scenario import DelayedEventKeys, ScenarioEvent, parse_fault_event

log = logging.getLogger(__name__)

#: Largest request accepted, bytes; larger packets are refused with ``too_large``.
MAX_REQUEST_BYTES = 4096
#: Largest reply, bytes (a long fault log is cut to its newest entries to fit).
MAX_REPLY_BYTES = 65536
#: Clients served at once; more are accepted and closed at once.
MAX_CLIENTS = 8
#: Fault-log entries in a ``faults`` reply, newest last.
MAX_FAULT_LOG = 200

Op = Literal["inject", "truth", "faults", "ping"]
OPS: tuple[Op, ...] = ("inject", "truth", "faults", "ping")


@dataclass(frozen=True, slots=True)
class ControlRequest:
    """A validated request: the op and, for ``inject``, its events (delays from now)."""

    op: Op
    events: tuple[ScenarioEvent, ...] = ()


class ControlRequestError(MecanumDriveError):
    """A request that was refused; :meth:`reply` is the error reply."""

    def __init__(self, code: str, message: str, issues: list[tuple[str, str]] | None = None):
        super().__init__(message)
        self.code = code
        self.message = message
        self.issues = issues or []

    def reply(self) -> dict[str, Any]:
        return {
            "ok": False,
            "error": {
                "code": self.code,
                "message": self.message,
                "issues": [{"key": k, "message": m} for k, m in self.issues],
            },
        }


@dataclass(frozen=True, slots=True)
class _OpKeys:
    """The key every control request has; ``inject`` adds an event's keys."""

    op: Op


def parse_control_request(packet: bytes) -> ControlRequest:
    """Validate one packet (the keys by :mod:`mecanum_drive.schema`, as in a scenario file).

    :raises ControlRequestError: naming every bad key.
    """
    if len(packet) > MAX_REQUEST_BYTES:
        raise ControlRequestError(
            "too_large", f"request of {len(packet)} bytes, at most {MAX_REQUEST_BYTES}"
        )
    try:
        data = json.loads(packet)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ControlRequestError("bad_json", f"not a JSON object: {exc}") from None
    if not isinstance(data, Mapping):
        raise ControlRequestError(
            "bad_request", f"expected a JSON object, got {type(data).__name__}"
        )
    # Only inject takes more than the op: for it the event's keys are read below.
    head = parse(_OpKeys, data, strict=data.get("op") != "inject")
    _refuse(head.issues)
    assert head.value is not None  # no issue, so a value
    if head.value.op != "inject":
        return ControlRequest(head.value.op)
    events, issues = parse_fault_event(data, keys=DelayedEventKeys, shared=("op",))
    _refuse(issues)
    return ControlRequest("inject", events)


def _refuse(issues: Sequence[ConfigIssue]) -> None:
    """:raises ControlRequestError: the issues, each with its key (none: nothing to refuse)."""
    if issues:
        raise ControlRequestError(
            "bad_request",
            "; ".join(str(issue) for issue in issues),
            [(issue.path, issue.message) for issue in issues],
        )


class SimControlServer(PacketServer[Connection]):
    """Serves the control socket at ``path`` in a thread of its own, against ``runner``.

    ``runner`` is a :class:`~mecanum_drive.sim.runner.SimRunner` (its ``locked()`` gives the
    robot held still, brought up to now).  The socket is bound at construction, its file with
    mode 0600, and removed on :meth:`stop` (if it is still ours); a stale socket file (nobody
    listening) is replaced, a live one or a file that is no socket is an error.  The socket, the
    thread and the sends are :class:`~mecanum_drive.ipc.packet_server.PacketServer`'s; this
    class is the protocol.

    :raises MecanumDriveError: the socket cannot be created at ``path`` (named as ``--control``).
    """

    thread_name = "sim-control"
    connection_log_level = logging.DEBUG  # one connection per sim-inject: not worth a line

    def __init__(self, path: str, runner: Any) -> None:
        super().__init__(
            path, max_clients=MAX_CLIENTS, max_packet_bytes=MAX_REQUEST_BYTES, logger=log
        )
        self._runner = runner
        try:
            bound = bind_packet_socket(path, mode=0o600, backlog=MAX_CLIENTS)
        except SocketBindError as exc:
            raise MecanumDriveError(f"--control {path!r}: {_bind_reason(exc)}") from exc
        self.listen(bound)

    def __enter__(self) -> SimControlServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def new_connection(self, sock: socket.socket, peer: PeerCredentials) -> Connection:
        return Connection(sock=sock, fd=sock.fileno(), peer=peer, name=f"pid {peer.pid}")

    def refusal(self) -> bytes:
        return _encode_reply(ControlRequestError("busy", "too many control clients").reply())

    def handle_packet(self, conn: Connection, packet: bytes) -> None:
        if self.send(conn, _encode_reply(self.handle(packet))) is SendResult.DROPPED:
            log.warning("sim control: reply to %s dropped (its receive buffer is full)", conn.name)

    def handle(self, packet: bytes) -> dict[str, Any]:
        """One request to its reply (a bad one changes nothing)."""
        try:
            request = parse_control_request(packet)
        except ControlRequestError as exc:
            log.warning("sim control: refused request: %s", exc.message)
            return exc.reply()
        if request.op == "ping":
            return {"ok": True, "op": "ping"}
        with self._runner.locked() as robot:
            origin = robot.start_s
            if request.op == "truth":
                sample = robot.truth()
                record = sample.as_dict()
                record["elapsed_s"] = sample.time_s - origin
                return {"ok": True, "op": "truth", "truth": record}
            if request.op == "faults":
                entries = [
                    {
                        "t_s": r.time_s - origin,
                        "event": r.event,
                        "wheel": r.wheel.value,
                        "what": r.fault.describe(),
                    }
                    for r in robot.fault_log[-MAX_FAULT_LOG:]
                ]
                return {"ok": True, "op": "faults", "faults": entries}
            now = robot.now_s
            injected = []
            for event in request.events:
                if event.at_s == 0.0:
                    robot.inject(event.fault)
                else:
                    robot.schedule(event.fault, now + event.at_s)
                injected.append(
                    {
                        "wheel": event.fault.wheel.value,
                        "fault": event.fault.describe(),
                        "at_s": now + event.at_s - origin,
                    }
                )
        log.info(
            "sim control: injected %s",
            "; ".join(f"{i['wheel']}: {i['fault']} at t={i['at_s']:.3f} s" for i in injected),
        )
        return {"ok": True, "op": "inject", "injected": injected}


def sim_request(path: str, request: Mapping[str, Any], timeout_s: float = 5.0) -> dict[str, Any]:
    """Send one request to a simulator's control socket and return its reply (the client).

    :raises OSError: nobody listens at ``path`` or no reply came within ``timeout_s``.
    """
    with socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_CLOEXEC) as sock:
        sock.settimeout(timeout_s)
        sock.connect(path)
        sock.send(json.dumps(dict(request)).encode())
        reply: dict[str, Any] = json.loads(sock.recv(MAX_REPLY_BYTES))
        return reply


def _encode_reply(reply: Mapping[str, Any]) -> bytes:
    data = dumps(reply).encode()
    if len(data) > MAX_REPLY_BYTES:
        data = dumps(
            ControlRequestError("too_large", "the reply does not fit one packet").reply()
        ).encode()
    return data


def _bind_reason(exc: SocketBindError) -> str:
    if exc.problem is BindProblem.IN_USE:
        return "another simulator listens there"
    return exc.reason
