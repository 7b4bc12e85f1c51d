"""The daemon's API over the local socket: one JSON request per packet (docs/api.md).

The socket, its thread and the non-blocking reads and sends are
:class:`~mecanum_drive.ipc.packet_server.PacketServer`'s (``mecanum-api``); this module is the
protocol on top, so nothing a client does can block the control loop:

* **Validation at the edge**: each packet goes through :func:`~mecanum_drive.api.protocol.
  parse_request`; a refused one gets an error reply naming the field and never reaches the
  :class:`DriveBackend`.  Every error reply carries the request's id once it was read.
* **Rate limit per client**: a token bucket (``daemon.client_rate_hz``, ``daemon.client_burst``).
  Packets beyond it are read and dropped without parsing, and counted; after ``client_burst``
  drops in a row the client is not read for :data:`MUTE_S`, so the kernel pushes back on it
  (its sends block or fail with EAGAIN) instead of the server spending CPU on it.
* **Drop-if-busy**: replies and events are sent with non-blocking ``send``; a client whose
  receive buffer is full loses that packet (counted; an event's ``seq`` shows the gap).
* **Disconnect**: a client that vanishes while it was driving (the last twist came from it and
  was not zero) gets its twist zeroed at once, without waiting for ``control.cmd_timeout_s``.
* **Arbitration**: the first client to send a non-zero twist owns the drive until it sends a
  zero twist, disconnects, or sends none for ``ownership_timeout_s`` (``control.cmd_timeout_s``:
  by then the loop has stopped listening to it anyway).  Another client's ``set_twist`` (zero
  too: it would stop the owner) is refused with ``busy``, naming the owner.  ``estop``,
  ``disarm``, ``arm`` and ``clear_faults`` are accepted from anyone.
* **The e-stop is never refused**: beyond ``daemon.max_clients`` a connection is still accepted,
  into one of :data:`ESTOP_SLOTS` reserved slots (the oldest of them gives way to a newer one):
  its first request is served only if it is ``estop`` (anything else is answered
  ``too_many_clients`` with its id), and the connection is closed after that request, or after
  :data:`ESTOP_SLOT_S` without one (then with the unsolicited ``too_many_clients``).  An
  ``estop`` is also served from a client over its rate limit: it is looked for in the packets
  dropped unparsed (a byte search, then the parse).

:meth:`DriveServer.serve_once` is one wake-up of the thread; tests call it directly.
"""

from __future__ import annotations

import grp
import logging
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from mecanum_drive.api.protocol import (
    API_VERSION,
    MAX_MESSAGE_BYTES,
    MAX_REQUEST_BYTES,
    AddPose,
    Command,
    DriveCommand,
    ErrorCode,
    GetHealth,
    Hello,
    ParseContext,
    ParsedRequest,
    RequestError,
    ResetOdometry,
    SetTwist,
    Subscribe,
    Topic,
    Unsubscribe,
    encode,
    encode_event,
    parse_request,
    planar_covariance,
    reply_error,
    reply_ok,
)
from mecanum_drive.config import DaemonConfig
from mecanum_drive.errors import ConfigError, ConfigIssue, DriveError, SetpointError, UsageError
from mecanum_drive.ipc.packet_server import (
    BindProblem,
    BoundSocket,
    Connection,
    PacketServer,
    PeerCredentials,
    SendResult,
    SocketBindError,
    bind_packet_socket,
)
from mecanum_drive.throttle import ThrottledLogger

log = logging.getLogger(__name__)

#: How long a client that overran its rate limit by a whole burst is not read, s.
MUTE_S = 0.1
#: Connections accepted beyond ``daemon.max_clients``, for an e-stop only.
ESTOP_SLOTS = 4
#: How long such a connection may stay without sending its request, s.
ESTOP_SLOT_S = 1.0
#: What a packet holding an estop request contains, whatever its spacing (checked first, so a
#: flood costs a byte search per packet, not a parse).
_ESTOP_BYTES = b'"estop"'
#: What a user can do about a configured socket path that cannot be used.
SOCKET_PATH_HINT = "pass --socket PATH or set daemon.socket_path"


