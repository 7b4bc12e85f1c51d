"""The alive counter: classification of received counters, and the sender's sequence."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_proto.counter import (
    AliveCounter,
    AliveCounterChecker,
    CounterCheck,
    CounterStatus,
)
from firmware_proto.errors import ValueRangeError


def test_counter_first_then_fresh_repeated_skipped() -> None:
    checker = AliveCounterChecker()
    assert checker.check(7) == CounterCheck(CounterStatus.FIRST)
    assert checker.check(8) == CounterCheck(CounterStatus.FRESH, 0)
    assert checker.check(8) == CounterCheck(CounterStatus.REPEATED, 0)
    assert not checker.check(8).accepted
    # d = 11 - 8 = 3: two frames (9, 10) were lost.
    assert checker.check(11) == CounterCheck(CounterStatus.SKIPPED, 2)
    assert checker.check(11).accepted is False
    assert checker.last == 11


def test_counter_wraps_15_to_0() -> None:
    checker = AliveCounterChecker()
    checker.check(15)
    assert checker.check(0).status is CounterStatus.FRESH
    # 0 -> 15 is d = 15: fourteen frames skipped (it is not "one back").
    assert checker.check(15) == CounterCheck(CounterStatus.SKIPPED, 14)
    # 15 -> 2 is d = 3 across the wrap.
    assert checker.check(2) == CounterCheck(CounterStatus.SKIPPED, 2)


def test_counter_reset_makes_the_next_first() -> None:
    checker = AliveCounterChecker()
    checker.check(3)
    checker.reset()
    assert checker.last is None
    assert checker.check(3).status is CounterStatus.FIRST


@pytest.mark.parametrize("bad", [-1, 16, 100])
def test_counter_out_of_range_raises(bad: int) -> None:
    with pytest.raises(ValueRangeError):
        AliveCounterChecker().check(bad)


@given(st.integers(0, 15), st.integers(0, 15))
def test_counter_classification_follows_the_difference(last: int, new: int) -> None:
    checker = AliveCounterChecker()
    checker.check(last)
    verdict = checker.check(new)
    d = (new - last) % 16
    if d == 0:
        assert verdict == CounterCheck(CounterStatus.REPEATED)
    elif d == 1:
        assert verdict == CounterCheck(CounterStatus.FRESH)
    else:
        assert verdict == CounterCheck(CounterStatus.SKIPPED, d - 1)
    assert verdict.accepted == (d != 0)


def test_counter_sender_wraps_and_checker_sees_only_fresh() -> None:
    sender = AliveCounter()
    values = [sender.next() for _ in range(40)]
    assert values[:17] == [*range(16), 0]
    checker = AliveCounterChecker()
    statuses = [checker.check(v).status for v in values]
    assert statuses[0] is CounterStatus.FIRST
    assert set(statuses[1:]) == {CounterStatus.FRESH}
    sender.reset()
    assert sender.next() == 0
    with pytest.raises(ValueError, match="start"):
        AliveCounter(start=16)
