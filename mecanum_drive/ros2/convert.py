"""Plain data (:mod:`mecanum_drive.telemetry.messages`' dicts) into rclpy messages.

One generic copy, driven by each message class's own field table (rosidl's ``SLOT_TYPES``): a
dict fills a nested message, a list of dicts becomes a sequence of that field's message type, a
``byte`` field takes an int, everything else is assigned as it is.  A key the message does not
have is an error (the mapping and the message definitions must agree: tests/ros2 checks it).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from functools import cache
from typing import Any


@cache
def _slot_types(cls: Any) -> dict[str, Any]:
    fields = cls.get_fields_and_field_types()
    return dict(zip(fields, cls.SLOT_TYPES, strict=True))


@cache
def _message_class(namespaces: tuple[str, ...], name: str) -> type:
    cls: type = getattr(importlib.import_module(".".join(namespaces)), name)
    return cls


def to_ros(cls: type, data: Mapping[str, Any]) -> Any:
    """A new ``cls`` message with the fields of ``data``.

    :raises KeyError: a key ``cls`` has no field for.
    """
    msg = cls()
    fill(msg, data)
    return msg


def fill(msg: Any, data: Mapping[str, Any]) -> None:
    """Set ``msg``'s fields from ``data`` (see the module docstring)."""
    cls: Any = type(msg)  # a rosidl message class (hashable, as every class)
    slots = _slot_types(cls)
    for key, value in data.items():
        slot = slots[key]
        if isinstance(value, Mapping):
            fill(getattr(msg, key), value)
            continue
        if isinstance(value, list) and value and isinstance(value[0], Mapping):
            element: Any = slot.value_type  # a sequence of messages: its element's type
            item_cls = _message_class(tuple(element.namespaces), element.name)
            setattr(msg, key, [to_ros(item_cls, item) for item in value])
        elif getattr(slot, "typename", None) in ("byte", "octet") and isinstance(value, int):
            setattr(msg, key, bytes([value]))
        else:
            setattr(msg, key, value)