class DriveBackend(Protocol):
    """What the server needs from the daemon (each call from the server thread, each quick).

    Results are plain JSON-ready data.  :meth:`set_twist` may raise
    :class:`~mecanum_drive.errors.SetpointError` (it becomes an ``out_of_range`` reply).
    """

    def info(self) -> dict[str, Any]:
        """Static facts for ``hello`` (robot name, simulate, loop rate ...)."""
        ...

    def set_twist(self, vx: float, vy: float, wz: float) -> dict[str, Any]:
        """Hand a setpoint to the loop; return the twist used."""
        ...

    def command(self, command: Command) -> dict[str, Any]:
        """Queue arm / disarm / estop / clear_faults; return the state now."""
        ...

    def reset_odometry(self, x: float, y: float, theta: float) -> dict[str, Any]:
        """Queue a pose reset of the odometry."""
        ...

    def add_pose(
        self,
        age_s: float | None,
        stamp_s: float | None,
        pose: tuple[float, float, float],
        covariance: tuple[tuple[float, float, float], ...],
    ) -> dict[str, Any]:
        """Fuse an absolute pose (``age_s`` before now, or at ``stamp_s`` on the daemon's
        monotonic clock, or now); return ``accepted``, ``reason`` and the ``stamp_s`` used."""
        ...

    def topic(self, topic: Topic) -> dict[str, Any]:
        """The current payload of a topic (health, odometry, truth)."""
        ...

    def topics(self) -> frozenset[Topic]:
        """The topics offered (truth only when simulating)."""
        ...


@dataclass(slots=True)
class ServerCounters:
    """Lifetime counters of the protocol (``server`` in the health topic, with the transport's
    ``accepted``, ``refused``, ``disconnected`` and ``packets``)."""

    requests_ok: int = 0
    requests_failed: int = 0
    rate_limited: int = 0
    mutes: int = 0
    reply_drops: int = 0
    events_sent: int = 0
    event_drops: int = 0
    zeroed_on_disconnect: int = 0
    errors: dict[str, int] = field(default_factory=dict)
    #: Connections beyond daemon.max_clients: taken into an e-stop slot, and closed.
    estop_slot_connections: int = 0
    estop_slot_refusals: int = 0
    #: E-stops served from a client over its rate limit, or from an e-stop slot.
    estops_past_limits: int = 0
    #: Twists refused because another client owns the drive.
    busy: int = 0


@dataclass(slots=True)
class _Subscription:
    period_s: float
    topics: tuple[Topic, ...]
    next_due_s: float


@dataclass(slots=True, eq=False, kw_only=True)
class _Client(Connection):
    tokens: float
    refilled_s: float
    connected_s: float
    overflow: int = 0
    subscription: _Subscription | None = None
    seq: int = 0
    #: The client owns the drive (it sent the last non-zero twist).
    driving: bool = False
    #: When it last sent a non-zero twist (for the ownership timeout).
    drove_s: float = 0.0
    rate_limited: int = 0
    events_dropped: int = 0
    #: Beyond daemon.max_clients: one e-stop, nothing else.
    estop_slot: bool = False


