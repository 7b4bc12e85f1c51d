"""CAN traffic recording (``run --record FILE``) and reading a recording back (``replay FILE``).

Recording: :class:`TrafficRecorder` is the ``on_frame`` hook of
:class:`~mecanum_drive.bus.can_port.CanDriveHardware`, which calls it from two threads (the
receiver for every received frame, the control loop for every sent one).  The hook only puts the
frame on a bounded queue (never blocks, never does I/O: a slow disk must not stall the loop; a
full queue drops and counts); one writer thread writes with python-can's writer for the file's
extension (``can.Logger``): candump ``.log``, Vector ``.asc`` or ``.blf``.  Received frames keep
the bus's timestamp (wall-clock epoch seconds on SocketCAN and ``virtual``); sent frames are
stamped with the wall clock when handed over, and recorded with ``is_rx = False``.  What the host
receives passes the kernel's id filters first: the recording holds the frames this host sees.

An ``.mcap`` file is not written here: ``run --record FILE.mcap`` records ROS 2 messages, the
frames among them (:mod:`mecanum_drive.telemetry.recorder`).

Reading: :func:`read_recording` yields a recording's frames with python-can's reader for the
extension (``can.LogReader``), or, for ``.mcap``, :class:`~mecanum_drive.bus.mcap_frames.
McapFrameReader`; a file it cannot parse is a :class:`~mecanum_drive.errors.UsageError` naming
the file.  The replay runs the drive over them
(:class:`~mecanum_drive.bus.replay.ReplayHardware`, :mod:`mecanum_drive.runtime.replay`).
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can

from mecanum_drive.errors import UsageError

log = logging.getLogger(__name__)

#: File extensions python-can writes and reads (its writer/reader chosen by it).
CAN_LOG_SUFFIXES = (".log", ".asc", ".blf")
#: The MCAP recording (ROS 2 messages, the CAN frames among them).
MCAP_SUFFIX = ".mcap"
#: File extensions a recording may have.
RECORDING_SUFFIXES = (*CAN_LOG_SUFFIXES, MCAP_SUFFIX)
#: Frames waiting for the writer at most; more are dropped and counted.
QUEUE_FRAMES = 100_000
_STOP = object()


#: What each extension holds, for messages.
_FORMATS = {
    ".log": "candump log",
    ".asc": "Vector ASC log",
    ".blf": "Vector BLF file",
    ".mcap": "MCAP file",
}


def check_recording_path(path: Path, option: str, *, for_writing: bool) -> None:
    """Refuse, up front, an unsupported extension, a file to read that is not there, or a file
    to write in a directory that is not there or not writable.

    :raises UsageError: naming ``option``.
    """
    shown = repr(str(path))
    if path.suffix.lower() not in RECORDING_SUFFIXES:
        raise UsageError(
            f"{option}: got {shown}, expected a file ending in "
            f"{', '.join(RECORDING_SUFFIXES)} (candump log, Vector ASC or BLF, MCAP)"
        )
    if not for_writing:
        if not path.exists():
            raise UsageError(f"{option}: {shown} does not exist")
        if not path.is_file():
            raise UsageError(f"{option}: {shown} is not a file")
        return
    directory = path.parent
    if not directory.is_dir():
        raise UsageError(f"{option}: cannot write {shown}: no directory {str(directory)!r}")
    if path.is_dir():
        raise UsageError(f"{option}: cannot write {shown}: it is a directory")
    target = path if path.exists() else directory
    if not os.access(target, os.W_OK):
        raise UsageError(f"{option}: cannot write {shown}: permission denied")


class TrafficRecorder:
    """Writes every frame handed to it to a python-can log file (see the module docstring).

    :param path: the file; its extension picks the format (``.log``, ``.asc``, ``.blf``).
    :param channel: channel name written for frames that carry none.
    """

    def __init__(
        self, path: Path, *, channel: str = "can0", queue_frames: int = QUEUE_FRAMES
    ) -> None:
        check_recording_path(path, "--record", for_writing=True)
        if path.suffix.lower() not in CAN_LOG_SUFFIXES:
            raise UsageError(f"--record: {str(path)!r} is not a python-can log (.log, .asc, .blf)")
        try:
            self._writer: Any = can.Logger(str(path))
        except (OSError, ValueError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            raise UsageError(f"--record: cannot write {str(path)!r}: {reason}") from exc
        self.path = path
        self._channel = channel
        self._queue: queue.Queue[object] = queue.Queue(maxsize=queue_frames)
        self.recorded = 0
        self.dropped = 0
        self.write_errors = 0
        self._closed = False
        self._thread = threading.Thread(target=self._write, name="mecanum-record", daemon=True)
        self._thread.start()

    def __call__(self, msg: can.Message) -> None:
        """The ``on_frame`` hook (any thread; never blocks)."""
        # A frame CanDriveHardware sent is one it built itself: no timestamp, no channel.
        if msg.is_rx and msg.timestamp != 0.0:
            frame = msg
        else:
            frame = can.Message(
                timestamp=time.time(),  # wall clock, as the bus stamps received frames
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                dlc=msg.dlc,
                data=bytes(msg.data),
                is_rx=False,
                channel=msg.channel or self._channel,
            )
        if frame.channel is None:
            frame.channel = self._channel
        try:
            self._queue.put_nowait(frame)
        except queue.Full:
            self.dropped += 1  # GIL-atomic enough for a counter read only for reporting

    def _write(self) -> None:
        writer = self._writer
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            assert isinstance(item, can.Message)
            try:
                writer.on_message_received(item)
                self.recorded += 1
            except Exception as exc:  # a full disk must not kill the daemon
                self.write_errors += 1
                if self.write_errors == 1:
                    log.error("recording to %s failed: %s (further errors counted)", self.path, exc)

    def close(self) -> None:
        """Write what is queued, then close the file.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join(timeout=10.0)
        try:
            self._writer.stop()
        except Exception as exc:
            log.error("closing the recording %s failed: %s", self.path, exc)
        log.info(
            "recording %s: %d frames written, %d dropped, %d write errors",
            self.path,
            self.recorded,
            self.dropped,
            self.write_errors,
        )


