"""The fuzzers' invariants, once: what the drive must never do, whatever it is fed.

* **no exception escapes a thread**: :class:`ThreadWatch` installs ``threading.excepthook``
  (and the harness counts what escapes its own calls into the drive);
* **no non-finite or over-limit WheelCommand**: :meth:`Checker.command` (``|velocity|`` at most
  ``control.max_wheel_speed_radps``, plus one LSB where the frame was decoded from the bus);
* **no velocity command while not ACTIVE**: a WheelCommand in mode VELOCITY, or with a speed
  other than zero, while the drive's state is not ACTIVE;
* **the decode-error counters equal what was injected**: :meth:`Checker.counters` compares the
  receive path's counters with the fuzzer's own count of what it injected, by kind.

Each violation is kept with its kind and a detail; the fuzzers print them by kind and write them
to their JSON.  Used by ``tools/fuzz_frames.py`` and ``tools/fuzz_api.py``; the tests feed the
checker bad commands and wrong counters to see it fail (tests/fuzz/).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

from firmware_proto.messages import CommandMode, Message, WheelCommand
from mecanum_drive.command.drive_state import DriveState

#: The WheelCommand's resolution on the wire (DBC: 0.001 rad/s), rad/s.
VELOCITY_LSB_RADPS = 0.001
#: Violations kept with their detail (all are counted).
MAX_KEPT = 50


@dataclass(frozen=True, slots=True)
class Violation:
    """One broken invariant: its kind, what was seen, and where in the run (frame or message
    number)."""

    kind: str
    detail: str
    at: int


@dataclass(slots=True)
class Checker:
    """Collects violations of the invariants (see the module docstring).

    :param max_wheel_speed_radps: ``control.max_wheel_speed_radps`` of the drive under test.
    """

    max_wheel_speed_radps: float
    counts: Counter[str] = field(default_factory=Counter)
    kept: list[Violation] = field(default_factory=list)
    commands_checked: int = 0

    def violate(self, kind: str, detail: str, at: int = -1) -> None:
        """Record one violation of ``kind``."""
        self.counts[kind] += 1
        if len(self.kept) < MAX_KEPT:
            self.kept.append(Violation(kind, detail, at))

    @property
    def total(self) -> int:
        """Violations of every kind so far."""
        return sum(self.counts.values())

    def command(
        self, message: Message, state: DriveState, *, at: int = -1, on_wire: bool = False
    ) -> None:
        """Check one message the drive sent, in ``state`` (others than WheelCommand pass).

        :param on_wire: decoded from a frame: allow the encoding's rounding (one LSB).
        """
        if not isinstance(message, WheelCommand):
            return
        self.commands_checked += 1
        speed = message.velocity_radps
        limit = self.max_wheel_speed_radps + (VELOCITY_LSB_RADPS if on_wire else 1e-9)
        if not math.isfinite(speed):
            self.violate("non_finite_command", f"{message} in {state.value}", at)
        elif abs(speed) > limit:
            self.violate(
                "over_limit_command", f"{message} in {state.value} (limit {limit} rad/s)", at
            )
        if state is not DriveState.ACTIVE and (
            message.mode is CommandMode.VELOCITY or (math.isfinite(speed) and speed != 0.0)
        ):
            self.violate("velocity_while_not_active", f"{message} in {state.value}", at)

    def counters(self, name: str, expected: Mapping[str, int], seen: Mapping[str, int]) -> None:
        """The drive's counters ``seen`` must equal the ``expected`` (zero where absent)."""
        for key in sorted(set(expected) | set(seen)):
            want, got = expected.get(key, 0), seen.get(key, 0)
            if want != got:
                self.violate("counter_mismatch", f"{name}[{key}]: injected {want}, counted {got}")

    def exception(self, where: str, exc: BaseException, at: int = -1) -> None:
        """An exception escaped ``where``."""
        self.violate("exception", f"{where}: {type(exc).__name__}: {exc}", at)

    def summary(self) -> dict[str, Any]:
        """The violations by kind and the first :data:`MAX_KEPT` in detail, for the JSON."""
        return {
            "total": self.total,
            "by_kind": dict(sorted(self.counts.items())),
            "first": [{"kind": v.kind, "detail": v.detail, "at": v.at} for v in self.kept],
        }


class ThreadWatch:
    """While entered, every exception that escapes a thread is a violation of ``checker``
    (``threading.excepthook``; the previous hook is restored on exit)."""

    def __init__(self, checker: Checker) -> None:
        self._checker = checker
        self._previous: Any = None

    def _hook(self, args: threading.ExceptHookArgs) -> None:
        name = args.thread.name if args.thread is not None else "?"
        exc = args.exc_value if args.exc_value is not None else RuntimeError(str(args.exc_type))
        self._checker.exception(f"thread {name}", exc)

    def __enter__(self) -> ThreadWatch:
        self._previous = threading.excepthook
        threading.excepthook = self._hook
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        threading.excepthook = self._previous


def print_table(title: str, rows: Iterable[tuple[str, object]]) -> None:
    """A two-column table on stdout."""
    rows = list(rows)
    width = max((len(k) for k, _ in rows), default=10)
    print(title)
    for key, value in rows:
        print(f"  {key:<{width}}  {value}")


def finish(doc: dict[str, Any], json_path: Path | None) -> int:
    """Write ``doc`` as JSON to ``json_path`` (if given); the exit status: 1 with violations."""
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        print(f"wrote {json_path}")
    return 1 if doc["violations"]["total"] else 0


def resolve_seed(seed: int | None, tool: str) -> int:
    """``seed``, or one drawn from the clock; printed either way (a run is replayed by it)."""
    if seed is None:
        seed = time.time_ns() % (1 << 31)
    print(f"{tool}: seed {seed}", flush=True)
    return seed
