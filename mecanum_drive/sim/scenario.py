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
its key path (``events[1].ground_fraction``), the bad value and what was expected, as for the
robot configuration.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from mecanum_drive.config import Bounds, load_yaml_text
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import ConfigError, ConfigIssue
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


_TOP_KEYS = ("name", "description", "events")
_NO_VALUE = object()


def parse_scenario(data: object, source: str = "scenario") -> Scenario:
    """Validate already-loaded YAML data into a :class:`Scenario`.

    :raises ConfigError: listing every problem found.
    """
    issues: list[ConfigIssue] = []

    def fail(path: str, message: str) -> None:
        issues.append(ConfigIssue(path, message))

    if not isinstance(data, Mapping):
        raise ConfigError(
            [ConfigIssue("<top>", f"got {_describe(data)}, expected a mapping")], source
        )
    _unknown_keys(data, _TOP_KEYS, "", fail)
    name = data.get("name", "scenario")
    if not isinstance(name, str) or not name.strip():
        fail("name", f"got {_describe(name)}, expected a non-empty string")
    description = data.get("description", "")
    if not isinstance(description, str):
        fail("description", f"got {_describe(description)}, expected a string")
    raw_events = data.get("events")
    events: list[ScenarioEvent] = []
    if not isinstance(raw_events, list):
        fail("events", f"got {_describe(raw_events)}, expected a list of events")
        raw_events = []
    for index, raw in enumerate(raw_events):
        events.extend(parse_fault_event(raw, f"events[{index}]", fail))
    if issues:
        raise ConfigError(issues, source)
    events.sort(key=lambda e: e.at_s)  # stable: same-time events keep file order
    return Scenario(events=tuple(events), name=str(name), description=str(description))


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file.

    :raises ConfigError: the file is missing, unreadable, not YAML, or invalid.
    """
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(
            [ConfigIssue("<file>", f"cannot read: {exc.strerror or exc}")], str(file)
        ) from exc
    return parse_scenario(load_yaml_text(text, str(file)), str(file))


def parse_fault_event(
    raw: object,
    path: str,
    fail: typing.Callable[[str, str], None],
    *,
    time_key: str = "at_s",
    time_default: float | None = None,
    extra_keys: tuple[str, ...] = (),
) -> list[ScenarioEvent]:
    """Validate one event mapping (``fault``, ``wheel`` and the fault's fields, plus a time).

    The time is read from ``time_key`` (a finite number >= 0), required unless ``time_default``
    is given; ``extra_keys`` are allowed and ignored (the caller reads them).  Problems go to
    ``fail(key_path, message)``, keys prefixed with ``path`` (empty: bare keys).  One event per
    wheel (``wheel: all`` gives four); none when anything is wrong.
    """

    def key(name: str) -> str:
        return f"{path}.{name}" if path else name

    if not isinstance(raw, Mapping):
        fail(path or "<top>", f"got {_describe(raw)}, expected a mapping with fault, wheel, ...")
        return []
    at_s = raw.get(time_key, _NO_VALUE)
    ok = True
    if at_s is _NO_VALUE and time_default is not None:
        at_s = time_default
    if at_s is _NO_VALUE:
        fail(key(time_key), "missing required key (a number >= 0, seconds after the start)")
        ok = False
    elif (
        isinstance(at_s, bool)
        or not isinstance(at_s, int | float)
        or not math.isfinite(at_s)
        or at_s < 0
    ):
        fail(key(time_key), f"got {_describe(at_s)}, expected a finite number >= 0")
        ok = False
    kind = raw.get("fault", _NO_VALUE)
    if kind is _NO_VALUE:
        fail(key("fault"), f"missing required key (one of {', '.join(FAULT_TYPES)})")
        return []
    if not isinstance(kind, str) or kind not in FAULT_TYPES:
        close = difflib.get_close_matches(str(kind), list(FAULT_TYPES), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        fail(
            key("fault"),
            f"got {_describe(kind)}, expected one of {', '.join(FAULT_TYPES)}{hint}",
        )
        return []
    cls = FAULT_TYPES[kind]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    _unknown_keys(raw, (time_key, "fault", *extra_keys, *fields), path, fail)
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    wheels: list[Wheel] = []
    for name, fld in fields.items():
        sub = key(name)
        if name == "wheel":
            wheels = _parse_wheels(raw.get("wheel", _NO_VALUE), sub, fail)
            ok = ok and bool(wheels)
            continue
        if name in raw:
            value = _parse_value(hints[name], raw[name], sub, fld, fail)
        elif fld.default is not dataclasses.MISSING:
            value = fld.default
        else:
            fail(sub, f"missing required key ({_expected(hints[name], fld)})")
            value = _NO_VALUE
        if value is _NO_VALUE:
            ok = False
        else:
            values[name] = value
    if not ok:
        return []
    assert isinstance(at_s, int | float)
    return [ScenarioEvent(float(at_s), cls(wheel=w, **values)) for w in wheels]


def _parse_wheels(raw: object, path: str, fail: typing.Callable[[str, str], None]) -> list[Wheel]:
    names = [w.value for w in WHEEL_ORDER]
    if raw is _NO_VALUE:
        fail(path, f"missing required key (one of {', '.join(names)}, all)")
        return []
    if raw == "all":
        return list(WHEEL_ORDER)
    if isinstance(raw, str) and raw in names:
        return [Wheel(raw)]
    close = difflib.get_close_matches(str(raw), [*names, "all"], n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    fail(path, f"got {_describe(raw)}, expected one of {', '.join(names)}, all{hint}")
    return []


def _parse_value(
    tp: Any,
    raw: object,
    path: str,
    fld: dataclasses.Field[Any],
    fail: typing.Callable[[str, str], None],
) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if raw is None:
            return None
        return _parse_value(non_none[0], raw, path, fld, fail)
    if origin is Literal:
        if isinstance(raw, str) and raw in args:
            return raw
        fail(path, f"got {_describe(raw)}, expected one of {', '.join(map(str, args))}")
        return _NO_VALUE
    if tp in (int, float):
        bounds: Bounds = fld.metadata.get("bounds", Bounds())
        if (
            isinstance(raw, bool)
            or not isinstance(raw, int | float)
            or (tp is int and not isinstance(raw, int))
            or not math.isfinite(raw)
            or not bounds.holds(raw)
        ):
            fail(path, f"got {_describe(raw)}, expected {_expected(tp, fld)}")
            return _NO_VALUE
        return tp(raw)
    raise TypeError(f"unsupported scenario field type {tp!r}")  # schema bug, not user input


def _unknown_keys(
    data: Mapping[Any, Any],
    allowed: tuple[str, ...],
    path: str,
    fail: typing.Callable[[str, str], None],
) -> None:
    for key in data:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), list(allowed), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            where = f"{path}.{key}" if path else str(key)
            fail(where, f"unknown key{hint} (allowed: {', '.join(allowed)})")


def _expected(tp: Any, fld: dataclasses.Field[Any]) -> str:
    nullable = ""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        nullable = " or null"
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
    if typing.get_origin(tp) is Literal:
        return "one of " + ", ".join(map(str, typing.get_args(tp))) + nullable
    bounds: Bounds = fld.metadata.get("bounds", Bounds())
    rng = bounds.describe()
    base = "an integer" if tp is int else "a number"
    return f"{base}{' ' + rng if rng else ''}{nullable}"


def _describe(value: object) -> str:
    if value is _NO_VALUE:
        return "nothing"
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(value).__name__})"
