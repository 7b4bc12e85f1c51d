"""CAN frames in an MCAP file: where ``run --record FILE.mcap`` puts them, and reading them back.

The recording (:mod:`mecanum_drive.telemetry`) writes every frame as ``can_msgs/msg/Frame``
(ros-industrial's ``ros_canopen`` message, the one ros2_socketcan publishes), received ones on
:data:`FROM_BUS_TOPIC` and the host's own on :data:`TO_BUS_TOPIC`, as ros2_socketcan names its
topics; the header stamp is the frame's time (the bus's receive stamp, or the hand-over time of
a sent frame; epoch).  :class:`McapFrameReader` reads them back as python-can messages in log-time
order, for the replay (:func:`mecanum_drive.bus.recording.read_recording`); a ros2_socketcan
recording, under a namespace or not, reads the same.

Reading needs the ``mcap`` extra (``mcap`` and ``mcap-ros2-support``); without it the reader is
a :class:`~mecanum_drive.errors.UsageError` that says what to install.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can

from mecanum_drive.errors import UsageError

#: Frames the host received.
FROM_BUS_TOPIC = "/from_can_bus"
#: Frames the host sent.
TO_BUS_TOPIC = "/to_can_bus"
#: Their message type.
FRAME_TYPE = "can_msgs/msg/Frame"
#: What to install for MCAP recordings.
MCAP_EXTRA_HINT = "pip install 'mecanum-drive[mcap]' (mcap, mcap-ros2-support)"


def frame_direction(topic: str) -> bool | None:
    """True: a received-frames topic; False: a sent-frames topic; None: neither."""
    leaf = topic.rsplit("/", 1)[-1]
    if leaf == FROM_BUS_TOPIC.lstrip("/"):
        return True
    if leaf == TO_BUS_TOPIC.lstrip("/"):
        return False
    return None


class McapFrameReader:
    """The CAN frames of an MCAP file, in log-time order (python-can ``LogReader``-like: iterate,
    then :meth:`stop`).

    :param path: the file (opened now).
    :raises UsageError: the ``mcap`` extra is not installed.
    :raises OSError: the file cannot be opened.
    """

    def __init__(self, path: Path) -> None:
        try:
            from mcap.reader import make_reader
            from mcap_ros2.decoder import DecoderFactory
        except ImportError as exc:
            raise UsageError(
                f"reading {str(path)!r} needs MCAP support: {MCAP_EXTRA_HINT}"
            ) from exc
        self._file = path.open("rb")
        self._reader: Any = make_reader(self._file, decoder_factories=[DecoderFactory()])

    def __iter__(self) -> Iterator[can.Message]:
        summary = self._reader.get_summary()
        topics = None
        if summary is not None:  # a file whose writer died has none: then read every message
            topics = [
                c.topic for c in summary.channels.values() if frame_direction(c.topic) is not None
            ]
            if not topics:
                return
        for schema, channel, _message, frame in self._reader.iter_decoded_messages(
            topics=topics, log_time_order=True
        ):
            is_rx = frame_direction(channel.topic)
            if is_rx is None or schema is None or schema.name != FRAME_TYPE:
                continue
            stamp = frame.header.stamp
            dlc = int(frame.dlc)
            yield can.Message(
                timestamp=int(stamp.sec) + int(stamp.nanosec) * 1e-9,
                arbitration_id=int(frame.id),
                is_extended_id=bool(frame.is_extended),
                is_remote_frame=bool(frame.is_rtr),
                is_error_frame=bool(frame.is_error),
                dlc=dlc,
                data=bytes(frame.data)[:dlc],
                is_rx=is_rx,
                channel=frame.header.frame_id or None,
            )

    def stop(self) -> None:
        """Close the file."""
        self._file.close()
