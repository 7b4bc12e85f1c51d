"""One CDR encoder for the daemon's sinks: ROS-shaped plain data to the bytes of a ROS 2 message.

The encoders are mcap-ros2-support's, built from the schema text of
:mod:`~mecanum_drive.telemetry.schemas` (the same functions its ``mcap_ros2.writer.Writer``
uses; the package exports them from ``mcap_ros2._dynamic`` only, so that import is here and
nowhere else).  Each message is encoded once and the same bytes go to the MCAP file and to the
Foxglove live view.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from mecanum_drive.bus.mcap_frames import MCAP_EXTRA_HINT
from mecanum_drive.errors import UsageError
from mecanum_drive.telemetry.schemas import schema_text

Encoder = Callable[[Mapping[str, Any]], bytes]


class CdrEncoder:
    """Encoders by message type, built on first use.

    :raises UsageError: mcap-ros2-support is not installed (naming what to install).
    """

    def __init__(self) -> None:
        try:
            from mcap_ros2._dynamic import serialize_dynamic
        except ImportError as exc:
            raise UsageError(f"ROS 2 message encoding needs {MCAP_EXTRA_HINT}") from exc
        self._serialize_dynamic: Any = serialize_dynamic
        self._encoders: dict[str, Encoder] = {}

    def encode(self, type_name: str, message: Mapping[str, Any]) -> bytes:
        """The CDR bytes of ``message`` (a dict laid out as ``type_name``)."""
        encoder = self._encoders.get(type_name)
        if encoder is None:
            encoder = self._serialize_dynamic(type_name, schema_text(type_name))[type_name]
            self._encoders[type_name] = encoder
        data: bytes = encoder(message)
        return data