class DriveServer(PacketServer[_Client]):
    """The socket server (see the module docstring).

    :param backend: the daemon side of every request.
    :param cfg: the ``daemon`` section.
    :param path: the socket path (default: ``cfg.socket_path``).
    :param bound: a socket already bound by :func:`bind_socket` (then ``path`` is its path).
    :param clock: monotonic seconds (injectable for tests).
    :param ownership_timeout_s: a client owns the drive this long after its last non-zero
        twist (``control.cmd_timeout_s``).
    """

    thread_name = "mecanum-api"

    def __init__(
        self,
        backend: DriveBackend,
        cfg: DaemonConfig,
        *,
        path: str | None = None,
        bound: BoundSocket | None = None,
        clock: Callable[[], float] = time.monotonic,
        ownership_timeout_s: float = 0.5,
    ) -> None:
        # The transport never refuses: beyond max_clients a connection takes an e-stop slot
        # (new_connection makes room by closing the oldest such one).
        super().__init__(
            bound.path if bound is not None else (path if path is not None else cfg.socket_path),
            max_clients=cfg.max_clients + ESTOP_SLOTS + 1,
            max_packet_bytes=MAX_REQUEST_BYTES,
            logger=log,
            clock=clock,
        )
        self._backend = backend
        self._cfg = cfg
        self._ownership_timeout_s = ownership_timeout_s
        self._owner: _Client | None = None
        self._unserved = bound
        self._ctx = ParseContext(max_rate_hz=cfg.telemetry_hz, topics=backend.topics())
        self._counters = ServerCounters()
        self._log = ThrottledLogger(log, interval_s=5.0)
        self._refusal_log = ThrottledLogger(log, interval_s=5.0)

    def open(self) -> None:
        """Listen on the socket given at construction, or bind one now (:func:`bind_socket`)."""
        if self._bound is not None:
            return
        bound, self._unserved = self._unserved, None
        self.listen(bound or bind_socket(self.path, self._cfg))

    def stop(self) -> None:
        """:meth:`PacketServer.stop`; a socket handed over but never served is closed too."""
        super().stop()
        unserved, self._unserved = self._unserved, None
        if unserved is not None:
            unserved.close()

    # -- statistics ------------------------------------------------------------------------------

    def counters(self) -> dict[str, Any]:
        """The counters and the connected clients (any thread)."""
        transport = self.transport_counters()
        connections = self.connections()
        clients = [
            {
                "name": cl.name,
                "pid": cl.peer.pid,
                "uid": cl.peer.uid,
                "rate_limited": cl.rate_limited,
                "events_dropped": cl.events_dropped,
                "subscribed": cl.subscription is not None,
                "driving": cl.driving,
            }
            for cl in connections
            if not cl.estop_slot
        ]
        owner = self._owner
        with self._counters_lock:
            c = self._counters
            return {
                "clients": clients,
                "owner": None if owner is None else {"name": owner.name, "pid": owner.peer.pid},
                "estop_slots_in_use": sum(1 for cl in connections if cl.estop_slot),
                "estop_slot_connections": c.estop_slot_connections,
                "estops_past_limits": c.estops_past_limits,
                "busy": c.busy,
                "accepted": transport.accepted,
                "refused": transport.refused + c.estop_slot_refusals,
                "disconnected": transport.disconnected,
                "packets": transport.packets,
                "requests_ok": c.requests_ok,
                "requests_failed": c.requests_failed,
                "rate_limited": c.rate_limited,
                "mutes": c.mutes,
                "reply_drops": c.reply_drops,
                "events_sent": c.events_sent,
                "event_drops": c.event_drops,
                "zeroed_on_disconnect": c.zeroed_on_disconnect,
                "errors": dict(c.errors),
            }

    # -- connections -----------------------------------------------------------------------------

    def new_connection(self, sock: socket.socket, peer: PeerCredentials) -> _Client:
        now = self._clock()
        connected = list(self._clients.values())
        slots = sorted((c for c in connected if c.estop_slot), key=lambda c: c.connected_s)
        estop_slot = len(connected) - len(slots) >= self._cfg.max_clients
        if estop_slot:
            if len(slots) >= ESTOP_SLOTS:  # the oldest e-stop slot gives way
                self._refuse(slots[0], "an e-stop slot was needed for a newer connection")
            self._count(estop_slot_connections=1)
            self._refusal_log.warning(
                "client pid %d: %d clients connected (daemon.max_clients): taken into an "
                "e-stop slot (an estop is served, anything else refused)",
                peer.pid,
                self._cfg.max_clients,
            )
        return _Client(
            sock=sock,
            fd=sock.fileno(),
            peer=peer,
            name=f"pid {peer.pid}",
            tokens=float(self._cfg.client_burst),
            refilled_s=now,
            connected_s=now,
            estop_slot=estop_slot,
        )

    def refusal(self) -> bytes:
        return encode(
            reply_error(
                None,
                ErrorCode.TOO_MANY_CLIENTS,
                f"at most {self._cfg.max_clients} clients (daemon.max_clients); an estop is "
                "still served from a connection beyond them",
            )
        )

    def _refuse(self, conn: _Client, why: str) -> None:
        """Send the unsolicited refusal to a connection in an e-stop slot and close it."""
        self.send(conn, self.refusal())
        self._count(estop_slot_refusals=1)
        self.drop(conn, why)

    def on_disconnect(self, conn: _Client, why: str) -> None:
        del why
        if conn is self._owner:
            self._owner = None
        if not conn.driving:
            return
        try:
            self._backend.set_twist(0.0, 0.0, 0.0)
        except Exception:
            self._log.exception("zeroing the twist of a vanished client failed")
            return
        self._count(zeroed_on_disconnect=1)
        log.warning("client %s vanished while driving: twist set to zero", conn.name)

    def handle_packet(self, conn: _Client, packet: bytes) -> None:
        if conn.estop_slot:
            self._handle_in_estop_slot(conn, packet)
        elif self._take_token(conn):
            self._handle(conn, packet)
        else:
            if _ESTOP_BYTES in packet and _is_estop(packet, self._ctx):
                self._count(estops_past_limits=1)
                self._handle(conn, packet)
            if conn.overflow >= self._cfg.client_burst and self.is_connected(conn):
                self._mute(conn)

    def _handle_in_estop_slot(self, conn: _Client, packet: bytes) -> None:
        """The one request of a connection beyond max_clients: an estop, or a refusal."""
        if _is_estop(packet, self._ctx):
            self._count(estops_past_limits=1)
            self._handle(conn, packet)
            self.drop(conn, "served its estop from an e-stop slot")
            return
        request_id = None
        try:
            request_id = parse_request(packet, self._ctx).id
        except RequestError as exc:
            request_id = exc.request_id
        reply = reply_error(
            request_id,
            ErrorCode.TOO_MANY_CLIENTS,
            f"at most {self._cfg.max_clients} clients (daemon.max_clients): a connection beyond "
            "them may only send an estop",
        )
        self.send(conn, encode(reply))
        self._count(estop_slot_refusals=1)
        self._count_error(ErrorCode.TOO_MANY_CLIENTS)
        self.drop(conn, "refused: too many clients (only an estop is served beyond them)")

    def next_due_s(self, now_s: float) -> float | None:
        del now_s
        clients = list(self._clients.values())
        due = [c.subscription.next_due_s for c in clients if c.subscription is not None]
        due += [c.connected_s + ESTOP_SLOT_S for c in clients if c.estop_slot]
        return min(due, default=None)

    def after_wake(self, now_s: float) -> None:
        for conn in [c for c in self._clients.values() if c.estop_slot]:
            if now_s >= conn.connected_s + ESTOP_SLOT_S:
                self._refuse(conn, f"sent no estop within {ESTOP_SLOT_S:g} s of an e-stop slot")
        self._publish(now_s)

    # -- rate limit ------------------------------------------------------------------------------

    def _take_token(self, client: _Client) -> bool:
        now = self._clock()
        cfg = self._cfg
        client.tokens = min(
            float(cfg.client_burst), client.tokens + (now - client.refilled_s) * cfg.client_rate_hz
        )
        client.refilled_s = now
        if client.tokens >= 1.0:
            client.tokens -= 1.0
            client.overflow = 0
            return True
        client.overflow += 1
        client.rate_limited += 1
        self._count(rate_limited=1)
        return False

    def _mute(self, client: _Client) -> None:
        client.overflow = 0
        self.pause(client, self._clock() + MUTE_S)
        self._count(mutes=1)
        self._log.warning(
            "client %s exceeds daemon.client_rate_hz = %g (burst %d): %d requests dropped so "
            "far; not reading it for %g s",
            client.name,
            self._cfg.client_rate_hz,
            self._cfg.client_burst,
            client.rate_limited,
            MUTE_S,
        )

    # -- requests --------------------------------------------------------------------------------

    def _handle(self, client: _Client, packet: bytes) -> None:
        request: ParsedRequest | None = None
        try:
            request = parse_request(packet, self._ctx)
            result = self._dispatch(client, request)
            reply = reply_ok(request.id, result)
            self._count(requests_ok=1)
        except RequestError as exc:
            if request is not None and exc.request_id is None:
                exc.request_id = request.id  # refused after parsing (e.g. by the setpoint limits)
            reply = exc.to_reply()
            self._count_error(exc.code)
            self._refusal_log.warning("client %s: refused request: %s", client.name, exc)
        except Exception as exc:
            reply = reply_error(
                None if request is None else request.id,
                ErrorCode.INTERNAL,
                f"internal error: {type(exc).__name__}",
            )
            self._count_error(ErrorCode.INTERNAL)
            self._log.exception("client %s: internal error handling a request", client.name)
        if self.send(client, encode(reply)) is SendResult.DROPPED:
            self._count(reply_drops=1)

    def _dispatch(self, client: _Client, request: ParsedRequest) -> Mapping[str, Any]:
        backend = self._backend
        if isinstance(request, SetTwist):
            moving = request.vx != 0.0 or request.vy != 0.0 or request.wz != 0.0
            self._arbitrate(client)
            try:
                used = backend.set_twist(request.vx, request.vy, request.wz)
            except SetpointError as exc:
                raise RequestError(
                    ErrorCode.OUT_OF_RANGE, f"{exc.reason} (got {exc.value!r})", exc.field
                ) from exc
            self._mark_driver(client, moving)
            return used
        if isinstance(request, DriveCommand):
            return backend.command(request.command)
        if isinstance(request, GetHealth):
            return self._health()
        if isinstance(request, ResetOdometry):
            return backend.reset_odometry(request.x, request.y, request.theta)
        if isinstance(request, AddPose):
            pose = request.pose
            return backend.add_pose(
                request.age_s,
                request.stamp_s,
                (pose.x, pose.y, pose.theta),
                planar_covariance(request.covariance),
            )
        if isinstance(request, Subscribe):
            period = 1.0 / request.rate_hz
            client.subscription = _Subscription(period, request.topics, self._clock())
            return {"rate_hz": request.rate_hz, "topics": [t.value for t in request.topics]}
        if isinstance(request, Unsubscribe):
            was = client.subscription is not None
            client.subscription = None
            return {"was_subscribed": was}
        assert isinstance(request, Hello)
        if request.client:
            client.name = f"{request.client!r} (pid {client.peer.pid})"
            log.info("client pid %d is %r", client.peer.pid, request.client)
        info = dict(backend.info())
        info.update(
            api_version=API_VERSION,
            topics=sorted(t.value for t in backend.topics()),
            max_rate_hz=self._cfg.telemetry_hz,
            max_request_bytes=MAX_REQUEST_BYTES,
            max_message_bytes=MAX_MESSAGE_BYTES,
            client_rate_hz=self._cfg.client_rate_hz,
        )
        return info

    def _arbitrate(self, client: _Client) -> None:
        """Refuse a twist from anyone but the drive's owner (see the module docstring).

        :raises RequestError: ``busy``, naming the owner.
        """
        owner = self._owner
        if owner is None or owner is client:
            return
        now = self._clock()
        if now - owner.drove_s > self._ownership_timeout_s or not self.is_connected(owner):
            log.info(
                "client %s no longer owns the drive (no twist for %.2f s)",
                owner.name,
                now - owner.drove_s,
            )
            owner.driving = False
            self._owner = None
            return
        self._count(busy=1)
        raise RequestError(
            ErrorCode.BUSY,
            f"the drive is commanded by client {owner.name}, which owns it until it sends a "
            f"zero twist, disconnects or sends none for {self._ownership_timeout_s:g} s "
            "(control.cmd_timeout_s); estop and disarm are accepted from anyone",
        )

    def _mark_driver(self, client: _Client, moving: bool) -> None:
        if moving:
            if self._owner is not client:
                log.info("client %s owns the drive (it sent a non-zero twist)", client.name)
            self._owner = client
            client.driving = True
            client.drove_s = self._clock()
        elif self._owner is client:
            log.info("client %s released the drive (zero twist)", client.name)
            self._owner = None
            client.driving = False

    # -- events ----------------------------------------------------------------------------------

    def _publish(self, now: float) -> None:
        payloads: dict[Topic, bytes] = {}
        for client in list(self._clients.values()):
            sub = client.subscription
            if sub is None or now < sub.next_due_s:
                continue
            sub.next_due_s += sub.period_s
            if sub.next_due_s <= now:  # fell behind (or first event): no burst to catch up
                sub.next_due_s = now + sub.period_s
            for topic in sub.topics:
                body = payloads.get(topic)
                if body is None:
                    body = payloads[topic] = self._payload(topic)
                client.seq += 1
                result = self.send(client, encode_event(topic, client.seq, body))
                if result is SendResult.SENT:
                    self._count(events_sent=1)
                elif result is SendResult.DROPPED:
                    client.events_dropped += 1
                    self._count(event_drops=1)
                else:
                    break

    def _payload(self, topic: Topic) -> bytes:
        return encode(self._health() if topic is Topic.HEALTH else self._backend.topic(topic))

    def _health(self) -> dict[str, Any]:
        data = self._backend.topic(Topic.HEALTH)
        data["server"] = self.counters()
        return data

    # -- counting --------------------------------------------------------------------------------

    def _count(self, **deltas: int) -> None:
        with self._counters_lock:
            c = self._counters
            for name, delta in deltas.items():
                setattr(c, name, getattr(c, name) + delta)

    def _count_error(self, code: ErrorCode) -> None:
        with self._counters_lock:
            self._counters.requests_failed += 1
            errors = self._counters.errors
            errors[code.value] = errors.get(code.value, 0) + 1


