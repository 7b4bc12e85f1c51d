"""A small typed client of the daemon's socket API (docs/api.md), for the jog tool, the demo and
tests.

::

    with DriveClient("/run/mecanum-drive/drive.sock") as drive:
        drive.hello()
        drive.arm()
        drive.wait_state("ACTIVE")
        drive.subscribe(20.0, ["odometry", "health"])
        drive.set_twist(0.2, 0.0, 0.0)          # re-send faster than control.cmd_timeout_s
        for event in drive.poll(0.1):           # never blocks longer than its timeout
            print(event["topic"], event["data"])

Requests are synchronous (one reply each, matched by ``id``, within ``timeout_s``); events that
arrive meanwhile are buffered for :meth:`DriveClient.poll` (at most :data:`EVENT_BUFFER`; older
ones are dropped and counted).  :attr:`DriveClient.latest` keeps the newest event of each
topic, for a UI that only wants the current state.  :meth:`DriveClient.fileno` lets a UI wait
on the socket in its own ``select`` loop.  Every failure is a :class:`DriveClientError` with the
server's error ``code`` and ``field`` (or ``timeout`` / ``connection``); ``busy`` from
:meth:`DriveClient.set_twist` means another client owns the drive (docs/api.md,
"Arbitration"); :meth:`DriveClient.estop` works even from a connection beyond the daemon's
``daemon.max_clients``.

Light on purpose: standard library only (no numpy, python-can or filterpy on this import path).
"""

from __future__ import annotations

import collections
import itertools
import json
import math
import os
import socket
import threading
import time
from collections.abc import Sequence
from types import TracebackType
from typing import Any

from mecanum_drive.api.protocol import API_VERSION, MAX_MESSAGE_BYTES, ErrorCode, encode
from mecanum_drive.errors import MecanumDriveError

#: Events kept for :meth:`DriveClient.poll` at most.
EVENT_BUFFER = 1024


class DriveClientError(MecanumDriveError):
    """A request failed: the server refused it (``code``, ``field``), or no reply came
    (``code`` ``timeout``), or the connection failed (``code`` ``connection``)."""

    def __init__(self, code: str, message: str, field: str | None = None) -> None:
        self.code = code
        self.field = field
        self.message = message
        where = f" ({field})" if field else ""
        super().__init__(f"{code}{where}: {message}")


