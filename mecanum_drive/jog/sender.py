"""The jog's sender thread: the current twist to the drive at a steady rate, and the commands.

Holding a key must never let the drive's ``control.cmd_timeout_s`` trip, so the twist is re-sent
every ``1 / send_hz`` on absolute deadlines, whatever the keyboard and the screen do.  The
thread also wakes at once when the twist changes (:meth:`CommandSender.kick`) and exactly when
the deadman lapses, so a stop never waits for the next tick.  Commands (arm, e-stop, ...) are
queued by the UI thread and run here, before the next twist: one thread owns the link, and the
UI never blocks on it.

Nothing here raises: a failed send or command is counted and kept for the screen.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from mecanum_drive.core.se2 import Twist
from mecanum_drive.jog.session import DriveSession, SessionError

log = logging.getLogger(__name__)

#: ``now_s -> (twist, next change time or None)``: the twist to send, read under the UI's lock.
TwistSource = Callable[[float], tuple[Twist, float | None]]


@dataclass(frozen=True, slots=True)
class SenderStats:
    """What the sender did: sends, failed sends, the last failures, the last twist sent."""

    sends: int
    send_errors: int
    send_error: str | None
    command_error: str | None
    last_twist: Twist


class CommandSender:
    """Sends the twist of ``source`` to ``session`` at ``send_hz`` in a thread of its own.

    :param session: the drive (this thread is its only user while it runs).
    :param source: the twist to send now, and when it changes next (the deadman's lapse).
    :param send_hz: re-send rate, Hz.
    :param clock: monotonic seconds.
    """

    def __init__(
        self,
        session: DriveSession,
        source: TwistSource,
        send_hz: float,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._session = session
        self._source = source
        self._period_s = 1.0 / send_hz
        self._clock = clock
        self._wake = threading.Event()
        self._running = threading.Event()
        self._commands: queue.SimpleQueue[tuple[str, Callable[[], None]]] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._sends = 0
        self._send_errors = 0
        self._send_error: str | None = None
        self._command_error: str | None = None
        self._last_twist = Twist.zero()

    def start(self) -> None:
        """Start the thread."""
        self._running.set()
        self._thread = threading.Thread(target=self._main, name="jog-sender", daemon=True)
        self._thread.start()

    def kick(self) -> None:
        """Send now (the twist changed)."""
        self._wake.set()

    def submit(self, name: str, command: Callable[[], None]) -> None:
        """Run ``command`` in the sender thread before the next twist (``name`` for errors)."""
        self._commands.put((name, command))
        self._wake.set()

    def stats(self) -> SenderStats:
        """Counters and the last errors (any thread)."""
        with self._lock:
            return SenderStats(
                self._sends,
                self._send_errors,
                self._send_error,
                self._command_error,
                self._last_twist,
            )

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (after it ran the queued commands).  The caller sends the final zero."""
        self._running.clear()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                log.error("jog sender did not stop within %g s", timeout_s)
                return
        self._drain_commands()  # what was queued last (an e-stop) still goes out

    def send(self, twist: Twist) -> bool:
        """Send ``twist`` now from the calling thread; True when it went out."""
        try:
            self._session.set_twist(twist)
        except SessionError as exc:
            with self._lock:
                self._send_errors += 1
                self._send_error = str(exc)
            return False
        with self._lock:
            self._sends += 1
            self._send_error = None
            self._last_twist = twist
        return True

    def run_command(self, name: str, command: Callable[[], None]) -> bool:
        """Run ``command`` now from the calling thread; True when it succeeded."""
        try:
            command()
        except SessionError as exc:
            with self._lock:
                self._command_error = f"{name}: {exc}"
            return False
        with self._lock:
            self._command_error = None
        return True

    def _drain_commands(self) -> None:
        while True:
            try:
                name, command = self._commands.get_nowait()
            except queue.Empty:
                return
            self.run_command(name, command)

    def _main(self) -> None:
        deadline = self._clock()
        while self._running.is_set():
            self._drain_commands()
            now = self._clock()
            twist, change_s = self._source(now)
            self.send(twist)
            if now >= deadline:
                deadline += self._period_s
                if deadline <= now:  # fell behind: re-align, never burst
                    deadline = now + self._period_s
            wake = (
                deadline if change_s is None or change_s <= now else min(deadline, change_s + 1e-4)
            )
            self._wake.wait(max(0.0, wake - self._clock()))
            self._wake.clear()
        self._drain_commands()