def _is_estop(packet: bytes, ctx: ParseContext) -> bool:
    """Whether a packet is a valid ``estop`` request (a byte search first: cheap on a flood)."""
    if _ESTOP_BYTES not in packet:
        return False
    try:
        request = parse_request(packet, ctx)
    except RequestError:
        return False
    return isinstance(request, DriveCommand) and request.command is Command.ESTOP


def bind_socket(path: str, cfg: DaemonConfig, *, option: str | None = None) -> BoundSocket:
    """Create the API's listening socket at ``path`` with the configured mode and group.

    :param option: the command-line option ``path`` came from (e.g. ``"--socket"``); None: it
        is ``daemon.socket_path`` from the configuration.
    :raises UsageError: the path given by ``option`` cannot be used (exit 2).
    :raises ConfigError: the configured path cannot be used (its directory is missing, it is
        something else than a socket, permissions forbid it), or the group is unknown or cannot
        be set: a restart cannot help (exit 78).
    :raises DriveError: another daemon is listening on the path, or binding failed otherwise.
    """
    gid = _group_id(cfg.socket_group)
    try:
        bound = bind_packet_socket(path, mode=cfg.socket_mode_bits, gid=gid)
    except SocketBindError as exc:
        raise _bind_error(exc, cfg, option) from exc
    log.info(
        "listening on %s (mode %s, group %s, api v%d)",
        bound.path,
        cfg.socket_mode,
        cfg.socket_group or "<daemon's>",
        API_VERSION,
    )
    return bound


