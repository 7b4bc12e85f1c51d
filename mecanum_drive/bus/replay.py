"""The hardware port over a recording: what ``run --record`` wrote, received again.

:class:`ReplayHardware` is a :class:`~mecanum_drive.bus.port.DriveHardware` whose bus is a
recording (python-can's ``can.LogReader``, through
:func:`~mecanum_drive.bus.recording.read_recording`) and whose clock is the recording's
timestamps.  The received frames go through the same receive path as the live port's
(:class:`~mecanum_drive.bus.receiver.FrameReceiver`), each read at its own timestamp, which is
also its bus time.  The host's own frames in the recording (``is_rx`` False) are counted and
skipped: the live port never receives what it sends.  :meth:`ReplayHardware.send` sends
nothing; it counts.  Whoever drives the port (:func:`mecanum_drive.runtime.replay.
replay_odometry`) moves its clock forward with :meth:`ReplayHardware.advance`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import can

from firmware_proto.codec import Codec
from firmware_proto.messages import Message
from mecanum_drive.bus.port import RxSnapshot
from mecanum_drive.bus.receiver import FrameKind, FrameReceiver, TxCounters
from mecanum_drive.config import RobotConfig


@dataclass(slots=True)
class ReplayTally:
    """What the port has read of the recording so far.

    :param frames: every frame read, sent and received.
    :param sent_frames: frames the recording host sent (skipped).
    :param kinds: received frames by what the receiver made of them.
    :param first_stamp_s: timestamp of the first received frame (NaN before it), s.
    :param last_stamp_s: timestamp of the latest received frame, s.
    """

    frames: int = 0
    sent_frames: int = 0
    kinds: dict[FrameKind, int] = field(default_factory=dict)
    first_stamp_s: float = math.nan
    last_stamp_s: float = math.nan

    def count(self, kind: FrameKind) -> int:
        """Received frames of ``kind``."""
        return self.kinds.get(kind, 0)


class ReplayHardware:
    """:class:`~mecanum_drive.bus.port.DriveHardware` over recorded frames (see the module
    docstring).

    :param frames: the recording's frames, in file order (read lazily: an error reading the
        file surfaces from :meth:`next_stamp_s` or :meth:`advance`).
    :param cfg: the robot configuration (which node id is which wheel).
    """

    def __init__(
        self, frames: Iterable[can.Message], cfg: RobotConfig, *, codec: Codec | None = None
    ) -> None:
        self._frames = iter(frames)
        self._receiver = FrameReceiver(cfg, codec=codec)  # counted only: the summary reports
        self._tx = TxCounters()
        self._ahead: can.Message | None = None
        self._exhausted = False
        self._now_s = 0.0
        self.tally = ReplayTally()

    def clock(self) -> float:
        """The port's time: where :meth:`advance` last moved it, s (recording timestamps)."""
        return self._now_s

    def next_stamp_s(self) -> float | None:
        """The timestamp of the next received frame not yet handed over; None at the end."""
        ahead = self._peek()
        return None if ahead is None else float(ahead.timestamp)

    def advance(self, until_s: float) -> None:
        """Receive every frame up to the first one stamped at or after ``until_s``, each at its
        own timestamp; the port's clock is then ``until_s``."""
        receiver, tally = self._receiver, self.tally
        while (msg := self._peek()) is not None and msg.timestamp < until_s:
            self._ahead = None
            stamp_s = float(msg.timestamp)
            kind = receiver.receive(msg, stamp_s, stamp_s)
            tally.kinds[kind] = tally.kinds.get(kind, 0) + 1
            if math.isnan(tally.first_stamp_s):
                tally.first_stamp_s = stamp_s
            tally.last_stamp_s = stamp_s
        self._now_s = max(self._now_s, until_s)

    def _peek(self) -> can.Message | None:
        """The next received frame (counting and skipping sent ones), left in place."""
        if self._ahead is None and not self._exhausted:
            for msg in self._frames:
                self.tally.frames += 1
                if msg.is_rx:
                    self._ahead = msg
                    break
                self.tally.sent_frames += 1
            else:
                self._exhausted = True
        return self._ahead

    # -- port ------------------------------------------------------------------------------------

    def send(self, messages: Sequence[Message]) -> int:
        """Count the messages as sent (nothing is on the other end)."""
        self._tx.frames_sent += len(messages)
        return len(messages)

    def snapshot(self) -> RxSnapshot:
        """See :meth:`mecanum_drive.bus.port.DriveHardware.snapshot`; the receiver's heartbeat
        is the port's clock (a replayed receiver never hangs)."""
        return self._receiver.snapshot(self._now_s, self._tx)

    def close(self) -> None:
        """Stop reading the recording (closes the reader where it is a generator)."""
        close = getattr(self._frames, "close", None)
        if close is not None:
            close()
