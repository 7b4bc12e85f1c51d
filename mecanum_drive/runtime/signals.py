"""Signals as a request to stop: a flag and a self-pipe, for every long-running command.

The handler does nothing but async-signal-safe work in Python's sense: it appends the signal
number to a list, sets a plain attribute and writes one byte to a non-blocking pipe.  It never
takes a lock: Python runs a handler in the main thread between two bytecodes, so a handler that
takes a lock the interrupted main thread holds (``threading.Event.set`` while the main thread is
inside ``Event.wait``, a logging handler's lock, a queue's) deadlocks.  The pipe wakes a main
thread that sleeps in :meth:`ExitRequest.wait` (``select``) at once.

Handlers can only be installed from the main thread; elsewhere (a test that runs the daemon in
a thread) :meth:`ExitRequest.capture` installs nothing and the request still works from code.
The previous handlers come back when the ``with`` block ends (uvicorn does the same).

Used by the daemon (``run``), ``sim``, ``monitor`` and the jog.  SIGHUP is a request to stop
as well: the terminal or the SSH link closed, and the default action (die at once) would skip
the safe shutdown (zero commands, DISARM, the socket file removed).
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import threading
from collections.abc import Iterator, Sequence
from types import FrameType

#: The signals that ask a long-running command to stop.
STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class ExitRequest:
    """A request to stop, set by a signal or by code; read like a :class:`threading.Event`.

    Unlike an ``Event`` it takes no lock, so a signal handler may set it.

    :param signals: the signals :meth:`capture` turns into the request.
    """

    def __init__(self, signals: Sequence[signal.Signals] = STOP_SIGNALS) -> None:
        self.signals: tuple[signal.Signals, ...] = tuple(signals)
        #: Every signal received, in order (a burst may hold many).
        self.received: list[int] = []
        self._set = False
        # Created by the first wait() (most users never sleep on it), closed by close().
        self._pipe: tuple[int, int] | None = None

    def is_set(self) -> bool:
        """True once a signal or :meth:`set` asked to stop."""
        return self._set

    @property
    def first_signal(self) -> int | None:
        """The first signal received, or None (a stop by code, or none yet)."""
        return self.received[0] if self.received else None

    def set(self, signum: int | None = None) -> None:
        """Ask to stop; async-signal-safe (no lock, at most one ``write``), any thread.

        :param signum: the signal that asked, if any (recorded in :attr:`received`).
        """
        if signum is not None:
            self.received.append(signum)
        self._set = True
        pipe = self._pipe
        if pipe is not None:
            with contextlib.suppress(OSError):  # a full pipe already wakes the sleeper
                os.write(pipe[1], b"\0")

    def wait(self, timeout_s: float) -> bool:
        """Sleep up to ``timeout_s``, woken early by :meth:`set`; return :meth:`is_set`."""
        if self._pipe is None:
            self._pipe = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        # Checked after the pipe exists: a set() before this line is seen here, one after it
        # writes to the pipe; no wake-up is lost between the two.
        if not self._set:
            read_fd = self._pipe[0]
            select.select([read_fd], [], [], max(0.0, timeout_s))
            with contextlib.suppress(OSError):
                os.read(read_fd, 64)
        return self._set

    def close(self) -> None:
        """Close the pipe (a later :meth:`wait` opens a new one)."""
        pipe, self._pipe = self._pipe, None
        if pipe is not None:
            for fd in pipe:
                with contextlib.suppress(OSError):
                    os.close(fd)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        del frame
        self.set(signum)

    @contextlib.contextmanager
    def capture(self) -> Iterator[ExitRequest]:
        """Turn :attr:`signals` into the request inside the ``with`` block (main thread only);
        the previous handlers come back, and the pipe is closed, when it ends."""
        if threading.current_thread() is not threading.main_thread():
            try:
                yield self  # signal.signal() works in the main thread only
            finally:
                self.close()
            return
        previous = {sig: signal.signal(sig, self._handle) for sig in self.signals}
        try:
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            self.close()


def signal_name(signum: int) -> str:
    """``SIGTERM`` for 15; the number for a signal Python has no name for."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return str(signum)