def _bind_error(exc: SocketBindError, cfg: DaemonConfig, option: str | None) -> Exception:
    """Whose mistake a bind failure is: the command line's, the configuration's, or neither."""
    if exc.problem is BindProblem.IN_USE:
        return DriveError(f"another daemon is listening on {exc.path!r}")
    if exc.problem is BindProblem.OS_ERROR:
        return DriveError(f"socket {exc}")
    if exc.problem is BindProblem.MODE:
        key = "daemon.socket_group" if cfg.socket_group is not None else "daemon.socket_mode"
        cause = exc.__cause__
        why = cause.strerror if isinstance(cause, OSError) and cause.strerror else exc.reason
        return ConfigError(
            [
                ConfigIssue(
                    key,
                    f"cannot set mode {cfg.socket_mode} / group {cfg.socket_group!r} on "
                    f"{exc.path!r}: {why}",
                )
            ]
        )
    if option is not None:
        return UsageError(f"{option} {exc}")
    systemd = " (systemd: RuntimeDirectory=)" if exc.problem is BindProblem.NO_DIRECTORY else ""
    return ConfigError([ConfigIssue("daemon.socket_path", f"{exc}{systemd}; {SOCKET_PATH_HINT}")])


def _group_id(name: str | None) -> int | None:
    if name is None:
        return None
    try:
        return grp.getgrnam(name).gr_gid
    except KeyError:
        raise ConfigError(
            [ConfigIssue("daemon.socket_group", f"got {name!r}, expected an existing group")]
        ) from None
