"""``run --foxglove [HOST:]PORT``: the live view, foxglove-sdk's websocket server.

The same channels as the MCAP recording (:data:`~mecanum_drive.telemetry.messages.CHANNELS`),
``ros2msg`` schemas and the same CDR bytes, so Foxglove shows the live drive and a recording of
it alike.  The server advertises no capability: clients cannot publish, call services or set
parameters (a viewer cannot move the robot).  It listens on loopback unless a host is given;
a host that is not loopback is logged as a warning, since the server has no authentication
(use an SSH tunnel: docs/ros2.md).  The server's threads are foxglove-sdk's (Rust, outside the
GIL); :meth:`FoxgloveSink.write` hands a message over and returns.
"""

from __future__ import annotations

import ipaddress
import logging
import socket
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from mecanum_drive import __version__
from mecanum_drive.errors import UsageError
from mecanum_drive.telemetry.messages import Channel
from mecanum_drive.telemetry.schemas import schema_text

log = logging.getLogger(__name__)

#: Where the server listens without a host.
DEFAULT_HOST = "127.0.0.1"
#: What to install for the live view.
FOXGLOVE_EXTRA_HINT = "pip install 'mecanum-drive[foxglove]' (foxglove-sdk, mcap-ros2-support)"


@dataclass(frozen=True, slots=True)
class ListenAddress:
    """Where the live view listens.

    :param host: an address or a name.
    :param port: TCP port (0: any free port, logged).
    :param host_given: the user named the host (else :data:`DEFAULT_HOST`).
    """

    host: str
    port: int
    host_given: bool

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{host}:{self.port}"


def parse_listen_address(text: str) -> ListenAddress:
    """``PORT``, ``HOST:PORT`` or ``[IPV6]:PORT``.

    :raises ValueError: not one of those, or a port outside 0..65535 (the message says which).
    """
    text = text.strip()
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "", text
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    elif ":" in host:
        raise ValueError(f"got {text!r}: write an IPv6 host in brackets, [::1]:PORT")
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ValueError(f"got {text!r}, expected [HOST:]PORT with a port 0..65535")
    if sep and not host:
        raise ValueError(f"got {text!r}: the host before ':' is empty")
    return ListenAddress(host or DEFAULT_HOST, int(port_text), host_given=bool(host))


def is_loopback(host: str) -> bool:
    """Whether every address ``host`` resolves to is a loopback address (127.0.0.0/8, ::1)."""
    try:
        infos = socket.getaddrinfo(host, None, proto=socket.IPPROTO_TCP)
    except OSError:
        return False
    addresses = {info[4][0] for info in infos}
    return bool(addresses) and all(ipaddress.ip_address(a).is_loopback for a in addresses)


def check_available() -> None:
    """Refuse, before anything starts, ``--foxglove`` without the ``foxglove`` extra.

    :raises UsageError: naming what to install.
    """
    try:
        import foxglove  # noqa: F401
        import mcap_ros2  # noqa: F401
    except ImportError as exc:
        raise UsageError(f"--foxglove needs {FOXGLOVE_EXTRA_HINT}") from exc


class FoxgloveSink:
    """The live view's server, started at construction.

    :param address: where to listen (:func:`parse_listen_address`).
    :param channels: what it serves.
    :param name: the server's name, shown by Foxglove.
    :raises UsageError: foxglove-sdk is missing, or the address cannot be listened on.
    """

    name = "Foxglove"

    def __init__(self, address: ListenAddress, channels: Sequence[Channel], name: str) -> None:
        try:
            import foxglove
        except ImportError as exc:
            raise UsageError(f"--foxglove needs {FOXGLOVE_EXTRA_HINT}") from exc
        if not is_loopback(address.host):
            log.warning(
                "--foxglove %s: listening beyond loopback, without authentication: anyone who "
                "reaches this address sees the drive's data (they cannot command it)",
                address,
            )
        self._context: Any = foxglove.Context()
        try:
            self._server: Any = foxglove.start_server(
                name=f"{name} (mecanum-drive {__version__})",
                host=address.host,
                port=address.port,
                capabilities=[],  # no client publishing, services, parameters
                context=self._context,
            )
        except Exception as exc:  # foxglove-sdk raises its own error types on bind failures
            raise UsageError(f"--foxglove: cannot listen on {address}: {exc}") from exc
        self.address = ListenAddress(address.host, int(self._server.port), address.host_given)
        self._channels: dict[str, Any] = {}
        for channel in channels:
            self._channels[channel.topic] = foxglove.Channel(
                channel.topic,
                schema=foxglove.Schema(
                    name=channel.type_name,
                    encoding="ros2msg",
                    data=schema_text(channel.type_name).encode(),
                ),
                message_encoding="cdr",
                context=self._context,
            )
        self._closed = False

    @property
    def port(self) -> int:
        """The port listened on (the chosen one when asked for 0)."""
        return self.address.port

    def write(self, channel: Channel, data: bytes, stamp_ns: int) -> None:
        """Hand one message (CDR) to the subscribed clients, if any."""
        self._channels[channel.topic].log(data, log_time=stamp_ns)

    def close(self) -> None:
        """Stop the server.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        for foxglove_channel in self._channels.values():
            foxglove_channel.close()
        self._server.stop()
