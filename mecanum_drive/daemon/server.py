"""The local socket server: AF_UNIX SOCK_SEQPACKET, one JSON request per packet (docs/api.md).

One thread (``mecanum-api``) owns every socket, with :mod:`selectors` and non-blocking sockets,
so nothing a client does can block the control loop:

* **Validation at the edge**: each packet goes through :func:`~mecanum_drive.api.protocol.
  parse_request`; a refused one gets an error reply naming the field and never reaches the
  :class:`DriveBackend`.
* **Rate limit per client**: a token bucket (``daemon.client_rate_hz``, ``daemon.client_burst``).
  Packets beyond it are read and dropped without parsing, and counted; after ``client_burst``
  drops in a row the client is not read for :data:`MUTE_S`, so the kernel pushes back on it
  (its sends block or fail with EAGAIN) instead of the server spending CPU on it.
* **Bounded work per wake-up**: at most :data:`READ_BUDGET` packets per client, then the others.
* **Drop-if-busy**: replies and events are sent with non-blocking ``send``; a client whose
  receive buffer is full loses that packet (counted; an event's ``seq`` shows the gap).
* **Disconnect**: a client that vanishes while it was driving (the last twist came from it and
  was not zero) gets its twist zeroed at once, without waiting for ``control.cmd_timeout_s``.

:meth:`DriveServer.serve_once` is one wake-up of the thread; tests call it directly.
"""

from __future__ import annotations

import contextlib
import grp
import logging
import os
import selectors
import socket
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from mecanum_drive.api.protocol import (
    API_VERSION,
    MAX_MESSAGE_BYTES,
    MAX_REQUEST_BYTES,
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
    parse_request,
    reply_error,
    reply_ok,
)
from mecanum_drive.config import MAX_SOCKET_PATH_BYTES, DaemonConfig
from mecanum_drive.errors import ConfigError, ConfigIssue, DriveError, SetpointError
from mecanum_drive.ipc.unix_socket import SocketFileState, socket_file_state
from mecanum_drive.throttle import ThrottledLogger

log = logging.getLogger(__name__)

#: Packets read from one client per wake-up before the others get their turn.
READ_BUDGET = 64
#: How long a client that overran its rate limit by a whole burst is not read, s.
MUTE_S = 0.1
#: Longest sleep of the server thread when nothing is due, s (bounds the stop latency).
IDLE_WAKE_S = 0.25
#: The socket's listen backlog.
BACKLOG = 16

_PEERCRED = struct.Struct("3i")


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

    def topic(self, topic: Topic) -> dict[str, Any]:
        """The current payload of a topic (health, odometry, truth)."""
        ...

    def topics(self) -> frozenset[Topic]:
        """The topics offered (truth only when simulating)."""
        ...


@dataclass(slots=True)
class ServerCounters:
    """Lifetime counters of the server (``server`` in the health topic)."""

    accepted: int = 0
    refused: int = 0
    disconnected: int = 0
    packets: int = 0
    requests_ok: int = 0
    requests_failed: int = 0
    rate_limited: int = 0
    mutes: int = 0
    reply_drops: int = 0
    events_sent: int = 0
    event_drops: int = 0
    zeroed_on_disconnect: int = 0
    errors: dict[str, int] = field(default_factory=dict)


@dataclass(slots=True)
class _Subscription:
    period_s: float
    topics: tuple[Topic, ...]
    next_due_s: float


@dataclass(slots=True)
class _Client:
    sock: socket.socket
    fd: int
    pid: int
    uid: int
    name: str
    tokens: float
    refilled_s: float
    overflow: int = 0
    muted_until_s: float | None = None
    subscription: _Subscription | None = None
    seq: int = 0
    driving: bool = False
    rate_limited: int = 0
    events_dropped: int = 0


