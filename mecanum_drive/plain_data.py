"""Plain data for JSON: the one conversion of the package's values, NaN-safe.

:func:`to_plain` turns a value into what :mod:`json` writes as it is (``dict`` with ``str`` keys,
``list``, ``str``, ``int``, finite ``float``, ``bool``, ``None``):

* a dataclass becomes a dict of its fields, in declaration order (as :func:`dataclasses.asdict`);
* a mapping keeps its order; its keys must be strings, integers (written as their decimal text,
  as :mod:`json` does) or enums;
* a tuple or a list becomes a list;
* a non-finite float (NaN, infinity) becomes ``None``: strict JSON has no such number;
* an enum becomes a string that reads the same in a log and on the wire: a string enum its
  value (``Wheel.FRONT_LEFT`` -> ``"front_left"``), a flag the list of its members' names
  (``["OVER_CURRENT", "ESTOP"]``, lowest bit first), any other enum its name
  (``BoardState.IDLE`` -> ``"IDLE"``);
* anything else (a set, bytes, a numpy array ...) raises :class:`TypeError` rather than being
  written in some form a reader cannot rely on.

:func:`dumps` is the compact strict JSON text of it.  Standard library only: the API client and
the control core's health snapshot both use it.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Mapping
from typing import Any

#: Field names per dataclass type (``dataclasses.fields`` builds a new tuple on every call).
_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def to_plain(value: object) -> Any:
    """``value`` as plain JSON-ready data (see the module docstring).

    :raises TypeError: a value (or a mapping key) of a type with no defined plain form.
    """
    # Exact types first: nearly every leaf is one of these, and the checks are cheap.
    kind = type(value)
    if kind is float:
        return value if math.isfinite(value) else None  # type: ignore[arg-type]
    if kind is str or kind is int or kind is bool or value is None:
        return value
    if kind is dict:
        return {_key(k): to_plain(v) for k, v in value.items()}  # type: ignore[attr-defined]
    if kind is list or kind is tuple:
        return [to_plain(v) for v in value]  # type: ignore[attr-defined]
    if isinstance(value, enum.Enum):  # before int and str: IntEnum and StrEnum are both
        return _enum(value)
    if isinstance(value, float):  # e.g. numpy.float64
        as_float = float(value)
        return as_float if math.isfinite(as_float) else None
    if isinstance(value, int):  # a subclass (bool has none)
        return int(value)
    if isinstance(value, str):
        return str.__str__(value)
    if isinstance(value, Mapping):
        return {_key(k): to_plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_plain(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        names = _FIELD_NAMES.get(kind)
        if names is None:
            names = _FIELD_NAMES[kind] = tuple(f.name for f in dataclasses.fields(value))
        return {name: to_plain(getattr(value, name)) for name in names}
    raise TypeError(f"no plain form for a {kind.__name__}: {value!r:.80}")


def dumps(value: object) -> str:
    """The compact, strict JSON text of :func:`to_plain` of ``value`` (ASCII, no NaN).

    :raises TypeError: as :func:`to_plain`.
    """
    return json.dumps(to_plain(value), separators=(",", ":"), allow_nan=False)


def _enum(member: enum.Enum) -> Any:
    if isinstance(member, enum.Flag):
        return [m.name for m in member]  # iterating a flag yields its canonical members
    if isinstance(member, str):
        return member.value
    return member.name


def _key(key: object) -> str:
    if type(key) is str:
        return key
    if isinstance(key, enum.Enum):
        if isinstance(key, enum.Flag):  # a list of names is no key
            raise TypeError(f"no plain form for a flag as a mapping key: {key!r:.80}")
        text: str = _enum(key)
        return text
    if isinstance(key, str):
        return str.__str__(key)
    if isinstance(key, int) and not isinstance(key, bool):
        return str(int(key))
    raise TypeError(f"no plain form for a mapping key of type {type(key).__name__}: {key!r:.80}")
