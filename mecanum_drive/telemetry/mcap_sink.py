"""``run --record FILE.mcap``: one MCAP file that Foxglove, ``ros2 bag`` and PlotJuggler open.

Written with ``mcap`` (profile ``ros2``, schemas ``ros2msg``, messages ``cdr``, zstd chunks), the
message bytes from :class:`~mecanum_drive.telemetry.cdr.CdrEncoder`.  Every channel of
:data:`~mecanum_drive.telemetry.messages.CHANNELS` the recording uses is registered at start, so
a reader sees them all, with messages or not.  Chunks are kept small (:data:`CHUNK_BYTES`): a
daemon killed before :meth:`McapSink.close` loses at most the open chunk, and ``mcap recover``
reads the rest.  Log and publish times are the messages' own stamps (epoch ns), so a reader's
timeline is the drive's.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mecanum_drive import __version__
from mecanum_drive.bus.mcap_frames import MCAP_EXTRA_HINT
from mecanum_drive.errors import UsageError
from mecanum_drive.telemetry.messages import Channel
from mecanum_drive.telemetry.schemas import schema_text

#: Chunk size, bytes: about 2 s of a running drive's traffic.
CHUNK_BYTES = 256 * 1024


def check_available(option: str = "--record") -> None:
    """Refuse, before anything starts, an MCAP recording without the ``mcap`` extra.

    :raises UsageError: naming ``option`` and what to install.
    """
    try:
        import mcap.writer  # noqa: F401
        import mcap_ros2  # noqa: F401
    except ImportError as exc:
        raise UsageError(f"{option}: an .mcap recording needs {MCAP_EXTRA_HINT}") from exc


class McapSink:
    """An MCAP file open for writing (the caller checked the path, :func:`mecanum_drive.bus.
    recording.check_recording_path`).

    :param path: the file.
    :param channels: what it will hold.
    :raises UsageError: the ``mcap`` extra is missing, or the file cannot be created.
    """

    name = "MCAP"

    def __init__(self, path: Path, channels: Sequence[Channel]) -> None:
        try:
            from mcap.writer import CompressionType, Writer
        except ImportError as exc:
            raise UsageError(
                f"--record {str(path)!r} needs MCAP support: {MCAP_EXTRA_HINT}"
            ) from exc
        try:
            self._file = path.open("wb")
        except OSError as exc:
            raise UsageError(
                f"--record: cannot write {str(path)!r}: {exc.strerror or exc}"
            ) from exc
        self.path = path
        self._writer: Any = Writer(
            self._file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD
        )
        self._writer.start(profile="ros2", library=f"mecanum-drive {__version__}")
        schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        for channel in channels:
            if channel.type_name not in schema_ids:
                schema_ids[channel.type_name] = self._writer.register_schema(
                    name=channel.type_name,
                    encoding="ros2msg",
                    data=schema_text(channel.type_name).encode(),
                )
            self._channel_ids[channel.topic] = self._writer.register_channel(
                topic=channel.topic,
                message_encoding="cdr",
                schema_id=schema_ids[channel.type_name],
            )
        self._sequence = 0
        self._closed = False

    def write(self, channel: Channel, data: bytes, stamp_ns: int) -> None:
        """Add one message (``data``: CDR) stamped ``stamp_ns`` (epoch)."""
        self._sequence += 1
        self._writer.add_message(
            channel_id=self._channel_ids[channel.topic],
            log_time=stamp_ns,
            publish_time=stamp_ns,
            data=data,
            sequence=self._sequence & 0xFFFFFFFF,
        )

    def close(self) -> None:
        """Write the summary and close the file.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()
