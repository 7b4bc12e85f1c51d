"""Rate-limited logging, so a fault that repeats every cycle cannot flood the log."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable


class ThrottledLogger:
    """Logs at most one record per ``interval_s``; says how many were suppressed in between."""

    def __init__(
        self,
        logger: logging.Logger,
        interval_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._logger = logger
        self._interval_s = interval_s
        self._clock = clock
        self._last_s: float | None = None
        self._suppressed = 0
        self._lock = threading.Lock()

    def _should_log(self) -> int | None:
        now = self._clock()
        with self._lock:
            if self._last_s is not None and now - self._last_s < self._interval_s:
                self._suppressed += 1
                return None
            self._last_s = now
            suppressed, self._suppressed = self._suppressed, 0
            return suppressed

    def _log(self, level: int, msg: str, args: tuple[object, ...], exc_info: bool) -> None:
        suppressed = self._should_log()
        if suppressed is None:
            return
        if suppressed:
            msg = f"{msg} (+{suppressed} similar suppressed)"
        self._logger.log(level, msg, *args, exc_info=exc_info)

    def warning(self, msg: str, *args: object) -> None:
        """Log a warning unless one was logged within the interval."""
        self._log(logging.WARNING, msg, args, exc_info=False)

    def error(self, msg: str, *args: object) -> None:
        """Log an error unless one was logged within the interval."""
        self._log(logging.ERROR, msg, args, exc_info=False)

    def exception(self, msg: str, *args: object) -> None:
        """Log an error with the current traceback unless one was logged within the interval."""
        self._log(logging.ERROR, msg, args, exc_info=True)
