"""One board's link to the bus, and the faults the environment puts on it.

Between the firmware and the bus, in both directions: frames the board sends can be dropped
(silence), corrupted (a flipped CRC bit, one byte short) or delayed, frames it receives
delayed.  Delays keep the order of the frames.  Overlapping faults of one kind end separately:
each is added with a token and removed by it.  Pure: times are explicit.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

from firmware_proto.codec import Codec
from firmware_proto.messages import WheelFeedback, WheelStatus
from mecanum_drive.sim.faults import FrameSelection
from mecanum_drive.sim.firmware import TIME_EPS_S, Frame


class _Corruption:
    """An active frame corruption (identity matters: overlapping faults end separately)."""

    __slots__ = ("frames", "kind", "on_exhausted", "remaining")

    def __init__(
        self,
        kind: str,
        frames: FrameSelection,
        count: int | None,
        on_exhausted: Callable[[float], None] | None,
    ) -> None:
        self.kind = kind
        self.frames = frames
        self.remaining = count
        self.on_exhausted = on_exhausted


class CanLink:
    """The link of board ``node_id``: queues frames both ways, applies the injected faults.

    :param codec: the firmware_proto codec (which of the board's frames is which).
    """

    def __init__(self, codec: Codec, node_id: int) -> None:
        self._kinds: dict[int, FrameSelection] = {
            codec.frame_id(WheelFeedback, node_id): "feedback",
            codec.frame_id(WheelStatus, node_id): "status",
        }
        self._silenced: list[tuple[object, FrameSelection]] = []
        self._corruptions: list[_Corruption] = []
        self._corruption_tokens: dict[object, _Corruption] = {}
        self._tx_latency: list[tuple[object, float]] = []
        self._rx_latency: list[tuple[object, float]] = []
        #: Frames sent, by the time they reach the bus (non-decreasing).
        self._outbox: deque[tuple[float, Frame]] = deque()
        #: Frames received, by the time they reach the firmware (non-decreasing).
        self._inbox: deque[tuple[float, Frame]] = deque()
        self._last_release_s = -math.inf

    # ----------------------------------------------------------------------------------------
    # Frames
    # ----------------------------------------------------------------------------------------

    def send(self, now_s: float, frame: Frame) -> None:
        """The firmware sends ``frame`` at ``now_s``: it reaches the bus after the tx latency
        (never before a frame sent earlier), unless a silence drops it; it may be corrupted."""
        kind = self._kinds.get(frame.arbitration_id)
        if any(selection in ("all", kind) for _, selection in self._silenced):
            return
        frame = self._maybe_corrupt(now_s, frame, kind)
        release_s = max(now_s + _latency(self._tx_latency), self._last_release_s)
        self._last_release_s = release_s
        self._outbox.append((release_s, frame))

    def sent_by(self, now_s: float) -> list[Frame]:
        """The frames that reach the bus by ``now_s``, in order (taken from the queue)."""
        return _take_due(self._outbox, now_s)

    def next_release_s(self) -> float:
        """When the next frame sent reaches the bus, s (inf: none queued)."""
        return self._outbox[0][0] if self._outbox else math.inf

    def receive(self, now_s: float, frame: Frame) -> Frame | None:
        """A frame on the bus at ``now_s``: returned when it reaches the firmware at once,
        queued (for :meth:`received_by`) under rx latency."""
        latency_s = _latency(self._rx_latency)
        if latency_s > 0.0:
            self._inbox.append((now_s + latency_s, frame))
            return None
        return frame

    def received_by(self, now_s: float) -> list[Frame]:
        """The delayed frames that reach the firmware by ``now_s``, in order (taken)."""
        return _take_due(self._inbox, now_s)

    def next_arrival_s(self) -> float:
        """When the next delayed frame reaches the firmware, s (inf: none queued)."""
        return self._inbox[0][0] if self._inbox else math.inf

    def clear(self) -> None:
        """Drop every frame queued either way (the board resets)."""
        self._outbox.clear()
        self._inbox.clear()

    # ----------------------------------------------------------------------------------------
    # Faults
    # ----------------------------------------------------------------------------------------

    def silence(self, token: object, frames: FrameSelection) -> None:
        """Drop the selected frames the board sends until :meth:`unsilence` with ``token``."""
        self._silenced.append((token, frames))

    def unsilence(self, token: object) -> None:
        self._silenced = [(t, f) for t, f in self._silenced if t is not token]

    def corrupt(
        self,
        token: object,
        kind: str,
        frames: FrameSelection,
        count: int | None = None,
        on_exhausted: Callable[[float], None] | None = None,
    ) -> None:
        """Corrupt the selected frames the board sends (``kind`` ``crc`` or ``length``) until
        :meth:`uncorrupt` or ``count`` frames; ``on_exhausted(time_s)`` is called then."""
        if kind not in ("crc", "length"):
            raise ValueError(f"corruption kind must be 'crc' or 'length', got {kind!r}")
        corruption = _Corruption(kind, frames, count, on_exhausted)
        self._corruptions.append(corruption)
        self._corruption_tokens[token] = corruption

    def uncorrupt(self, token: object) -> None:
        corruption = self._corruption_tokens.pop(token, None)
        self._corruptions = [c for c in self._corruptions if c is not corruption]

    def add_latency(self, token: object, latency_s: float, *, rx: bool, tx: bool) -> None:
        """Delay received (``rx``) and/or sent (``tx``) frames by ``latency_s`` seconds (the
        longest of overlapping latencies applies)."""
        if rx:
            self._rx_latency.append((token, latency_s))
        if tx:
            self._tx_latency.append((token, latency_s))

    def remove_latency(self, token: object) -> None:
        self._rx_latency = [(t, v) for t, v in self._rx_latency if t is not token]
        self._tx_latency = [(t, v) for t, v in self._tx_latency if t is not token]

    def _maybe_corrupt(self, now_s: float, frame: Frame, kind: FrameSelection | None) -> Frame:
        for corruption in reversed(self._corruptions):  # the latest one applies
            if corruption.frames not in ("all", kind):
                continue
            # One flipped bit (in the CRC byte) is always detected by the CRC-8.
            data = frame.data
            data = bytes([data[0] ^ 0x01]) + data[1:] if corruption.kind == "crc" else data[:-1]
            if corruption.remaining is not None:
                corruption.remaining -= 1
                if corruption.remaining <= 0:
                    self._corruptions = [c for c in self._corruptions if c is not corruption]
                    if corruption.on_exhausted is not None:
                        corruption.on_exhausted(now_s)
            return Frame(frame.arbitration_id, data)
        return frame


def _latency(entries: list[tuple[object, float]]) -> float:
    return max((v for _, v in entries), default=0.0)


def _take_due(queue: deque[tuple[float, Frame]], now_s: float) -> list[Frame]:
    out: list[Frame] = []
    while queue and queue[0][0] <= now_s + TIME_EPS_S:
        out.append(queue.popleft()[1])
    return out
