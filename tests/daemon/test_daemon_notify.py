"""sd_notify without libsystemd: datagrams arrive at a real socket bound by the test (a path and
an abstract '@' name); the watchdog interval follows WATCHDOG_USEC / WATCHDOG_PID."""

from __future__ import annotations

import os
import socket
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from mecanum_drive.daemon.notify import SystemdNotifier, notify_address, watchdog_interval_s


@pytest.fixture
def notify_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    """A datagram socket standing in for systemd's, bound to a path."""
    path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(1.0)
    try:
        yield path, sock
    finally:
        sock.close()


def test_notify_sends_ready_status_watchdog_stopping(
    notify_socket: tuple[str, socket.socket],
) -> None:
    path, sock = notify_socket
    notifier = SystemdNotifier(path)
    assert notifier.enabled
    assert notifier.ready("ACTIVE: all boards armed")
    assert sock.recv(4096) == b"READY=1\nSTATUS=ACTIVE: all boards armed"
    assert notifier.status("FAULT:\n front_left stale")
    assert sock.recv(4096) == b"STATUS=FAULT: front_left stale"  # one line
    assert notifier.watchdog()
    assert sock.recv(4096) == b"WATCHDOG=1"
    assert notifier.stopping()
    assert sock.recv(4096) == b"STOPPING=1"
    assert notifier.sent == 4
    notifier.close()


def test_notify_reaches_an_abstract_socket() -> None:
    name = f"mecanum-test-{os.getpid()}-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    sock.settimeout(1.0)
    try:
        notifier = SystemdNotifier("@" + name)
        assert notifier.ready()
        assert sock.recv(4096) == b"READY=1"
        notifier.close()
    finally:
        sock.close()


def test_notify_address_maps_at_sign_to_the_abstract_namespace() -> None:
    assert notify_address("@x/y") == b"\0x/y"
    assert notify_address("/run/systemd/notify") == "/run/systemd/notify"


def test_notify_without_socket_is_a_no_op(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    notifier = SystemdNotifier()
    assert not notifier.enabled
    assert not notifier.ready()
    assert notifier.sent == 0
    assert notifier.failures == 0


def test_notify_reads_the_environment(
    monkeypatch: pytest.MonkeyPatch, notify_socket: tuple[str, socket.socket]
) -> None:
    path, sock = notify_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    assert SystemdNotifier().watchdog()
    assert sock.recv(4096) == b"WATCHDOG=1"


def test_notify_failure_is_counted_not_raised(tmp_path: Path) -> None:
    notifier = SystemdNotifier(str(tmp_path / "nobody-listens"))
    assert not notifier.ready()
    assert not notifier.watchdog()
    assert notifier.failures == 2


def test_watchdog_interval_from_usec_and_pid() -> None:
    # 3 s watchdog: WATCHDOG_USEC = 3_000_000.
    assert watchdog_interval_s({"WATCHDOG_USEC": "3000000"}, pid=10) == 3.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": "10"}, pid=10) == 3.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": "11"}, pid=10) is None
    assert watchdog_interval_s({}, pid=10) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "0"}, pid=10) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "soon"}, pid=10) is None
