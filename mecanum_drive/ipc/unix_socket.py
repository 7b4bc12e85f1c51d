"""What is at a Unix socket path: nothing, a stale socket file, a live server, something else.

The daemon's API socket and the simulator's control socket both replace a socket file left by a
process that died, and refuse to take over one where a server still listens.
"""

from __future__ import annotations

import enum
import errno
import os
import socket
import stat

#: How long the probe waits for a connection, s.
PROBE_TIMEOUT_S = 0.5


class SocketFileState(enum.Enum):
    ABSENT = "absent"
    STALE = "stale"  # a socket file nobody listens on: safe to remove
    LIVE = "live"  # a server accepts connections there
    NOT_SOCKET = "not a socket"


def socket_file_state(path: str) -> SocketFileState:
    """Probe ``path`` with a SOCK_SEQPACKET connection attempt.

    :raises OSError: the probe failed for another reason than nobody listening.
    """
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return SocketFileState.ABSENT
    if not stat.S_ISSOCK(mode):
        return SocketFileState.NOT_SOCKET
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_CLOEXEC)
    probe.settimeout(PROBE_TIMEOUT_S)
    try:
        probe.connect(path)
    except OSError as exc:
        # ECONNREFUSED: nobody listens; EPROTOTYPE: a socket of another type, also dead to us.
        if exc.errno in (errno.ECONNREFUSED, errno.ENOENT, errno.EPROTOTYPE):
            return SocketFileState.STALE
        raise
    finally:
        probe.close()
    return SocketFileState.LIVE