def read_recording(path: Path, option: str = "FILE") -> Iterator[can.Message]:
    """The frames of a recording, in file order (python-can's ``can.LogReader``; an MCAP file's
    in log-time order).

    The file is checked and opened now; its frames are parsed as they are taken.

    :param option: the command-line argument that named the file, for messages.
    :raises UsageError: unsupported extension, missing or unreadable file (now), or a file the
        reader cannot parse (when its frames are taken), naming the file and what is wrong.
    """
    check_recording_path(path, option, for_writing=False)
    try:
        if path.suffix.lower() == MCAP_SUFFIX:
            from mecanum_drive.bus.mcap_frames import McapFrameReader

            reader: Any = McapFrameReader(path)
        else:
            reader = can.LogReader(str(path))
    except UsageError:
        raise
    except Exception as exc:  # python-can's readers raise whatever opening hits
        raise _unreadable(path, option, 0, exc) from exc
    return _frames(reader, path, option)


def _frames(reader: Any, path: Path, option: str) -> Iterator[can.Message]:
    frames = 0
    messages = iter(reader)
    try:
        while True:
            try:
                msg = next(messages)
            except StopIteration:
                return
            except Exception as exc:
                # python-can's parsers raise whatever a malformed file makes them hit
                # (ValueError, struct.error, BLFParseError, zlib.error, UnicodeDecodeError...).
                raise _unreadable(path, option, frames, exc) from exc
            frames += 1
            yield msg
    finally:
        reader.stop()


def _unreadable(path: Path, option: str, frames: int, exc: Exception) -> UsageError:
    what = _FORMATS.get(path.suffix.lower(), "recording")
    where = "" if frames == 0 else f" after {frames} frame{'s' if frames != 1 else ''}"
    detail = " ".join(str(exc).split()) or type(exc).__name__
    reader = "the MCAP reader" if path.suffix.lower() == MCAP_SUFFIX else "python-can"
    return UsageError(f"{option}: {str(path)!r} is not a {what} {reader} can read{where}: {detail}")
