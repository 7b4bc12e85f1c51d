"""The SEQPACKET server base, one wake-up at a time (``serve_once`` in the test's thread, a fake
clock): binding and its refusals, peer credentials, the client limit, size-limited reads,
pausing, drop-if-busy sends, and a stop that removes only its own socket file."""

from __future__ import annotations

import os
import socket
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest

from mecanum_drive.ipc.packet_server import (
    BACKLOG,
    READ_BUDGET,
    BindProblem,
    Connection,
    PacketServer,
    PeerCredentials,
    SendResult,
    SocketBindError,
    bind_packet_socket,
)

MAX_PACKET = 100


class FakeClock:
    def __init__(self) -> None:
        self.now = 50.0

    def __call__(self) -> float:
        return self.now


class EchoServer(PacketServer[Connection]):
    """Answers every packet with itself; records what the hooks saw."""

    def __init__(self, path: str, clock: FakeClock, max_clients: int = 4) -> None:
        super().__init__(path, max_clients=max_clients, max_packet_bytes=MAX_PACKET, clock=clock)
        self.packets: list[bytes] = []
        self.gone: list[tuple[str, str]] = []
        self.results: list[SendResult] = []
        self.wakes = 0

    def new_connection(self, sock: socket.socket, peer: PeerCredentials) -> Connection:
        return Connection(sock=sock, fd=sock.fileno(), peer=peer, name=f"pid {peer.pid}")

    def handle_packet(self, conn: Connection, packet: bytes) -> None:
        self.packets.append(packet)
        self.results.append(self.send(conn, packet))

    def refusal(self) -> bytes:
        return b"full"

    def on_disconnect(self, conn: Connection, why: str) -> None:
        self.gone.append((conn.name, why))

    def after_wake(self, now_s: float) -> None:
        self.wakes += 1


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def server(tmp_path: Path, clock: FakeClock) -> Iterator[EchoServer]:
    path = str(tmp_path / "echo.sock")
    srv = EchoServer(path, clock)
    srv.listen(bind_packet_socket(path, mode=0o600))
    try:
        yield srv
    finally:
        srv.stop()


def connect(server: EchoServer) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    sock.settimeout(1.0)
    sock.connect(server.path)
    pump(server)
    return sock


def pump(server: EchoServer, times: int = 3) -> None:
    for _ in range(times):
        server.serve_once(0.0)


# -- binding ----------------------------------------------------------------------------------


def test_bind_sets_the_mode_and_the_group(tmp_path: Path) -> None:
    bound = bind_packet_socket(str(tmp_path / "s"), mode=0o640, gid=os.getgid())
    try:
        st = os.stat(bound.path)
        assert stat.S_ISSOCK(st.st_mode)
        assert stat.S_IMODE(st.st_mode) == 0o640
        assert st.st_gid == os.getgid()
        assert bound.owns_file()
    finally:
        bound.close()
    assert not os.path.exists(bound.path)


def test_bind_replaces_a_stale_socket_and_refuses_a_live_one(tmp_path: Path) -> None:
    path = str(tmp_path / "s")
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    dead.bind(path)
    dead.close()  # the file stays, nobody listens: a crashed server's leftover
    live = bind_packet_socket(path, mode=0o600)
    try:
        with pytest.raises(SocketBindError) as info:
            bind_packet_socket(path, mode=0o600)
        assert info.value.problem is BindProblem.IN_USE
        assert live.owns_file()  # the refused bind left the live server's file alone
    finally:
        live.close()


@pytest.mark.parametrize(
    ("name", "problem", "words"),
    [
        ("file", BindProblem.NOT_A_SOCKET, "exists and is not a socket"),
        ("missing/s", BindProblem.NO_DIRECTORY, "does not exist"),
        ("x" * 120, BindProblem.TOO_LONG, "AF_UNIX limit of 107"),
    ],
)
def test_bind_names_the_problem(
    tmp_path: Path, name: str, problem: BindProblem, words: str
) -> None:
    (tmp_path / "file").write_text("not a socket")
    path = str(tmp_path / name)
    with pytest.raises(SocketBindError) as info:
        bind_packet_socket(path, mode=0o600)
    assert info.value.problem is problem
    assert words in info.value.reason
    assert str(info.value).startswith(repr(path))
    assert (tmp_path / "file").read_text() == "not a socket"


