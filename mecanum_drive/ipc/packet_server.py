"""A server of one AF_UNIX SOCK_SEQPACKET socket: one message per packet, one thread that
never blocks.

The transport shared by the daemon's API (:mod:`mecanum_drive.daemon.server`, docs/api.md) and
the simulator's control socket (:mod:`mecanum_drive.sim.control`, docs/sim.md); a subclass adds
only its protocol (what a packet means, what is answered, what is sent unasked):

* :func:`bind_packet_socket` creates the listening socket: the path within the AF_UNIX limit, its
  directory present, a stale socket file (nobody listening) replaced, a live one or a file that
  is no socket refused, the mode and group set before ``listen()`` (no client can connect
  through a wider mode in between).  Every refusal is a :class:`SocketBindError` with a
  :class:`BindProblem`, which each user turns into its own error (a configuration error, a
  usage error naming the option, a runtime fault).
* :class:`PacketServer` accepts clients (peer credentials from ``SO_PEERCRED``; one beyond
  ``max_clients`` is sent the subclass's refusal and closed), waits on every socket with
  :mod:`selectors` in one thread, woken early by :meth:`PacketServer.stop` through a socket
  pair, reads at most :data:`READ_BUDGET` packets of at most ``max_packet_bytes`` (one byte
  more is read, so an oversized packet is seen as such) per client and wake-up, sends without
  blocking (a peer whose receive buffer is full loses that packet: :attr:`SendResult.DROPPED`,
  counted), and on stop closes every connection and removes the socket file only if it is
  still the one it created.

:meth:`PacketServer.serve_once` is one wake-up of the thread; tests call it directly.
"""

from __future__ import annotations

import contextlib
import enum
import logging
import os
import selectors
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from mecanum_drive.config import MAX_SOCKET_PATH_BYTES
from mecanum_drive.errors import MecanumDriveError
from mecanum_drive.ipc.unix_socket import SocketFileState, socket_file_state
from mecanum_drive.throttle import ThrottledLogger

log = logging.getLogger(__name__)

#: The listen backlog, and the most connections accepted per wake-up.
BACKLOG = 16
#: Packets read from one client per wake-up before the others get their turn.
READ_BUDGET = 64
#: Longest sleep of the server thread when nothing is due, s (bounds the stop latency should
#: the wake-up fail).
IDLE_WAKE_S = 0.25
#: How long :meth:`PacketServer.stop` waits for the thread, s.
STOP_TIMEOUT_S = 2.0

_PEERCRED = struct.Struct("3i")
#: Selector data of the listening socket and of the wake-up socket (a client's is its state).
_LISTENER = object()
_WAKE_UP = object()


class BindProblem(enum.Enum):
    """Why a socket could not be bound (:class:`SocketBindError`)."""

    TOO_LONG = "too long"  # beyond the AF_UNIX path limit
    NO_DIRECTORY = "no directory"
    NOT_A_SOCKET = "not a socket"  # something else exists at the path
    IN_USE = "in use"  # a server listens at the path
    NO_PERMISSION = "no permission"  # to create the socket file
    MODE = "mode"  # the mode or group could not be set
    OS_ERROR = "os error"  # the probe or the bind failed otherwise


class SocketBindError(MecanumDriveError):
    """The listening socket could not be created at ``path``.

    :param problem: what went wrong, for the caller to decide whose mistake it is.
    :param reason: the same in words, without the path (``"exists and is not a socket"``).
    """

    def __init__(self, problem: BindProblem, path: str, reason: str) -> None:
        super().__init__(f"{path!r}: {reason}")
        self.problem = problem
        self.path = path
        self.reason = reason


@dataclass(frozen=True, slots=True)
class BoundSocket:
    """A listening socket and the identity (device, inode) of the file it created."""

    sock: socket.socket
    path: str
    inode: tuple[int, int]

    def owns_file(self) -> bool:
        """True while the file at :attr:`path` is the one this socket created (not replaced)."""
        try:
            st = os.stat(self.path)
        except OSError:
            return False
        return (st.st_dev, st.st_ino) == self.inode

    def close(self) -> None:
        """Close the socket; remove its file if it is still ours (another server may have
        replaced it as a stale file since).  Idempotent."""
        self.sock.close()
        if self.owns_file():
            try:
                os.unlink(self.path)
            except OSError as exc:
                log.warning("cannot remove %s: %s", self.path, exc)


