"""Scenario files: a YAML timeline of faults to inject, validated once at the edge.

Format (docs/sim.md, "Scenario files")::

    name: encoder-dies                 # optional
    description: free text             # optional
    events:
      - at_s: 1.0                      # seconds after the simulation starts
        fault: freeze_encoder          # a key of FAULT_TYPES
        wheel: front_left              # a wheel name, or "all" for one event per wheel
        duration_s: 0.5                # the fault type's own fields follow
      - {at_s: 2.0, fault: reboot, wheel: rear_right, downtime_s: 0.2}

Every problem is reported together in one :class:`~mecanum_drive.errors.ConfigError`, each with
its key path (``events[1].ground_fraction``), the bad value and what was expected: the events are
read by the same layer as the robot configuration (:mod:`mecanum_drive.schema`), the fault
classes of :mod:`mecanum_drive.sim.faults` being their schema.  The simulator's control socket
reads its ``inject`` requests with :func:`parse_fault_event` too (``after_s`` for ``at_s``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from mecanum_drive.config import load_yaml_file
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import ConfigError, ConfigIssue
from mecanum_drive.schema import bounded, parse, spec
from mecanum_drive.sim.faults import FAULT_TYPES, Fault


@dataclass(frozen=True, slots=True)
class ScenarioEvent:
    """One fault on the timeline, ``at_s`` seconds after the simulation starts."""

    at_s: float
    fault: Fault


@dataclass(frozen=True, slots=True)
class Scenario:
    """A named timeline of faults, in time order."""

    events: tuple[ScenarioEvent, ...]
    name: str = "scenario"
    description: str = ""


@dataclass(frozen=True, slots=True)
class _ScenarioKeys:
    """The top level of a scenario file (each event is read by :func:`parse_fault_event`)."""

    events: tuple[object, ...]
    name: str = "scenario"
    description: str = spec("", blank_ok=True)


@dataclass(frozen=True, slots=True, kw_only=True)
class EventKeys:
    """The keys of an event besides its fault's own fields (those of a :data:`FAULT_TYPES`
    class, ``wheel`` excepted: ``all`` makes one event per wheel)."""

    fault: str = spec(choices=FAULT_TYPES)
    wheel: Wheel | Literal["all"]

    @property
    def delay_s(self) -> float:
        """When the fault applies, s (from the start of the simulation, or from now)."""
        raise NotImplementedError


@dataclass(frozen=True, slots=True, kw_only=True)
class ScheduledEventKeys(EventKeys):
    """A scenario file's event: ``at_s`` seconds after the simulation starts."""

    at_s: float = bounded(ge=0.0)

    @property
    def delay_s(self) -> float:
        return self.at_s


@dataclass(frozen=True, slots=True, kw_only=True)
class DelayedEventKeys(EventKeys):
    """A control request's event: ``after_s`` seconds from now (default: at once)."""

    after_s: float = bounded(0.0, ge=0.0)

    @property
    def delay_s(self) -> float:
        return self.after_s


def parse_scenario(data: object, source: str = "scenario") -> Scenario:
    """Validate already-loaded YAML data into a :class:`Scenario`.

    :raises ConfigError: listing every problem found.
    """
    top = parse(_ScenarioKeys, data)
    issues = list(top.issues)
    events: list[ScenarioEvent] = []
    raw_events = data.get("events") if isinstance(data, Mapping) else None
    if isinstance(raw_events, list):  # even when the name is bad: every problem at once
        for index, raw in enumerate(raw_events):
            parsed, problems = parse_fault_event(raw, f"events[{index}]")
            events.extend(parsed)
            issues.extend(problems)
    if issues or top.value is None:
        raise ConfigError(issues, source)
    events.sort(key=lambda e: e.at_s)  # stable: same-time events keep file order
    return Scenario(events=tuple(events), name=top.value.name, description=top.value.description)


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file.

    :raises ConfigError: the file is missing, unreadable, not UTF-8, not YAML, or invalid.
    """
    return parse_scenario(load_yaml_file(path), str(path))


def parse_fault_event(
    raw: object,
    path: str = "",
    *,
    keys: type[EventKeys] = ScheduledEventKeys,
    shared: Collection[str] = (),
) -> tuple[tuple[ScenarioEvent, ...], tuple[ConfigIssue, ...]]:
    """Validate one event mapping: ``fault``, ``wheel``, the time key of ``keys`` and the
    fault's own fields.

    :param path: key path of the event (``events[1]``; empty: bare keys).
    :param keys: the keys besides the fault's fields (:class:`ScheduledEventKeys`: ``at_s``,
        :class:`DelayedEventKeys`: ``after_s``).
    :param shared: further keys of the mapping that the caller reads (allowed, not read).
    :returns: one event per wheel (``wheel: all`` gives four) and no issue, or no event and
        every issue: a bad ``fault`` does not hide a bad ``wheel`` or time.
    """
    head = parse(keys, raw, path=path, strict=False)
    issues = list(head.issues)
    kind = raw.get("fault") if isinstance(raw, Mapping) else None
    cls = FAULT_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:  # reported by the head; which keys the fault takes is unknown
        return (), tuple(issues)
    head_keys = [f.name for f in dataclasses.fields(keys)]
    # The wheel is read by the head (it may be "all"); the fault is parsed for one stand-in
    # wheel and copied to each.
    body = parse(cls, raw, path=path, given={"wheel": WHEEL_ORDER[0]}, shared=[*shared, *head_keys])
    issues.extend(body.issues)
    if issues or head.value is None or body.value is None:
        return (), tuple(issues)
    wheel = head.value.wheel
    wheels = WHEEL_ORDER if wheel == "all" else (Wheel(wheel),)
    fault = body.value
    return tuple(
        ScenarioEvent(head.value.delay_s, dataclasses.replace(fault, wheel=w)) for w in wheels
    ), ()
