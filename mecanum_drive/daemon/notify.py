"""systemd's ``sd_notify`` protocol without libsystemd: datagrams to ``$NOTIFY_SOCKET``.

The protocol (sd_notify(3)): newline-separated ``KEY=VALUE`` assignments in one datagram to the
AF_UNIX socket named by ``$NOTIFY_SOCKET``; a name starting with ``@`` is in the abstract
namespace (the ``@`` becomes a NUL byte).  ``READY=1`` ends the start-up of a ``Type=notify``
unit, ``STATUS=`` is shown by ``systemctl status``, ``WATCHDOG=1`` pets the watchdog that
``WatchdogSec=`` arms (systemd passes ``WATCHDOG_USEC`` and ``WATCHDOG_PID``), ``STOPPING=1``
announces the shutdown.

Without ``$NOTIFY_SOCKET`` (not under systemd) every call is a cheap no-op.  A failed send is
logged once and counted; it never raises: the drive must not stop because systemd is busy.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

log = logging.getLogger(__name__)


def notify_address(value: str) -> str | bytes:
    """The socket address named by a ``$NOTIFY_SOCKET`` value ('@name': abstract namespace)."""
    if value.startswith("@"):
        return b"\0" + os.fsencode(value[1:])
    return value


def watchdog_interval_s(
    environ: Mapping[str, str] | None = None, pid: int | None = None
) -> float | None:
    """The watchdog timeout systemd set for this process, s (None: no watchdog).

    ``WATCHDOG_USEC`` applies only when ``WATCHDOG_PID`` is unset or names this process.
    """
    env = os.environ if environ is None else environ
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    wd_pid = env.get("WATCHDOG_PID")
    if wd_pid and wd_pid.strip() != str(os.getpid() if pid is None else pid):
        return None
    try:
        value = int(usec)
    except ValueError:
        log.warning("ignoring WATCHDOG_USEC=%r: not an integer", usec)
        return None
    return value / 1e6 if value > 0 else None


class SystemdNotifier:
    """Sends ``sd_notify`` datagrams (see the module docstring).

    :param address: the ``$NOTIFY_SOCKET`` value; default: the environment's (None: disabled).
    """

    def __init__(self, address: str | None = None, *, from_environment: bool = True) -> None:
        if address is None and from_environment:
            address = os.environ.get("NOTIFY_SOCKET") or None
        self._address = None if not address else notify_address(address)
        self._sock: socket.socket | None = None
        self.sent = 0
        self.failures = 0
        self._warned = False

    @property
    def enabled(self) -> bool:
        """True when there is a socket to notify."""
        return self._address is not None

    def notify(self, **fields: str | int) -> bool:
        """Send ``KEY=VALUE`` lines (keyword names are the keys); True if sent."""
        return self.send("\n".join(f"{key}={value}" for key, value in fields.items()))

    def send(self, text: str) -> bool:
        """Send one raw datagram; True if sent (False: disabled or failed, counted)."""
        if self._address is None:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            self._sock.sendto(text.encode("utf-8"), self._address)
        except OSError as exc:
            self.failures += 1
            if not self._warned:
                self._warned = True
                log.warning(
                    "systemd notification failed (%s); further failures are only counted", exc
                )
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        """``READY=1`` (and a STATUS line)."""
        if status is None:
            return self.notify(READY=1)
        return self.notify(READY=1, STATUS=_one_line(status))

    def status(self, text: str) -> bool:
        """``STATUS=text`` (one line)."""
        return self.notify(STATUS=_one_line(text))

    def watchdog(self) -> bool:
        """``WATCHDOG=1``."""
        return self.notify(WATCHDOG=1)

    def stopping(self, status: str | None = None) -> bool:
        """``STOPPING=1`` (and a STATUS line)."""
        if status is None:
            return self.notify(STOPPING=1)
        return self.notify(STOPPING=1, STATUS=_one_line(status))

    def close(self) -> None:
        """Close the datagram socket."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _one_line(text: str) -> str:
    return " ".join(text.split())[:400]