class DriveServer:
    """The socket server (see the module docstring).

    :param backend: the daemon side of every request.
    :param cfg: the ``daemon`` section.
    :param path: the socket path (default: ``cfg.socket_path``).
    :param bound: a socket already bound by :func:`bind_socket` (then ``path`` is its path).
    :param clock: monotonic seconds (injectable for tests).
    """

    def __init__(
        self,
        backend: DriveBackend,
        cfg: DaemonConfig,
        *,
        path: str | None = None,
        bound: BoundSocket | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._backend = backend
        self._cfg = cfg
        if bound is not None:
            self.path = bound.path
        else:
            self.path = os.path.abspath(path if path is not None else cfg.socket_path)
        self._bound = bound
        self._clock = clock
        self._ctx = ParseContext(max_rate_hz=cfg.telemetry_hz, topics=backend.topics())
        self._sel = selectors.DefaultSelector()
        self._listener: socket.socket | None = None
        self._inode: tuple[int, int] | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._clients: dict[int, _Client] = {}
        self._muted: dict[int, _Client] = {}
        self._counters = ServerCounters()
        self._lock = threading.Lock()  # guards the counters snapshot only
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._log = ThrottledLogger(log, interval_s=5.0)
        self._refusal_log = ThrottledLogger(log, interval_s=5.0)
        self._closed = False

    # -- lifecycle -------------------------------------------------------------------------------

    def open(self) -> None:
        """Listen on the socket given at construction, or bind one now (:func:`bind_socket`)."""
        if self._listener is not None:
            return
        bound = self._bound or bind_socket(self.path, self._cfg)
        self._bound = None
        self._inode = bound.inode
        self._listener = bound.sock
        self._sel.register(bound.sock, selectors.EVENT_READ, None)
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)

    def start(self) -> None:
        """:meth:`open` if needed, then run :meth:`serve_once` in the server thread."""
        if self._thread is not None:
            raise RuntimeError("DriveServer already started")
        self.open()
        self._thread = threading.Thread(target=self._main, name="mecanum-api", daemon=True)
        self._thread.start()

    def _main(self) -> None:
        try:
            while not self._stop.is_set():
                self.serve_once(IDLE_WAKE_S)
        except BaseException as exc:  # the daemon's main loop sees it through .error
            self._error = exc
            log.exception("socket server thread died")

    @property
    def error(self) -> BaseException | None:
        """What killed the server thread, if anything did."""
        return self._error

    @property
    def alive(self) -> bool:
        """True while the server thread runs (or was never started)."""
        return self._thread is None or self._thread.is_alive()

    def stop(self) -> None:
        """Stop the thread, close every connection, remove the socket file.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            if self._thread.is_alive():
                log.error("socket server thread did not stop within 2 s")
        for client in list(self._clients.values()):
            self._drop_client(client, "server stopping")
        if self._listener is not None:
            self._listener.close()
            self._listener = None
            self._unlink_own_socket()
        self._sel.close()
        self._wake_r.close()
        self._wake_w.close()

    def _unlink_own_socket(self) -> None:
        try:
            st = os.stat(self.path)
        except OSError:
            return
        if (st.st_dev, st.st_ino) == self._inode:
            try:
                os.unlink(self.path)
            except OSError as exc:
                log.warning("cannot remove %s: %s", self.path, exc)

    # -- statistics ------------------------------------------------------------------------------

    def counters(self) -> dict[str, Any]:
        """The counters and the connected clients (any thread)."""
        with self._lock:
            c = self._counters
            clients = [
                {
                    "name": cl.name,
                    "pid": cl.pid,
                    "uid": cl.uid,
                    "rate_limited": cl.rate_limited,
                    "events_dropped": cl.events_dropped,
                    "subscribed": cl.subscription is not None,
                }
                for cl in list(self._clients.values())
            ]
            return {
                "clients": clients,
                "accepted": c.accepted,
                "refused": c.refused,
                "disconnected": c.disconnected,
                "packets": c.packets,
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

    # -- one wake-up -----------------------------------------------------------------------------

    def serve_once(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` (less when an event or an unmute is due), then serve."""
        now = self._clock()
        wait = min(timeout_s, max(0.0, self._next_due_s(now) - now))
        for key, _mask in self._sel.select(wait):
            sock = key.fileobj
            if sock is self._listener:
                self._accept()
            elif sock is self._wake_r:
                with contextlib.suppress(BlockingIOError):
                    self._wake_r.recv(64)
            else:
                client = self._clients.get(key.fd)
                if client is not None:
                    self._read(client)
        now = self._clock()
        self._unmute(now)
        self._publish(now)

    def _next_due_s(self, now: float) -> float:
        due = now + IDLE_WAKE_S
        for client in self._clients.values():
            sub = client.subscription
            if sub is not None and sub.next_due_s < due:
                due = sub.next_due_s
            if client.muted_until_s is not None and client.muted_until_s < due:
                due = client.muted_until_s
        return due

    def _accept(self) -> None:
        assert self._listener is not None
        for _ in range(BACKLOG):
            try:
                conn, _addr = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # EMFILE and friends: log, try again at the next wake-up
                self._log.warning("accept failed: %s", exc)
                return
            conn.setblocking(False)
            pid, uid, _gid = _peer_credentials(conn)
            if len(self._clients) >= self._cfg.max_clients:
                self._count(refused=1)
                _send_quietly(
                    conn,
                    reply_error(
                        None,
                        ErrorCode.TOO_MANY_CLIENTS,
                        f"at most {self._cfg.max_clients} clients (daemon.max_clients)",
                    ),
                )
                conn.close()
                self._log.warning("refused a client (pid %d): max_clients reached", pid)
                continue
            now = self._clock()
            client = _Client(
                sock=conn,
                fd=conn.fileno(),
                pid=pid,
                uid=uid,
                name=f"pid {pid}",
                tokens=float(self._cfg.client_burst),
                refilled_s=now,
            )
            with self._lock:
                self._clients[client.fd] = client
                self._counters.accepted += 1
            self._sel.register(conn, selectors.EVENT_READ, None)
            log.info("client connected: pid %d uid %d", pid, uid)

    def _read(self, client: _Client) -> None:
        sock = client.sock
        for _ in range(READ_BUDGET):
            try:
                packet = sock.recv(MAX_REQUEST_BYTES + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._drop_client(client, f"receive failed: {exc}")
                return
            if not packet:  # end of connection (an empty packet reads the same: see docs)
                self._drop_client(client, "disconnected")
                return
            self._count(packets=1)
            if not self._take_token(client):
                if client.overflow >= self._cfg.client_burst:
                    self._mute(client)
                    return
                continue
            self._handle(client, packet)
            if client.fd not in self._clients:
                return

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
        client.muted_until_s = self._clock() + MUTE_S
        client.overflow = 0
        self._sel.unregister(client.sock)
        self._muted[client.fd] = client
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

    def _unmute(self, now: float) -> None:
        if not self._muted:
            return
        for fd, client in list(self._muted.items()):
            if client.muted_until_s is not None and now >= client.muted_until_s:
                client.muted_until_s = None
                del self._muted[fd]
                if fd in self._clients:
                    self._sel.register(client.sock, selectors.EVENT_READ, None)

    def _drop_client(self, client: _Client, why: str) -> None:
        if self._clients.get(client.fd) is not client:
            return
        with self._lock:
            del self._clients[client.fd]
            self._counters.disconnected += 1
        self._muted.pop(client.fd, None)
        with contextlib.suppress(KeyError, ValueError):
            self._sel.unregister(client.sock)
        client.sock.close()
        log.info("client %s: %s", client.name, why)
        if client.driving:
            self._zero_twist(client)

    def _zero_twist(self, client: _Client) -> None:
        try:
            self._backend.set_twist(0.0, 0.0, 0.0)
        except Exception:
            self._log.exception("zeroing the twist of a vanished client failed")
            return
        self._count(zeroed_on_disconnect=1)
        log.warning("client %s vanished while driving: twist set to zero", client.name)

    # -- requests --------------------------------------------------------------------------------

    def _handle(self, client: _Client, packet: bytes) -> None:
        try:
            request = parse_request(packet, self._ctx)
            result = self._dispatch(client, request)
            reply = reply_ok(request.id, result)
            self._count(requests_ok=1)
        except RequestError as exc:
            reply = exc.to_reply()
            self._count_error(exc.code)
            self._refusal_log.warning("client %s: refused request: %s", client.name, exc)
        except Exception as exc:
            reply = reply_error(None, ErrorCode.INTERNAL, f"internal error: {type(exc).__name__}")
            self._count_error(ErrorCode.INTERNAL)
            self._log.exception("client %s: internal error handling a request", client.name)
        self._send(client, encode(reply), event=False)

    def _dispatch(self, client: _Client, request: ParsedRequest) -> Mapping[str, Any]:
        backend = self._backend
        if isinstance(request, SetTwist):
            try:
                used = backend.set_twist(request.vx, request.vy, request.wz)
            except SetpointError as exc:
                raise RequestError(
                    ErrorCode.OUT_OF_RANGE, f"{exc.reason} (got {exc.value!r})", exc.field
                ) from exc
            self._mark_driver(client, request.vx != 0.0 or request.vy != 0.0 or request.wz != 0.0)
            return used
        if isinstance(request, DriveCommand):
            return backend.command(request.command)
        if isinstance(request, GetHealth):
            return self._health()
        if isinstance(request, ResetOdometry):
            return backend.reset_odometry(request.x, request.y, request.theta)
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
            client.name = f"{request.client!r} (pid {client.pid})"
            log.info("client pid %d is %r", client.pid, request.client)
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

    def _mark_driver(self, client: _Client, moving: bool) -> None:
        for other in self._clients.values():
            other.driving = False
        client.driving = moving

    # -- sending ---------------------------------------------------------------------------------

    def _send(self, client: _Client, data: bytes, *, event: bool) -> bool:
        try:
            client.sock.send(data)
        except (BlockingIOError, InterruptedError):
            if event:
                client.events_dropped += 1
                self._count(event_drops=1)
            else:
                self._count(reply_drops=1)
            return False
        except OSError as exc:
            self._drop_client(client, f"send failed: {exc}")
            return False
        if event:
            self._count(events_sent=1)
        return True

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
                header = f'{{"type":"event","topic":"{topic.value}","seq":{client.seq},"data":'
                sent = self._send(client, header.encode() + body + b"}", event=True)
                if not sent and client.fd not in self._clients:
                    break

    def _payload(self, topic: Topic) -> bytes:
        return encode(self._health() if topic is Topic.HEALTH else self._backend.topic(topic))

    def _health(self) -> dict[str, Any]:
        data = self._backend.topic(Topic.HEALTH)
        data["server"] = self.counters()
        return data

    # -- counting --------------------------------------------------------------------------------

    def _count(self, **deltas: int) -> None:
        with self._lock:
            c = self._counters
            for name, delta in deltas.items():
                setattr(c, name, getattr(c, name) + delta)

    def _count_error(self, code: ErrorCode) -> None:
        with self._lock:
            self._counters.requests_failed += 1
            errors = self._counters.errors
            errors[code.value] = errors.get(code.value, 0) + 1


@dataclass(frozen=True, slots=True)
class BoundSocket:
    """A listening socket and the identity of its file (removed on stop only if still ours)."""

    sock: socket.socket
    path: str
    inode: tuple[int, int]


def bind_socket(path: str, cfg: DaemonConfig) -> BoundSocket:
    """Create the listening socket at ``path`` with the configured mode and group.

    :raises ConfigError: the directory is missing, the path is something else than a socket,
        the group is unknown, or permissions forbid it (a restart cannot help: exit 78).
    :raises DriveError: another daemon is listening on the path.
    """
    path = os.path.abspath(path)
    key = "daemon.socket_path"
    if len(os.fsencode(path)) > MAX_SOCKET_PATH_BYTES:
        raise ConfigError(
            [ConfigIssue(key, f"{path!r} is longer than {MAX_SOCKET_PATH_BYTES} bytes (AF_UNIX)")]
        )
    parent = os.path.dirname(path)
    if not os.path.isdir(parent):
        raise ConfigError(
            [ConfigIssue(key, f"directory {parent!r} does not exist (systemd: RuntimeDirectory=)")]
        )
    _remove_stale_socket(path)
    gid = _group_id(cfg.socket_group)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_CLOEXEC)
    try:
        try:
            sock.bind(path)
        except PermissionError as exc:
            raise ConfigError(
                [ConfigIssue(key, f"cannot create {path!r}: {exc.strerror}")]
            ) from exc
        except OSError as exc:
            raise DriveError(f"cannot bind {path!r}: {exc}") from exc
        # Nobody can connect before listen(): mode and group are set first (no umask window).
        try:
            os.chmod(path, cfg.socket_mode_bits)
            if gid is not None:
                os.chown(path, -1, gid)
        except OSError as exc:
            os.unlink(path)
            raise ConfigError(
                [
                    ConfigIssue(
                        "daemon.socket_group" if gid is not None else "daemon.socket_mode",
                        f"cannot set mode {cfg.socket_mode} / group {cfg.socket_group!r} on "
                        f"{path!r}: {exc.strerror}",
                    )
                ]
            ) from exc
        sock.listen(BACKLOG)
        sock.setblocking(False)
        st = os.stat(path)
    except BaseException:
        sock.close()
        raise
    log.info(
        "listening on %s (mode %s, group %s, api v%d)",
        path,
        cfg.socket_mode,
        cfg.socket_group or "<daemon's>",
        API_VERSION,
    )
    return BoundSocket(sock, path, (st.st_dev, st.st_ino))


