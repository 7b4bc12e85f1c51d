"""A child process of the HIL suite, with its output in files (used by conftest and tests)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from pathlib import Path


class LoggedProcess(subprocess.Popen[bytes]):
    """A child process whose stdout and stderr go to files, with a label for reports."""

    label: str
    stdout_path: Path
    stderr_path: Path

    def stderr_text(self) -> str:
        """Return what the child has written to stderr so far."""
        return self.stderr_path.read_text(errors="replace")

    def stdout_text(self) -> str:
        """Return what the child has written to stdout so far."""
        return self.stdout_path.read_text(errors="replace")


def stop_process(process: LoggedProcess, grace_s: float) -> None:
    """Terminate the child's process group, SIGKILL it after ``grace_s`` seconds, reap it."""
    if process.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    # Grandchildren left in the group after the leader exited.
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(process.pid, signal.SIGKILL)
