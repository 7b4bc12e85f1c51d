"""The jog's status thread: the drive's latest status, fetched at a steady rate off the UI thread.

The screen reads :meth:`StatusPoller.latest` (never blocking); a slow or dead link delays only
this thread, and shows up as an old status or an error on the screen.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mecanum_drive.jog.session import DriveSession, SessionError


@dataclass(frozen=True, slots=True)
class StatusSample:
    """A status and the monotonic time it was received (None: none yet), or the last error."""

    status: dict[str, Any] | None
    stamp_s: float | None
    error: str | None


class StatusPoller:
    """Calls ``session.status()`` every ``1 / rate_hz`` in a thread of its own.

    :param session: the drive (this thread is the only caller of its ``status``).
    :param rate_hz: polling rate, Hz.
    :param clock: monotonic seconds.
    """

    def __init__(
        self,
        session: DriveSession,
        rate_hz: float,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._session = session
        self._period_s = 1.0 / rate_hz
        self._clock = clock
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._latest = StatusSample(None, None, None)

    def start(self) -> None:
        """Start the thread."""
        self._thread = threading.Thread(target=self._main, name="jog-status", daemon=True)
        self._thread.start()

    def latest(self) -> StatusSample:
        """The newest status (any thread, never blocks on the link)."""
        with self._lock:
            return self._latest

    def poll_once(self) -> None:
        """Fetch one status now (the thread's body; tests call it directly)."""
        try:
            status = self._session.status()
        except SessionError as exc:
            with self._lock:
                self._latest = StatusSample(self._latest.status, self._latest.stamp_s, str(exc))
            return
        with self._lock:
            self._latest = StatusSample(status, self._clock(), None)

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def _main(self) -> None:
        deadline = self._clock()
        while not self._stop.is_set():
            self.poll_once()
            deadline += self._period_s
            now = self._clock()
            if deadline <= now:
                deadline = now + self._period_s
            self._stop.wait(deadline - now)