def _peer_credentials(conn: socket.socket) -> tuple[int, int, int]:
    try:
        raw = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _PEERCRED.size)
    except (OSError, AttributeError):
        return (-1, -1, -1)
    pid, uid, gid = _PEERCRED.unpack(raw)
    return (pid, uid, gid)


def _send_quietly(conn: socket.socket, message: Mapping[str, Any]) -> None:
    with contextlib.suppress(OSError):
        conn.send(encode(message))


def _group_id(name: str | None) -> int | None:
    if name is None:
        return None
    try:
        return grp.getgrnam(name).gr_gid
    except KeyError:
        raise ConfigError(
            [ConfigIssue("daemon.socket_group", f"got {name!r}, expected an existing group")]
        ) from None


def _remove_stale_socket(path: str) -> None:
    """Remove a socket file left by a dead daemon; refuse a live one or a non-socket."""
    try:
        state = socket_file_state(path)
    except OSError as exc:
        raise DriveError(f"cannot probe the existing socket {path!r}: {exc}") from exc
    if state is SocketFileState.NOT_SOCKET:
        raise ConfigError(
            [ConfigIssue("daemon.socket_path", f"{path!r} exists and is not a socket")]
        )
    if state is SocketFileState.LIVE:
        raise DriveError(f"another daemon is listening on {path!r}")
    if state is SocketFileState.STALE:
        log.info("removing stale socket %s", path)
        os.unlink(path)