def bind_packet_socket(
    path: str, *, mode: int, gid: int | None = None, backlog: int = BACKLOG
) -> BoundSocket:
    """Create a non-blocking listening SOCK_SEQPACKET socket at ``path``.

    :param mode: permission bits of the socket file (e.g. ``0o660``).
    :param gid: group of the socket file (None: the process's).
    :raises SocketBindError: naming the :class:`BindProblem`.
    """
    path = os.path.abspath(path)
    size = len(os.fsencode(path))
    if size > MAX_SOCKET_PATH_BYTES:
        raise SocketBindError(
            BindProblem.TOO_LONG,
            path,
            f"{size} bytes, longer than the AF_UNIX limit of {MAX_SOCKET_PATH_BYTES}",
        )
    parent = os.path.dirname(path)
    if not os.path.isdir(parent):
        raise SocketBindError(
            BindProblem.NO_DIRECTORY, path, f"directory {parent!r} does not exist"
        )
    _replace_stale_socket(path)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_CLOEXEC)
    try:
        try:
            sock.bind(path)
        except PermissionError as exc:
            raise SocketBindError(
                BindProblem.NO_PERMISSION, path, f"cannot create it: {exc.strerror}"
            ) from exc
        except OSError as exc:
            raise SocketBindError(BindProblem.OS_ERROR, path, f"cannot bind: {exc}") from exc
        # Nobody can connect before listen(): mode and group are set first (no umask window,
        # and no process-wide umask change under the other threads).
        try:
            os.chmod(path, mode)
            if gid is not None:
                os.chown(path, -1, gid)
        except OSError as exc:
            os.unlink(path)
            raise SocketBindError(
                BindProblem.MODE,
                path,
                f"cannot set mode {mode:04o}"
                + (f" and group {gid}" if gid is not None else "")
                + f": {exc.strerror}",
            ) from exc
        sock.listen(backlog)
        sock.setblocking(False)
        st = os.stat(path)
    except BaseException:
        sock.close()
        raise
    return BoundSocket(sock, path, (st.st_dev, st.st_ino))


def _replace_stale_socket(path: str) -> None:
    """Remove a socket file nobody listens on; refuse a live one or a non-socket."""
    try:
        state = socket_file_state(path)
    except OSError as exc:
        raise SocketBindError(
            BindProblem.OS_ERROR, path, f"cannot probe the existing socket: {exc}"
        ) from exc
    if state is SocketFileState.NOT_SOCKET:
        raise SocketBindError(BindProblem.NOT_A_SOCKET, path, "exists and is not a socket")
    if state is SocketFileState.LIVE:
        raise SocketBindError(BindProblem.IN_USE, path, "a server is listening there")
    if state is SocketFileState.STALE:
        log.info("removing stale socket %s", path)
        os.unlink(path)


@dataclass(frozen=True, slots=True)
class PeerCredentials:
    """Who is at the other end (``SO_PEERCRED``; -1 where the platform does not say)."""

    pid: int
    uid: int
    gid: int


def peer_credentials(conn: socket.socket) -> PeerCredentials:
    """The credentials of the process that connected ``conn``."""
    try:
        raw = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _PEERCRED.size)
    except (OSError, AttributeError):
        return PeerCredentials(-1, -1, -1)
    pid, uid, gid = _PEERCRED.unpack(raw)
    return PeerCredentials(pid, uid, gid)


@dataclass(slots=True, eq=False, kw_only=True)
class Connection:
    """One client: its socket, who it is, how the log names it.  A subclass adds the protocol's
    per-client state (``kw_only``, so its fields need no defaults)."""

    sock: socket.socket
    fd: int
    peer: PeerCredentials
    name: str
    #: Not read until then (monotonic s): :meth:`PacketServer.pause`.
    paused_until_s: float | None = None


@dataclass(slots=True)
class TransportCounters:
    """What happened on the socket, whatever the protocol."""

    accepted: int = 0
    refused: int = 0
    disconnected: int = 0
    packets: int = 0
    sends_dropped: int = 0


class SendResult(enum.Enum):
    """What became of one packet handed to :meth:`PacketServer.send`."""

    SENT = "sent"
    DROPPED = "dropped"  # the peer's receive buffer is full: this packet is lost, the peer kept
    FAILED = "failed"  # the connection is broken and was dropped


C = TypeVar("C", bound=Connection)


