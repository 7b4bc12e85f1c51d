"""Exceptions raised by mecanum_drive.

Hierarchy::

    MecanumDriveError
    ├── UsageError (ValueError)            a bad command-line argument found after parsing (exit 2)
    ├── ConfigError (ValueError)           invalid configuration; lists every problem found
    ├── KinematicsError (ValueError)
    │   └── SingularLayoutError            wheel layout cannot produce every planar twist
    ├── SetpointError (ValueError)         a twist setpoint that must not reach the wheels
    ├── DriveError (RuntimeError)          a runtime fault of the bus or control loop
    ├── DriveClientError                   the daemon refused a request (api/client.py; code, field)
    └── RequestError (ValueError)          a malformed socket request (api/protocol.py)

Errors from foreign libraries are wrapped at the boundary with ``raise ... from exc``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


class MecanumDriveError(Exception):
    """Base class of every error raised by mecanum_drive."""


class UsageError(MecanumDriveError, ValueError):
    """A command-line argument that parsed but cannot be used: a missing or unreadable input
    file, an output path that cannot be written.  The message names the option or argument."""


@dataclass(frozen=True, slots=True)
class ConfigIssue:
    """One problem in a configuration: where, what was found, what was expected."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


class ConfigError(MecanumDriveError, ValueError):
    """A configuration is invalid.  ``issues`` holds every problem found, not just the first."""

    def __init__(self, issues: Sequence[ConfigIssue], source: str = "configuration") -> None:
        self.issues: tuple[ConfigIssue, ...] = tuple(issues)
        self.source = source
        lines = "\n".join(f"  {issue}" for issue in self.issues)
        count = len(self.issues)
        super().__init__(f"{source}: {count} problem{'s' if count != 1 else ''}:\n{lines}")


class KinematicsError(MecanumDriveError, ValueError):
    """Invalid input to the kinematic model."""


class SingularLayoutError(KinematicsError):
    """The wheel layout cannot realise every planar twist (rank of T below 3)."""


class SetpointError(MecanumDriveError, ValueError):
    """A twist setpoint that must not reach the wheels (NaN, infinite, or out of limits)."""

    def __init__(self, field: str, value: float, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field}={value!r}: {reason}")


class DriveError(MecanumDriveError, RuntimeError):
    """A runtime fault of the bus or the control loop."""