class DriveClient:
    """A connection to the daemon (see the module docstring).

    :param path: the daemon's socket (``daemon.socket_path``).
    :param timeout_s: how long a request waits for its reply (and ``connect`` for the server).
    :param name: how the daemon's log names this client (sent with :meth:`hello`).
    :raises DriveClientError: the socket cannot be reached (``code`` ``connection``).
    """

    def __init__(
        self, path: str | os.PathLike[str], timeout_s: float = 1.0, *, name: str | None = None
    ) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        self.path = os.fspath(path)
        self.timeout_s = timeout_s
        self.name = name
        self._ids = itertools.count(1)
        self._lock = threading.RLock()
        self._events: collections.deque[dict[str, Any]] = collections.deque()
        #: The newest event of each topic (``topic`` -> the event), updated as events arrive.
        self.latest: dict[str, dict[str, Any]] = {}
        #: Events dropped because :meth:`poll` was not called often enough.
        self.events_dropped = 0
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_CLOEXEC)
        self._sock.settimeout(timeout_s)
        try:
            self._sock.connect(self.path)
        except OSError as exc:
            self._sock.close()
            raise DriveClientError(
                ErrorCode.CONNECTION.value, f"cannot connect to {self.path!r}: {exc}"
            ) from exc
        self._closed = False

    # -- lifecycle -------------------------------------------------------------------------------

    def close(self) -> None:
        """Close the connection (idempotent).  The daemon zeroes a twist this client left."""
        with self._lock:
            if not self._closed:
                self._closed = True
                self._sock.close()

    def __enter__(self) -> DriveClient:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def fileno(self) -> int:
        """The socket's descriptor: readable when an event (or a reply) is waiting."""
        return self._sock.fileno()

    # -- requests --------------------------------------------------------------------------------

    def hello(self) -> dict[str, Any]:
        """The server's API version and capabilities; fails unless it speaks ours."""
        fields: dict[str, Any] = {"api_version": API_VERSION}
        if self.name:
            fields["client"] = self.name
        return self.request("hello", **fields)

    def set_twist(self, vx: float, vy: float, wz: float) -> dict[str, Any]:
        """Set the body twist (m/s, m/s, rad/s); returns the twist used (``clamped``).

        Re-send it faster than the daemon's ``control.cmd_timeout_s``, or the drive stops.
        """
        return self.request("set_twist", vx=float(vx), vy=float(vy), wz=float(wz))

    def arm(self) -> dict[str, Any]:
        """Ask to arm (DISABLED -> ARMING -> ACTIVE); see :meth:`wait_state`."""
        return self.request("arm")

    def disarm(self) -> dict[str, Any]:
        """Disarm (zero, then DISARM to the boards)."""
        return self.request("disarm")

    def estop(self) -> dict[str, Any]:
        """E-stop, latched until :meth:`clear_faults`."""
        return self.request("estop")

    def clear_faults(self) -> dict[str, Any]:
        """Clear FAULT / ESTOP (to DISABLED; arm again afterwards)."""
        return self.request("clear_faults")

    def reset_odometry(self, x: float = 0.0, y: float = 0.0, theta: float = 0.0) -> dict[str, Any]:
        """Re-anchor the odometry pose (m, m, rad) at the next control cycle."""
        return self.request("reset_odometry", x=float(x), y=float(y), theta=float(theta))

    def add_pose(
        self,
        x: float,
        y: float,
        theta: float,
        covariance: Sequence[float],
        *,
        age_s: float | None = None,
        stamp_s: float | None = None,
    ) -> dict[str, Any]:
        """Fuse an absolute pose (m, m, rad) at the time it was taken (docs/api.md, "add_pose").

        :param covariance: 9 floats (3 x 3 over x, y, theta) or nav_msgs' 36, row-major.
        :param age_s: how long before the daemon reads the request it was taken, s; or
        :param stamp_s: when, on the daemon's monotonic clock (the odometry's ``stamp_s``).
        :returns: ``accepted`` (bool), ``reason`` (``accepted`` or why not), ``stamp_s`` used.
        """
        fields: dict[str, Any] = {
            "pose": {"x": float(x), "y": float(y), "theta": float(theta)},
            "covariance": [float(v) for v in covariance],
        }
        if age_s is not None:
            fields["age_s"] = float(age_s)
        if stamp_s is not None:
            fields["stamp_s"] = float(stamp_s)
        return self.request("add_pose", **fields)

    def health(self) -> dict[str, Any]:
        """The health snapshot (docs/api.md, "health")."""
        return self.request("get_health")

    def subscribe(
        self, rate_hz: float | None = None, topics: Sequence[str] = ("odometry", "health")
    ) -> dict[str, Any]:
        """Stream ``topics`` at ``rate_hz`` (default and ceiling: ``daemon.telemetry_hz``);
        read the events with :meth:`poll`.  Replaces an earlier subscription."""
        fields: dict[str, Any] = {"topics": list(topics)}
        if rate_hz is not None:
            fields["rate_hz"] = float(rate_hz)
        return self.request("subscribe", **fields)

    def unsubscribe(self) -> dict[str, Any]:
        """Stop the stream (events already received stay in the buffer)."""
        return self.request("unsubscribe")

    def request(self, kind: str, **fields: Any) -> dict[str, Any]:
        """Send one request of type ``kind``; return its ``result``.

        :raises DriveClientError: refused (the server's code and field), no reply within
            ``timeout_s`` (``timeout``), or the connection failed (``connection``).
        """
        with self._lock:
            self._check_open()
            request_id = next(self._ids)
            for key, value in fields.items():
                if isinstance(value, float) and not math.isfinite(value):
                    raise DriveClientError(
                        ErrorCode.NOT_FINITE.value, f"expected a finite number, got {value!r}", key
                    )
            data = encode({"type": kind, "id": request_id, **fields})
            deadline = time.monotonic() + self.timeout_s
            try:
                self._sock.settimeout(self.timeout_s)
                self._sock.send(data)
            except TimeoutError as exc:
                raise DriveClientError(
                    ErrorCode.TIMEOUT.value, f"could not send {kind} within {self.timeout_s:g} s"
                ) from exc
            except OSError as exc:
                raise DriveClientError(ErrorCode.CONNECTION.value, f"send failed: {exc}") from exc
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    raise DriveClientError(
                        ErrorCode.TIMEOUT.value, f"no reply to {kind} within {self.timeout_s:g} s"
                    )
                reply = self._receive(remaining)
                if reply is None or reply.get("type") != "reply":
                    continue
                if reply.get("id") == request_id:
                    return self._result(reply)
                if reply.get("id") is None and reply.get("ok") is False:
                    self._result(reply)  # a connection-level refusal (e.g. too many clients)

    @staticmethod
    def _result(reply: dict[str, Any]) -> dict[str, Any]:
        if reply.get("ok"):
            result = reply.get("result")
            return result if isinstance(result, dict) else {}
        error = reply.get("error") or {}
        raise DriveClientError(
            str(error.get("code", "unknown")),
            str(error.get("message", "")),
            error.get("field"),
        )

    # -- events ----------------------------------------------------------------------------------

    def poll(self, timeout_s: float = 0.0) -> list[dict[str, Any]]:
        """The events received so far; if none, wait up to ``timeout_s`` for the first.

        Each event is ``{"type": "event", "topic": ..., "seq": ..., "data": {...}}``.
        """
        with self._lock:
            self._check_open()
            if not self._events and timeout_s > 0.0:
                self._receive(timeout_s)
            for _ in range(EVENT_BUFFER):  # bounded: a fast stream cannot keep poll() here
                if self._receive(0.0, drain=True) is None:
                    break
            events = list(self._events)
            self._events.clear()
            return events

    def wait_state(self, *states: str, timeout_s: float = 5.0) -> dict[str, Any]:
        """Poll :meth:`health` until the drive state is one of ``states``; return that health.

        :raises DriveClientError: ``timeout`` (with the last state and its reason).
        """
        deadline = time.monotonic() + timeout_s
        while True:
            health = self.health()
            if health.get("state") in states:
                return health
            if time.monotonic() > deadline:
                raise DriveClientError(
                    ErrorCode.TIMEOUT.value,
                    f"state {health.get('state')} ({health.get('reason')}) after {timeout_s:g} s; "
                    f"expected {' or '.join(states)}",
                )
            time.sleep(0.02)

    # -- receiving -------------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise DriveClientError(ErrorCode.CONNECTION.value, "the client is closed")

    def _receive(self, timeout_s: float, *, drain: bool = False) -> dict[str, Any] | None:
        """One packet (None: nothing within ``timeout_s``); events go to the buffer."""
        try:
            # settimeout(0.0): non-blocking (a timeout would make Python poll before recv).
            self._sock.settimeout(0.0 if drain or timeout_s <= 0.0 else timeout_s)
            packet = self._sock.recv(MAX_MESSAGE_BYTES)
        except (BlockingIOError, TimeoutError):
            return None
        except OSError as exc:
            raise DriveClientError(ErrorCode.CONNECTION.value, f"receive failed: {exc}") from exc
        if not packet:
            raise DriveClientError(ErrorCode.CONNECTION.value, "the daemon closed the connection")
        try:
            message = json.loads(packet)
        except ValueError as exc:
            raise DriveClientError(
                ErrorCode.MALFORMED.value, f"the daemon sent invalid JSON: {exc}"
            ) from exc
        if not isinstance(message, dict):
            return None
        if message.get("type") == "event":
            if len(self._events) >= EVENT_BUFFER:
                self._events.popleft()
                self.events_dropped += 1
            self._events.append(message)
            topic = message.get("topic")
            if isinstance(topic, str):
                self.latest[topic] = message
        return message
