"""The socket server, one wake-up at a time (``serve_once`` in the test's thread, a fake clock and
a fake backend): replies, error replies that never reach the backend, rate limits, drop-if-busy
subscriptions, disconnects, the socket's mode and group, stale and live sockets."""

from __future__ import annotations

import dataclasses
import grp
import json
import os
import socket
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mecanum_drive.api.protocol import MAX_REQUEST_BYTES, Command, Topic, encode, event
from mecanum_drive.config import DaemonConfig
from mecanum_drive.daemon.server import ESTOP_SLOT_S, ESTOP_SLOTS, MUTE_S, DriveServer, bind_socket
from mecanum_drive.errors import ConfigError, DriveError, SetpointError


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


class FakeBackend:
    """Records what reached the drive."""

    def __init__(self) -> None:
        self.twists: list[tuple[float, float, float]] = []
        self.commands: list[Command] = []
        self.resets: list[tuple[float, float, float]] = []
        self.poses: list[tuple[Any, ...]] = []
        self.health_calls = 0

    def info(self) -> dict[str, Any]:
        return {"server": "fake", "simulate": False}

    def set_twist(self, vx: float, vy: float, wz: float) -> dict[str, Any]:
        if abs(vx) > 1.0:
            raise SetpointError("vx", vx, "beyond limits.vx.velocity_mps = 1")
        self.twists.append((vx, vy, wz))
        return {"vx": vx, "vy": vy, "wz": wz, "clamped": False}

    def command(self, command: Command) -> dict[str, Any]:
        self.commands.append(command)
        return {"queued": command.value, "state": "DISABLED"}

    def reset_odometry(self, x: float, y: float, theta: float) -> dict[str, Any]:
        self.resets.append((x, y, theta))
        return {"pose": {"x": x, "y": y, "theta": theta}}

    def add_pose(
        self,
        age_s: float | None,
        stamp_s: float | None,
        pose: tuple[float, float, float],
        covariance: tuple[tuple[float, float, float], ...],
    ) -> dict[str, Any]:
        self.poses.append((age_s, stamp_s, pose, covariance))
        return {"accepted": True, "reason": "accepted", "stamp_s": stamp_s or 0.0}

    def topic(self, topic: Topic) -> dict[str, Any]:
        if topic is Topic.HEALTH:
            self.health_calls += 1
            return {"state": "DISABLED", "loop": {"missed_cycles": 0}}
        return {"pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}

    def topics(self) -> frozenset[Topic]:
        return frozenset({Topic.HEALTH, Topic.ODOMETRY})


@dataclasses.dataclass
class Harness:
    server: DriveServer
    backend: FakeBackend
    clock: FakeClock
    path: str

    def connect(self) -> socket.socket:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        sock.settimeout(1.0)
        sock.connect(self.path)
        self.pump()
        return sock

    def pump(self, times: int = 3) -> None:
        for _ in range(times):
            self.server.serve_once(0.0)

    def ask(self, sock: socket.socket, message: dict[str, Any] | bytes) -> dict[str, Any]:
        sock.send(message if isinstance(message, bytes) else json.dumps(message).encode())
        self.pump()
        reply: dict[str, Any] = json.loads(sock.recv(65536))
        return reply


def _config(**changes: Any) -> DaemonConfig:
    return dataclasses.replace(DaemonConfig(), **changes)


@pytest.fixture
def harness(tmp_path: Path) -> Iterator[Harness]:
    yield from _harness(tmp_path, _config())


def _harness(tmp_path: Path, cfg: DaemonConfig) -> Iterator[Harness]:
    clock = FakeClock()
    backend = FakeBackend()
    path = str(tmp_path / "drive.sock")
    server = DriveServer(backend, cfg, path=path, clock=clock)
    server.open()
    try:
        yield Harness(server, backend, clock, path)
    finally:
        server.stop()


def test_server_creates_the_socket_with_the_default_mode(harness: Harness) -> None:
    assert stat.S_IMODE(os.stat(harness.path).st_mode) == 0o660
    assert stat.S_ISSOCK(os.stat(harness.path).st_mode)


def test_server_honours_another_mode_and_the_group(tmp_path: Path) -> None:
    group = grp.getgrgid(os.getgid()).gr_name
    bound = bind_socket(str(tmp_path / "s"), _config(socket_mode="0600", socket_group=group))
    try:
        st = os.stat(bound.path)
        assert stat.S_IMODE(st.st_mode) == 0o600
        assert st.st_gid == os.getgid()
    finally:
        bound.sock.close()


def test_server_removes_its_socket_on_stop(tmp_path: Path) -> None:
    server = DriveServer(FakeBackend(), _config(), path=str(tmp_path / "s"))
    server.open()
    assert (tmp_path / "s").exists()
    server.stop()
    assert not (tmp_path / "s").exists()


def test_server_stop_closes_a_socket_it_never_served(tmp_path: Path) -> None:
    bound = bind_socket(str(tmp_path / "s"), _config())
    DriveServer(FakeBackend(), _config(), bound=bound).stop()
    assert bound.sock.fileno() == -1
    assert not (tmp_path / "s").exists()


def test_server_replies_and_reaches_the_backend(harness: Harness) -> None:
    sock = harness.connect()
    hello = harness.ask(sock, {"type": "hello", "id": 1, "api_version": 1, "client": "t"})
    assert hello["ok"] is True
    assert hello["id"] == 1
    assert hello["result"]["api_version"] == 1
    assert hello["result"]["max_request_bytes"] == MAX_REQUEST_BYTES
    reply = harness.ask(sock, {"type": "set_twist", "id": 2, "vx": 0.5, "vy": 0.0, "wz": 0.1})
    assert reply == {
        "type": "reply",
        "id": 2,
        "ok": True,
        "result": {"vx": 0.5, "vy": 0.0, "wz": 0.1, "clamped": False},
    }
    assert harness.ask(sock, {"type": "estop", "id": 3})["result"]["queued"] == "estop"
    assert harness.ask(sock, {"type": "reset_odometry", "id": 4, "theta": 1.0})["ok"]
    health = harness.ask(sock, {"type": "get_health", "id": 5})["result"]
    assert health["state"] == "DISABLED"
    assert health["server"]["requests_ok"] == 4
    assert harness.backend.twists == [(0.5, 0.0, 0.1)]
    assert harness.backend.commands == [Command.ESTOP]
    assert harness.backend.resets == [(0.0, 0.0, 1.0)]
    sock.close()


@pytest.mark.parametrize(
    ("packet", "code", "field"),
    [
        (b'{"type": "set_twist", "id": 9, "vx": NaN, "vy": 0, "wz": 0}', "not_finite", None),
        (b'{"type": "set_twist", "id": 9, "vx": 1e999, "vy": 0, "wz": 0}', "not_finite", "vx"),
        (b'{"type": "set_twist", "id": 9, "vx": "1", "vy": 0, "wz": 0}', "wrong_type", "vx"),
        (
            b'{"type": "set_twist", "id": 9, "vx": 0, "vy": 0, "wz": 0, "z": 1}',
            "unknown_field",
            "z",
        ),
        (b'{"type": "teleport", "id": 9}', "unknown_type", "type"),
        (b"garbage", "malformed", None),
        (b"{" + b" " * MAX_REQUEST_BYTES + b"}", "oversized", None),
    ],
)
def test_server_refused_requests_never_reach_the_backend(
    harness: Harness, packet: bytes, code: str, field: str | None
) -> None:
    sock = harness.connect()
    reply = harness.ask(sock, packet)
    assert reply["ok"] is False
    assert reply["error"]["code"] == code
    assert reply["error"]["field"] == field
    assert harness.backend.twists == []
    assert harness.server.counters()["errors"] == {code: 1}
    # The connection survives a bad request.
    assert harness.ask(sock, {"type": "arm", "id": 10})["ok"]
    sock.close()


def test_server_setpoint_error_becomes_out_of_range(harness: Harness) -> None:
    sock = harness.connect()
    reply = harness.ask(sock, {"type": "set_twist", "id": 1, "vx": 3.0, "vy": 0.0, "wz": 0.0})
    assert reply["error"]["code"] == "out_of_range"
    assert reply["error"]["field"] == "vx"
    assert "limits.vx" in reply["error"]["message"]
    sock.close()


@pytest.mark.parametrize("request_id", [7, "req-7"])
def test_server_error_replies_after_parsing_echo_the_request_id(
    harness: Harness, monkeypatch: pytest.MonkeyPatch, request_id: int | str
) -> None:
    # Refused by the control core's limits (after the request parsed): the id comes back, as it
    # does for a request the parser refuses (it was null before issue 13).
    sock = harness.connect()
    twist = {"type": "set_twist", "id": request_id, "vy": 0.0, "wz": 0.0}
    refused = harness.ask(sock, {**twist, "vx": 3.0})
    assert (refused["id"], refused["error"]["code"]) == (request_id, "out_of_range")
    parse_refused = harness.ask(sock, {**twist, "vx": "fast"})
    assert (parse_refused["id"], parse_refused["error"]["code"]) == (request_id, "wrong_type")

    # A bug behind a request (logged with a traceback) answers with its id too.
    def broken(command: Command) -> dict[str, Any]:
        raise KeyError(command)

    monkeypatch.setattr(harness.backend, "command", broken)
    internal = harness.ask(sock, {"type": "arm", "id": request_id})
    assert (internal["id"], internal["error"]["code"]) == (request_id, "internal")
    sock.close()


def test_server_events_are_the_protocol_envelope(harness: Harness) -> None:
    sock = harness.connect()
    harness.ask(sock, {"type": "subscribe", "rate_hz": 10, "topics": ["odometry"]})
    harness.pump()
    packet = sock.recv(65536)
    payload = harness.backend.topic(Topic.ODOMETRY)
    assert packet == encode(event(Topic.ODOMETRY, 1, payload))
    sock.close()


def test_server_rate_limit_drops_counts_and_mutes(tmp_path: Path) -> None:
    for h in _harness(tmp_path, _config(client_rate_hz=10.0, client_burst=5)):
        sock = h.connect()
        sock.setblocking(False)
        arm = json.dumps({"type": "arm"}).encode()
        for _ in range(12):  # the kernel queue of one connection holds at least this many
            sock.send(arm)
        h.pump(5)
        counters = h.server.counters()
        # Burst of 5 served (the clock does not move: no refill), 5 dropped, then muted with
        # the remaining 2 left in the kernel queue.
        assert len(h.backend.commands) == 5
        assert counters["rate_limited"] == 5
        assert counters["mutes"] == 1
        h.clock.now += MUTE_S + 0.1  # the mute is over; 0.2 s at 10/s refilled 2 tokens
        h.pump(3)
        assert len(h.backend.commands) == 7  # the 2 left in the queue are served
        assert h.server.counters()["rate_limited"] == 5
        sock.close()


def test_server_zeroes_the_twist_of_a_client_that_vanishes(harness: Harness) -> None:
    driver = harness.connect()
    harness.ask(driver, {"type": "set_twist", "vx": 0.3, "vy": 0.0, "wz": 0.0})
    driver.close()
    harness.pump()
    assert harness.backend.twists[-1] == (0.0, 0.0, 0.0)
    assert harness.server.counters()["zeroed_on_disconnect"] == 1
    # A client that only watched leaves nothing to zero.
    watcher = harness.connect()
    harness.ask(watcher, {"type": "get_health"})
    watcher.close()
    harness.pump()
    assert harness.server.counters()["zeroed_on_disconnect"] == 1


def test_server_empty_packet_closes_the_connection(harness: Harness) -> None:
    sock = harness.connect()
    sock.send(b"")
    harness.pump()
    assert sock.recv(65536) == b""
    assert harness.server.counters()["disconnected"] == 1


def test_server_streams_events_at_the_subscribed_rate(harness: Harness) -> None:
    sock = harness.connect()
    reply = harness.ask(
        sock, {"type": "subscribe", "rate_hz": 10, "topics": ["odometry", "health"]}
    )
    assert reply["result"] == {"rate_hz": 10.0, "topics": ["odometry", "health"]}
    harness.pump()  # the first events go out at once
    first = [json.loads(sock.recv(65536)) for _ in range(2)]
    assert [e["topic"] for e in first] == ["odometry", "health"]
    assert [e["seq"] for e in first] == [1, 2]
    assert first[1]["data"]["server"]["clients"][0]["subscribed"] is True
    harness.clock.now += 0.05  # not due yet (period 0.1 s)
    harness.pump()
    sock.setblocking(False)
    with pytest.raises(BlockingIOError):
        sock.recv(65536)
    harness.clock.now += 0.06
    harness.pump()
    assert [json.loads(sock.recv(65536))["seq"] for _ in range(2)] == [3, 4]
    sock.setblocking(True)
    assert harness.ask(sock, {"type": "unsubscribe", "id": 1})["result"]["was_subscribed"] is True
    sock.close()


def test_server_drops_events_for_a_subscriber_that_does_not_read(harness: Harness) -> None:
    sock = harness.connect()
    harness.ask(sock, {"type": "subscribe", "rate_hz": 20, "topics": ["odometry"]})
    for _ in range(2000):  # far more events than a receive queue holds
        harness.clock.now += 0.05
        harness.server.serve_once(0.0)
    counters = harness.server.counters()
    assert counters["event_drops"] > 0
    assert counters["events_sent"] + counters["event_drops"] == 2000 + 1
    # Still connected and served: the drops are per packet.
    sock.setblocking(False)
    seqs = []
    while True:
        try:
            seqs.append(json.loads(sock.recv(65536))["seq"])
        except BlockingIOError:
            break
    assert seqs == sorted(seqs)
    assert seqs[-1] < 2001  # gaps in seq show the drops


def test_server_refuses_a_client_beyond_max_clients(tmp_path: Path) -> None:
    for h in _harness(tmp_path, _config(max_clients=1)):
        first = h.connect()
        second = h.connect()
        # Issue 14: it may still send an estop for ESTOP_SLOT_S; it sends nothing.
        h.clock.now += ESTOP_SLOT_S
        h.pump()
        refusal = json.loads(second.recv(65536))
        assert refusal["ok"] is False
        assert refusal["error"]["code"] == "too_many_clients"
        assert second.recv(65536) == b""
        assert h.server.counters()["refused"] == 1
        first.close()
        second.close()


def test_bind_replaces_a_stale_socket(tmp_path: Path) -> None:
    path = str(tmp_path / "s")
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    dead.bind(path)
    dead.close()  # the file stays, nobody listens: a crashed daemon's leftover
    bound = bind_socket(path, _config())
    bound.sock.close()


def test_bind_refuses_a_live_socket(harness: Harness) -> None:
    with pytest.raises(DriveError, match="another daemon"):
        bind_socket(harness.path, _config())


def test_bind_refuses_a_regular_file_and_a_missing_directory(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("not a socket")
    with pytest.raises(ConfigError, match=r"daemon\.socket_path.*not a socket"):
        bind_socket(str(tmp_path / "file"), _config())
    with pytest.raises(ConfigError, match=r"daemon\.socket_path.*does not exist"):
        bind_socket(str(tmp_path / "missing" / "s"), _config())


def test_bind_refuses_an_unknown_group(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"daemon\.socket_group"):
        bind_socket(str(tmp_path / "s"), _config(socket_group="no-such-group-here"))


def _twist(vx: float, request_id: int = 1) -> dict[str, Any]:
    return {"type": "set_twist", "id": request_id, "vx": vx, "vy": 0.0, "wz": 0.0}


def test_server_arbitration_the_first_driver_owns_the_drive(harness: Harness) -> None:
    """Issue 14 defect 8: two clients commanding opposite twists both got ``ok`` and the robot
    barely moved.  The first to send a non-zero twist owns the drive; the other is refused,
    naming the owner, until the owner lets go."""
    a, b = harness.connect(), harness.connect()
    harness.ask(a, {"type": "hello", "client": "planner"})
    assert harness.ask(a, _twist(0.3))["ok"] is True
    refused = harness.ask(b, _twist(-0.3, 7))
    assert (refused["id"], refused["ok"], refused["error"]["code"]) == (7, False, "busy")
    assert "'planner'" in refused["error"]["message"]
    assert harness.ask(b, _twist(0.0, 8))["error"]["code"] == "busy"  # a zero would stop it
    assert harness.backend.twists == [(0.3, 0.0, 0.0)]
    # E-stop and disarm from anyone.
    assert harness.ask(b, {"type": "estop"})["ok"] is True
    assert harness.backend.commands == [Command.ESTOP]
    counters = harness.server.counters()
    assert counters["owner"]["name"] == f"'planner' (pid {os.getpid()})"
    assert counters["busy"] == 2
    # The owner sends zero: released; now b may drive.
    assert harness.ask(a, _twist(0.0))["ok"] is True
    assert harness.server.counters()["owner"] is None
    assert harness.ask(b, _twist(-0.2))["ok"] is True
    assert harness.ask(a, _twist(0.2))["error"]["code"] == "busy"
    a.close()
    b.close()


def test_server_ownership_ends_with_the_timeout_and_the_disconnect(harness: Harness) -> None:
    a, b = harness.connect(), harness.connect()
    harness.ask(a, _twist(0.3))
    harness.clock.now += 0.4  # within control.cmd_timeout_s (0.5 s) of a's last twist
    assert harness.ask(b, _twist(-0.3))["error"]["code"] == "busy"
    harness.clock.now += 0.2  # 0.6 s: the loop stopped listening to a; so does the server
    assert harness.ask(b, _twist(-0.3))["ok"] is True
    assert harness.ask(a, _twist(0.3))["error"]["code"] == "busy"
    b.close()  # the owner vanishes: zeroed, released
    harness.pump()
    assert harness.backend.twists[-1] == (0.0, 0.0, 0.0)
    assert harness.ask(a, _twist(0.3))["ok"] is True
    a.close()


def test_server_estop_gets_through_16_idle_clients_and_a_flood(harness: Harness) -> None:
    """Issue 14 defect 6: 16 idle clients filled daemon.max_clients and a 17th client's estop
    got a connection reset.  Now, with 15 idle clients and a flooding one, a 17th and an 18th
    client's estops are served, and so is the flooder's own."""
    idle = [harness.connect() for _ in range(15)]
    flooder = harness.connect()
    flooder.setblocking(False)
    for _ in range(200):
        try:
            flooder.send(json.dumps(_twist(0.01)).encode())
        except BlockingIOError:
            break
    harness.pump(5)
    assert harness.server.counters()["mutes"] >= 1
    for n in range(2):
        late = harness.connect()
        reply = harness.ask(late, {"type": "estop", "id": f"e{n}"})
        assert (reply["id"], reply["ok"]) == (f"e{n}", True), reply
        assert late.recv(65536) == b""  # served, then closed: the slot is free again
        late.close()
    assert harness.backend.commands == [Command.ESTOP, Command.ESTOP]
    # The flooder's own estop, behind its dropped packets, past its rate limit.
    harness.clock.now += MUTE_S + 0.01
    harness.pump(5)
    flooder.setblocking(True)
    flooder.send(json.dumps({"type": "estop", "id": "mine"}).encode())
    for _ in range(40):
        harness.pump()
        if len(harness.backend.commands) == 3:
            break
        harness.clock.now += MUTE_S + 0.01
    assert harness.backend.commands == [Command.ESTOP] * 3
    counters = harness.server.counters()
    assert counters["estops_past_limits"] >= 2
    assert len(counters["clients"]) == 16
    for sock in [*idle, flooder]:
        sock.close()


def test_server_estop_slots_refuse_anything_else_and_make_room(tmp_path: Path) -> None:
    for h in _harness(tmp_path, _config(max_clients=1)):
        first = h.connect()
        beyond = h.connect()
        reply = h.ask(beyond, {"type": "get_health", "id": 3})
        assert (reply["id"], reply["error"]["code"]) == (3, "too_many_clients")
        assert beyond.recv(65536) == b""
        # More connections than slots: the oldest slot gives way to the newest.
        waiting = [h.connect() for _ in range(ESTOP_SLOTS + 1)]
        refusal = json.loads(waiting[0].recv(65536))
        assert (refusal["id"], refusal["error"]["code"]) == (None, "too_many_clients")
        reply = h.ask(waiting[-1], {"type": "estop"})
        assert reply["ok"] is True
        assert h.server.counters()["estop_slots_in_use"] == ESTOP_SLOTS - 1
        for sock in [first, beyond, *waiting]:
            sock.close()


def test_server_add_pose_reaches_the_backend_with_its_id(harness: Harness) -> None:
    sock = harness.connect()
    cov36 = [0.0] * 36
    cov36[0], cov36[7], cov36[35] = 1e-4, 2e-4, 3e-4
    for i in (14, 21, 28):
        cov36[i] = 1e6
    reply = harness.ask(
        sock,
        {
            "type": "add_pose",
            "id": "tag-7",
            "pose": {"x": 1.0, "y": 2.0, "theta": 0.5},
            "covariance": cov36,
            "age_s": 0.1,
        },
    )
    assert reply == {
        "type": "reply",
        "id": "tag-7",
        "ok": True,
        "result": {"accepted": True, "reason": "accepted", "stamp_s": 0.0},
    }
    # The 6 x 6 reduced to x, y, yaw before the backend sees it.
    cov3 = ((1e-4, 0.0, 0.0), (0.0, 2e-4, 0.0), (0.0, 0.0, 3e-4))
    assert harness.backend.poses == [(0.1, None, (1.0, 2.0, 0.5), cov3)]
    bad = harness.ask(
        sock, {"type": "add_pose", "id": 8, "pose": {"x": 0, "y": 0, "theta": 0}, "covariance": [1]}
    )
    assert bad["id"] == 8
    assert bad["error"]["field"] == "covariance"
    assert len(harness.backend.poses) == 1
    sock.close()
