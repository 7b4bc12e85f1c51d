"""The client against a real server thread over a real socket (a fake drive behind it): the
names the jog tool uses, errors with the server's code and field, polling without blocking."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from mecanum_drive.api.client import DriveClient, DriveClientError
from mecanum_drive.api.protocol import Command
from mecanum_drive.config import DaemonConfig
from mecanum_drive.daemon.server import DriveServer
from mecanum_drive.errors import MecanumDriveError
from tests.daemon.test_daemon_server import FakeBackend

pytestmark = pytest.mark.integration


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[str, FakeBackend]]:
    backend = FakeBackend()
    path = str(tmp_path / "drive.sock")
    server = DriveServer(backend, dataclasses.replace(DaemonConfig(), telemetry_hz=50.0), path=path)
    server.start()
    try:
        yield path, backend
    finally:
        server.stop()


def test_client_requests_reach_the_drive(served: tuple[str, FakeBackend]) -> None:
    path, backend = served
    with DriveClient(path, timeout_s=1.0, name="test") as drive:
        assert drive.hello()["api_version"] == 1
        assert drive.set_twist(0.2, 0.1, -0.3) == {
            "vx": 0.2,
            "vy": 0.1,
            "wz": -0.3,
            "clamped": False,
        }
        drive.arm()
        drive.disarm()
        drive.estop()
        drive.clear_faults()
        drive.reset_odometry(1.0, 2.0, 0.5)
        drive.reset_odometry()
        cov = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4]
        assert drive.add_pose(1.0, 2.0, 0.5, cov, age_s=0.2)["accepted"]
        assert drive.add_pose(1.0, 2.0, 0.5, cov, stamp_s=7.0)["reason"] == "accepted"
        assert drive.health()["state"] == "DISABLED"
    # The client set a twist and then disconnected: the server zeroes a vanished client's twist
    # (asynchronously, once it sees the hang-up).
    deadline = time.monotonic() + 2.0
    while len(backend.twists) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert backend.twists == [(0.2, 0.1, -0.3), (0.0, 0.0, 0.0)]
    assert backend.commands == [Command.ARM, Command.DISARM, Command.ESTOP, Command.CLEAR_FAULTS]
    assert backend.resets == [(1.0, 2.0, 0.5), (0.0, 0.0, 0.0)]
    assert [(p[0], p[1], p[2]) for p in backend.poses] == [
        (0.2, None, (1.0, 2.0, 0.5)),
        (None, 7.0, (1.0, 2.0, 0.5)),
    ]


def test_client_error_carries_code_and_field(served: tuple[str, FakeBackend]) -> None:
    path, _ = served
    with DriveClient(path) as drive:
        with pytest.raises(DriveClientError) as info:
            drive.set_twist(5.0, 0.0, 0.0)
        assert info.value.code == "out_of_range"
        assert info.value.field == "vx"
        assert isinstance(info.value, MecanumDriveError)
        with pytest.raises(DriveClientError) as info:
            drive.subscribe(1000.0)
        assert (info.value.code, info.value.field) == ("out_of_range", "rate_hz")
        with pytest.raises(DriveClientError) as info:
            drive.request("teleport")
        assert (info.value.code, info.value.field) == ("unknown_type", "type")
        # A NaN never leaves the client.
        with pytest.raises(DriveClientError) as info:
            drive.set_twist(math.nan, 0.0, 0.0)
        assert (info.value.code, info.value.field) == ("not_finite", "vx")
        assert drive.hello()["api_version"] == 1  # still usable


def test_client_poll_returns_events_without_blocking(served: tuple[str, FakeBackend]) -> None:
    path, _ = served
    with DriveClient(path) as drive:
        assert drive.poll(0.0) == []
        drive.subscribe(50.0, ["odometry"])
        deadline = time.monotonic() + 5.0
        events: list[dict[str, object]] = []
        while len(events) < 5 and time.monotonic() < deadline:
            events += drive.poll(0.5)
        assert len(events) >= 5
        assert all(e["type"] == "event" and e["topic"] == "odometry" for e in events)
        assert drive.latest["odometry"]["data"] == {"pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}
        # Requests interleave with the stream: events received meanwhile stay buffered.
        drive.set_twist(0.0, 0.0, 0.0)
        drive.unsubscribe()
        drive.poll(0.0)
        assert drive.poll(0.0) == []


def test_client_connection_errors(tmp_path: Path, served: tuple[str, FakeBackend]) -> None:
    with pytest.raises(DriveClientError) as info:
        DriveClient(tmp_path / "nobody.sock")
    assert info.value.code == "connection"
    path, _ = served
    drive = DriveClient(path)
    drive.close()
    with pytest.raises(DriveClientError) as info:
        drive.health()
    assert info.value.code == "connection"


def test_client_times_out_when_no_reply_comes(tmp_path: Path) -> None:
    import socket

    path = str(tmp_path / "mute.sock")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    listener.bind(path)
    listener.listen(1)
    try:
        with DriveClient(path, timeout_s=0.2) as drive:
            with pytest.raises(DriveClientError) as info:
                drive.health()
            assert info.value.code == "timeout"
    finally:
        listener.close()


def test_client_sees_the_daemon_go_away(tmp_path: Path) -> None:
    backend = FakeBackend()
    path = str(tmp_path / "drive.sock")
    server = DriveServer(backend, DaemonConfig(), path=path)
    server.start()
    drive = DriveClient(path)
    server.stop()
    with pytest.raises(DriveClientError) as info:
        drive.health()
    assert info.value.code == "connection"
    drive.close()