class PacketServer(Generic[C]):
    """The socket and thread of one SEQPACKET server (see the module docstring).

    A subclass implements :meth:`new_connection` and :meth:`handle_packet`, and may implement
    :meth:`refusal`, :meth:`on_disconnect`, :meth:`next_due_s` and :meth:`after_wake`.  Every
    hook runs in the server thread (or in the caller of :meth:`serve_once`).

    :param path: the socket's path (its file is created by :meth:`listen`'s caller).
    :param max_clients: connections served at once; one more is refused.
    :param max_packet_bytes: the largest packet a client may send (one byte more is read, so
        :meth:`handle_packet` sees an oversized packet as such).
    :param logger: where connects, disconnects and refusals are logged.
    :param clock: monotonic seconds (injectable for tests).
    """

    #: The server thread's name.
    thread_name = "packet-server"
    #: Level of the "client connected" / "client ...: disconnected" log lines.
    connection_log_level = logging.INFO

    def __init__(
        self,
        path: str,
        *,
        max_clients: int,
        max_packet_bytes: int,
        logger: logging.Logger = log,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = os.path.abspath(path)
        self.max_clients = max_clients
        self.max_packet_bytes = max_packet_bytes
        self._logger = logger
        self._throttled = ThrottledLogger(logger, interval_s=5.0)
        self._clock = clock
        self._bound: BoundSocket | None = None
        self._sel: selectors.BaseSelector | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._clients: dict[int, C] = {}
        self._paused: dict[int, C] = {}
        self._transport = TransportCounters()
        #: Guards the client table and every counter against readers in other threads.
        self._counters_lock = threading.Lock()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._closed = False

    # -- hooks -----------------------------------------------------------------------------------

    def new_connection(self, sock: socket.socket, peer: PeerCredentials) -> C:
        """The state of a client just accepted (``sock`` is non-blocking)."""
        raise NotImplementedError

    def handle_packet(self, conn: C, packet: bytes) -> None:
        """One packet a client sent (at most ``max_packet_bytes + 1`` bytes, never empty)."""
        raise NotImplementedError

    def refusal(self) -> bytes | None:
        """The packet sent to a client beyond ``max_clients`` before it is closed (None: none)."""
        return None

    def on_disconnect(self, conn: C, why: str) -> None:
        """``conn`` is gone (closed by the peer, broken, or the server stops)."""

    def next_due_s(self, now_s: float) -> float | None:
        """When :meth:`after_wake` has work next (monotonic s; None: nothing due)."""
        del now_s
        return None

    def after_wake(self, now_s: float) -> None:
        """Called at the end of every wake-up, after the ready sockets were served."""

    def open(self) -> None:
        """Make sure the server listens before :meth:`start` (a subclass may bind here)."""
        if self._bound is None:
            raise RuntimeError(f"{type(self).__name__}: listen() on a bound socket first")

    # -- lifecycle -------------------------------------------------------------------------------

    def listen(self, bound: BoundSocket) -> None:
        """Serve ``bound`` (from :func:`bind_packet_socket`); the server owns it from now on."""
        if self._bound is not None:
            raise RuntimeError(f"{type(self).__name__} already listens on {self.path}")
        self._bound = bound
        self.path = bound.path
        self._sel = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._sel.register(bound.sock, selectors.EVENT_READ, _LISTENER)
        self._sel.register(self._wake_r, selectors.EVENT_READ, _WAKE_UP)

    def start(self) -> None:
        """:meth:`open`, then run :meth:`serve_once` in the server thread until :meth:`stop`."""
        if self._thread is not None:
            raise RuntimeError(f"{type(self).__name__} already started")
        self.open()
        self._thread = threading.Thread(target=self._main, name=self.thread_name, daemon=True)
        self._thread.start()

    def _main(self) -> None:
        try:
            while not self._stopping.is_set():
                self.serve_once(IDLE_WAKE_S)
        except BaseException as exc:  # the owner sees it through .error / .alive
            self._error = exc
            self._logger.exception("%s thread died", self.thread_name)

    @property
    def error(self) -> BaseException | None:
        """What killed the server thread, if anything did."""
        return self._error

    @property
    def alive(self) -> bool:
        """True while the server thread runs (or was never started)."""
        return self._thread is None or self._thread.is_alive()

    def stop(self) -> None:
        """Stop the thread, close every connection, remove the socket file if it is still ours.
        Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stopping.set()
        if self._wake_w is not None:
            with contextlib.suppress(OSError):
                self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=STOP_TIMEOUT_S)
            if self._thread.is_alive():
                self._logger.error(
                    "%s thread did not stop within %g s", self.thread_name, STOP_TIMEOUT_S
                )
        for conn in self.connections():
            self.drop(conn, "server stopping")
        if self._bound is not None:
            self._bound.close()
        for closable in (self._sel, self._wake_r, self._wake_w):
            if closable is not None:
                closable.close()

    # -- clients ---------------------------------------------------------------------------------

    def connections(self) -> list[C]:
        """The clients connected now (any thread)."""
        with self._counters_lock:
            return list(self._clients.values())

    def transport_counters(self) -> TransportCounters:
        """A copy of the transport's counters (any thread)."""
        with self._counters_lock:
            t = self._transport
            return TransportCounters(
                t.accepted, t.refused, t.disconnected, t.packets, t.sends_dropped
            )

    def is_connected(self, conn: C) -> bool:
        """True until ``conn`` was dropped."""
        return self._clients.get(conn.fd) is conn

    def pause(self, conn: C, until_s: float) -> None:
        """Do not read ``conn`` until ``until_s`` (monotonic s): the kernel's queue fills and
        pushes back on the peer (its sends block or fail with EAGAIN)."""
        if conn.paused_until_s is None and self._sel is not None:
            self._sel.unregister(conn.sock)
        conn.paused_until_s = until_s
        self._paused[conn.fd] = conn

    def drop(self, conn: C, why: str) -> None:
        """Close ``conn`` (once), then :meth:`on_disconnect`."""
        with self._counters_lock:
            if self._clients.get(conn.fd) is not conn:
                return
            del self._clients[conn.fd]
            self._transport.disconnected += 1
        self._paused.pop(conn.fd, None)
        if self._sel is not None:
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(conn.sock)
        conn.sock.close()
        self._logger.log(self.connection_log_level, "client %s: %s", conn.name, why)
        self.on_disconnect(conn, why)

    def send(self, conn: C, data: bytes) -> SendResult:
        """Send one packet without blocking (see :class:`SendResult`)."""
        try:
            conn.sock.send(data)
        except (BlockingIOError, InterruptedError):
            with self._counters_lock:
                self._transport.sends_dropped += 1
            return SendResult.DROPPED
        except OSError as exc:
            self.drop(conn, f"send failed: {exc}")
            return SendResult.FAILED
        return SendResult.SENT

    # -- one wake-up -----------------------------------------------------------------------------

    def serve_once(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` (less when a resume or :meth:`next_due_s` is due), serve
        every ready socket, then :meth:`after_wake`."""
        if self._sel is None:
            raise RuntimeError(f"{type(self).__name__}: listen() first")
        now = self._clock()
        due = self.next_due_s(now)
        for conn in self._paused.values():
            if conn.paused_until_s is not None and (due is None or conn.paused_until_s < due):
                due = conn.paused_until_s
        wait = timeout_s if due is None else min(timeout_s, max(0.0, due - now))
        for key, _mask in self._sel.select(wait):
            if key.data is _LISTENER:
                self._accept()
            elif key.data is _WAKE_UP:
                assert self._wake_r is not None
                with contextlib.suppress(BlockingIOError):
                    self._wake_r.recv(64)
            elif self.is_connected(key.data):  # a client, not dropped earlier in this wake-up
                self._read(key.data)
        now = self._clock()
        self._resume(now)
        self.after_wake(now)

    def _accept(self) -> None:
        assert self._bound is not None
        assert self._sel is not None
        for _ in range(BACKLOG):
            try:
                sock, _addr = self._bound.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # EMFILE and friends: log, try again at the next wake-up
                self._throttled.warning("accept failed: %s", exc)
                return
            sock.setblocking(False)
            peer = peer_credentials(sock)
            if len(self._clients) >= self.max_clients:
                with self._counters_lock:
                    self._transport.refused += 1
                refusal = self.refusal()
                if refusal is not None:
                    with contextlib.suppress(OSError):
                        sock.send(refusal)
                sock.close()
                self._throttled.warning(
                    "refused a client (pid %d): %d connected, the most allowed",
                    peer.pid,
                    self.max_clients,
                )
                continue
            conn = self.new_connection(sock, peer)
            with self._counters_lock:
                self._clients[conn.fd] = conn
                self._transport.accepted += 1
            self._sel.register(sock, selectors.EVENT_READ, conn)
            self._logger.log(
                self.connection_log_level, "client connected: pid %d uid %d", peer.pid, peer.uid
            )

    def _read(self, conn: C) -> None:
        for _ in range(READ_BUDGET):
            if conn.paused_until_s is not None:  # paused by handle_packet
                return
            try:
                packet = conn.sock.recv(self.max_packet_bytes + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self.drop(conn, f"receive failed: {exc}")
                return
            if not packet:  # end of connection (an empty packet reads the same)
                self.drop(conn, "disconnected")
                return
            with self._counters_lock:
                self._transport.packets += 1
            self.handle_packet(conn, packet)
            if not self.is_connected(conn):
                return

    def _resume(self, now_s: float) -> None:
        if not self._paused:
            return
        assert self._sel is not None
        for fd, conn in list(self._paused.items()):
            if conn.paused_until_s is not None and now_s >= conn.paused_until_s:
                conn.paused_until_s = None
                del self._paused[fd]
                if self.is_connected(conn):
                    self._sel.register(conn.sock, selectors.EVENT_READ, conn)
