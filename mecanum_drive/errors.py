"""Exceptions raised by mecanum_drive.

Hierarchy::

    MecanumDriveError
    ├── UsageError (ValueError)            a bad command-line argument found after parsing (exit 2)
    ├── ConfigError (ValueError)           invalid configuration; lists every problem found
    │                                      (each a ConfigIssue with its IssueKind)
    ├── KinematicsError (ValueError)
    │   └── SingularLayoutError            wheel layout cannot produce every planar twist
    ├── SetpointError (ValueError)         a twist setpoint that must not reach the wheels
    ├── DriveError (RuntimeError)          a runtime fault of the bus or control loop
    ├── DriveClientError                   the daemon refused a request (api/client.py; code, field)
    └── RequestError (ValueError)          a malformed socket request (api/protocol.py)

Errors from foreign libraries are wrapped at the boundary with ``raise ... from exc``.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass, field


class MecanumDriveError(Exception):
    """Base class of every error raised by mecanum_drive."""


class UsageError(MecanumDriveError, ValueError):
    """A command-line argument that parsed but cannot be used: a missing or unreadable input
    file, an output path that cannot be written.  The message names the option or argument."""


class IssueKind(enum.StrEnum):
    """What is wrong with a value, for a program to act on (the socket API maps each to its
    error code); the issue's message says it for a person."""

    UNKNOWN_KEY = "unknown_key"  # a key the schema does not take
    MISSING = "missing"  # a required key is absent (or null, where null means absent)
    WRONG_TYPE = "wrong_type"  # e.g. a string or a boolean where a number belongs
    NOT_FINITE = "not_finite"  # NaN or an infinity
    OUT_OF_RANGE = "out_of_range"  # a number outside its bounds, a string or list too long
    INVALID_VALUE = "invalid_value"  # the right type, not an allowed value (an unknown name)
    UNSUPPORTED = "unsupported"  # a well-formed value this reader does not support (a version)
    UNAVAILABLE = "unavailable"  # a valid value that is not offered here (a topic, a mode)
    CONFLICT = "conflict"  # valid alone, inconsistent with another value (a cross-field rule)


@dataclass(frozen=True, slots=True)
class ConfigIssue:
    """One problem in a configuration: where, what was found, what was expected.

    :param path: the key path (``geometry.wheel_radius_m``, ``events[1].at_s``, ``topics[0]``),
        ``<top>`` for the document itself, empty for the source as a whole (an unreadable file).
    :param message: the whole problem for a person: the bad value and what was expected.
    :param kind: the problem for a program.
    :param value: the bad value as found (None where there is none, e.g. a missing key).
    :param expected: what was expected, e.g. ``a number > 0 and <= 1`` (empty: see the message).
    """

    path: str
    message: str
    kind: IssueKind = IssueKind.INVALID_VALUE
    # Not compared: a bad value may be unhashable (a list), and the message already shows it.
    value: object = field(default=None, compare=False)
    expected: str = ""

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message


class ConfigError(MecanumDriveError, ValueError):
    """A configuration is invalid.  ``issues`` holds every problem found, not just the first.

    One problem reads as one line (``robot.yaml: byte 15 (line 2): not UTF-8 ...``), several as
    a count followed by one indented line each.
    """

    def __init__(self, issues: Sequence[ConfigIssue], source: str = "configuration") -> None:
        self.issues: tuple[ConfigIssue, ...] = tuple(issues)
        self.source = source
        count = len(self.issues)
        if count == 1:
            super().__init__(f"{source}: {self.issues[0]}")
            return
        lines = "\n".join(f"  {issue}" for issue in self.issues)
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