def test_bind_without_permission_is_its_own_problem(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # As root no directory mode forbids a bind, so the kernel's answer is played here.
    def refuse(self: socket.socket, address: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(socket.socket, "bind", refuse)
    with pytest.raises(SocketBindError) as info:
        bind_packet_socket(str(tmp_path / "s"), mode=0o600)
    assert info.value.problem is BindProblem.NO_PERMISSION
    assert info.value.reason == "cannot create it: Permission denied"


# -- serving ----------------------------------------------------------------------------------


def test_server_echoes_and_knows_its_peer(server: EchoServer) -> None:
    sock = connect(server)
    sock.send(b"hello")
    pump(server)
    assert sock.recv(1000) == b"hello"
    (conn,) = server.connections()
    assert conn.peer == PeerCredentials(os.getpid(), os.getuid(), os.getgid())
    counters = server.transport_counters()
    assert (counters.accepted, counters.packets) == (1, 1)
    assert server.wakes > 0
    sock.close()
    pump(server)
    assert server.gone == [(f"pid {os.getpid()}", "disconnected")]
    assert server.transport_counters().disconnected == 1


def test_server_hands_over_an_oversized_packet_one_byte_too_long(server: EchoServer) -> None:
    sock = connect(server)
    sock.send(b"y" * (MAX_PACKET + 50))
    pump(server)
    assert server.packets == [b"y" * (MAX_PACKET + 1)]  # the handler can tell it is too long
    sock.close()


def test_server_refuses_a_client_beyond_the_limit(tmp_path: Path, clock: FakeClock) -> None:
    path = str(tmp_path / "s")
    srv = EchoServer(path, clock, max_clients=1)
    srv.listen(bind_packet_socket(path, mode=0o600))
    try:
        first = connect(srv)
        second = connect(srv)
        assert second.recv(100) == b"full"
        assert second.recv(100) == b""  # then closed
        assert srv.transport_counters().refused == 1
        assert len(srv.connections()) == 1
        first.close()
        second.close()
    finally:
        srv.stop()


def test_server_reads_a_bounded_number_of_packets_per_wake_up(server: EchoServer) -> None:
    sock = connect(server)
    for i in range(READ_BUDGET + 5):
        sock.send(b"%d" % i)
    server.serve_once(0.0)
    assert len(server.packets) == READ_BUDGET
    server.serve_once(0.0)
    assert len(server.packets) == READ_BUDGET + 5
    sock.close()


def test_server_pause_stops_reading_until_its_time(server: EchoServer, clock: FakeClock) -> None:
    sock = connect(server)
    (conn,) = server.connections()
    server.pause(conn, clock.now + 0.5)
    sock.send(b"waits")
    pump(server)
    assert server.packets == []
    clock.now += 0.6
    pump(server)
    assert server.packets == [b"waits"]
    sock.close()


def test_server_drops_a_send_to_a_full_peer_and_counts_it(server: EchoServer) -> None:
    sock = connect(server)
    sock.setblocking(False)
    sent = 0
    for _ in range(5000):  # far more than the peer's receive queue holds; it never reads
        try:
            sock.send(b"z" * 50)
            sent += 1
        except BlockingIOError:
            pump(server)
    pump(server, 100)
    assert SendResult.DROPPED in server.results
    assert server.results.count(SendResult.DROPPED) == server.transport_counters().sends_dropped
    assert len(server.connections()) == 1  # still connected: drops are per packet
    sock.close()


def test_server_stop_closes_clients_and_removes_only_its_own_file(
    server: EchoServer, tmp_path: Path
) -> None:
    sock = connect(server)
    server.stop()
    assert sock.recv(100) == b""
    assert server.gone == [(f"pid {os.getpid()}", "server stopping")]
    assert not os.path.exists(server.path)
    server.stop()  # idempotent
    sock.close()


def test_server_stop_leaves_a_file_another_server_put_there(
    tmp_path: Path, clock: FakeClock
) -> None:
    path = str(tmp_path / "s")
    srv = EchoServer(path, clock)
    srv.listen(bind_packet_socket(path, mode=0o600))
    os.unlink(path)  # someone removed it and another server bound the path since
    other = bind_packet_socket(path, mode=0o600)
    try:
        srv.stop()
        assert other.owns_file()
    finally:
        other.close()


@pytest.mark.integration
def test_server_thread_starts_serves_and_stops(server: EchoServer) -> None:
    server.start()
    assert server.alive
    with pytest.raises(RuntimeError, match="already started"):
        server.start()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    sock.settimeout(2.0)
    sock.connect(server.path)
    sock.send(b"ping")
    assert sock.recv(100) == b"ping"
    server.stop()
    assert server.error is None
    assert not server.alive
    sock.close()


def test_server_accepts_at_most_a_backlog_per_wake_up(tmp_path: Path, clock: FakeClock) -> None:
    path = str(tmp_path / "s")
    srv = EchoServer(path, clock, max_clients=2 * BACKLOG)
    srv.listen(bind_packet_socket(path, mode=0o600, backlog=2 * BACKLOG))
    socks = []
    try:
        for _ in range(BACKLOG + 3):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            s.connect(path)
            socks.append(s)
        srv.serve_once(0.0)
        assert len(srv.connections()) == BACKLOG
        srv.serve_once(0.0)
        assert len(srv.connections()) == BACKLOG + 3
    finally:
        for s in socks:
            s.close()
        srv.stop()
