"""The 4-bit alive counter: a generator for senders and a checker for receivers.

A receiver classifies each new counter by ``d = (new - last) mod 16`` (README "Frame checks"):
``d = 0`` REPEATED (reject: a stuck sender must not keep a motor running), ``d = 1`` FRESH,
``d > 1`` SKIPPED ``d - 1`` frames (accept: the newest frame is the best one).  The first frame
after a reset is FIRST, accepted with any counter.

The modulus is the DBC's: every ``Counter`` signal is 4 bits wide
(:attr:`firmware_proto.codec.Codec.counter_modulus` reads it, a test keeps the two equal).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from firmware_proto.errors import ValueRangeError

#: Values of a 4-bit alive counter (0..15).
COUNTER_MODULUS = 16


class CounterStatus(Enum):
    """How a received counter relates to the previous one."""

    FIRST = "first"
    FRESH = "fresh"
    REPEATED = "repeated"
    SKIPPED = "skipped"


@dataclass(frozen=True, slots=True)
class CounterCheck:
    """The verdict on one counter.

    :param status: the classification.
    :param skipped: frames missed since the previous accepted one (0 unless SKIPPED).
    """

    status: CounterStatus
    skipped: int = 0

    @property
    def accepted(self) -> bool:
        """True unless the frame must be ignored (REPEATED)."""
        return self.status is not CounterStatus.REPEATED


class AliveCounterChecker:
    """Classifies the alive counters of one stream (one message type from one sender).

    :param modulus: number of counter values (16 for the 4-bit counter).
    """

    __slots__ = ("_last", "_modulus", "_verdicts")

    def __init__(self, modulus: int = COUNTER_MODULUS) -> None:
        if modulus < 2:
            raise ValueError(f"modulus: got {modulus}, expected at least 2")
        self._modulus = modulus
        self._last: int | None = None
        # One verdict per difference d, built once: check() allocates nothing.
        self._verdicts: tuple[CounterCheck, ...] = (
            CounterCheck(CounterStatus.REPEATED),
            CounterCheck(CounterStatus.FRESH),
            *(CounterCheck(CounterStatus.SKIPPED, d - 1) for d in range(2, modulus)),
        )

    _FIRST = CounterCheck(CounterStatus.FIRST)

    @property
    def last(self) -> int | None:
        """The last accepted counter (None before the first frame or after :meth:`reset`)."""
        return self._last

    def check(self, counter: int) -> CounterCheck:
        """Classify ``counter`` and, unless REPEATED, remember it as the last one.

        :raises ValueRangeError: ``counter`` is not in 0..modulus-1.
        """
        if not 0 <= counter < self._modulus:
            raise ValueRangeError(
                f"alive counter: got {counter!r}, expected 0..{self._modulus - 1}",
                field="counter",
            )
        last = self._last
        self._last = counter
        if last is None:
            return self._FIRST
        return self._verdicts[(counter - last) % self._modulus]

    def reset(self) -> None:
        """Forget the last counter: the next one is FIRST (power-up, arming, ClearFaults)."""
        self._last = None


class AliveCounter:
    """A sender's alive counter: 0, 1, ..., modulus-1, 0, ...

    :param modulus: number of counter values (16 for the 4-bit counter).
    :param start: the first value :meth:`next` returns (0 after power-up).
    """

    __slots__ = ("_modulus", "_value")

    def __init__(self, modulus: int = COUNTER_MODULUS, start: int = 0) -> None:
        if not 0 <= start < modulus:
            raise ValueError(f"start: got {start}, expected 0..{modulus - 1}")
        self._modulus = modulus
        self._value = start

    def next(self) -> int:
        """The counter for the next frame."""
        value = self._value
        self._value = (value + 1) % self._modulus
        return value

    def reset(self, start: int = 0) -> None:
        """Restart the sequence (a sender's reboot restarts it at 0)."""
        self._value = start % self._modulus
