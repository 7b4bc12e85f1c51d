"""What happens to a cmd_vel message before it becomes a set_twist (pure: stamps are ns)."""

from __future__ import annotations

import pytest

from mecanum_drive.ros2.gate import Admission, CommandGate

S = 1_000_000_000


def test_a_fresh_stamp_passes_and_an_old_one_is_dropped() -> None:
    gate = CommandGate(0.5)
    now = 100 * S
    assert gate.admit(now - S // 4, now) is Admission.PASS  # 0.25 s old
    assert gate.admit(now - S // 2, now) is Admission.PASS  # exactly the timeout
    assert gate.admit(now - S // 2 - 1, now) is Admission.STALE
    assert gate.admit(now + S, now) is Admission.FUTURE  # a publisher clock 1 s ahead
    c = gate.counters
    assert (c.received, c.stale, c.future) == (4, 1, 1)


def test_a_zero_stamp_is_taken_as_now_and_counted() -> None:
    gate = CommandGate(0.5)
    assert gate.admit(0, 100 * S) is Admission.UNSTAMPED
    assert gate.admit(None, 100 * S) is Admission.PASS  # an unstamped Twist
    assert gate.counters.unstamped == 1


def test_replies_and_refusals_are_counted_by_kind() -> None:
    gate = CommandGate(0.5)
    gate.count_reply(clamped=False)
    gate.count_reply(clamped=True)
    gate.count_refusal("not_finite")
    gate.count_refusal("out_of_range")
    gate.count_refusal("out_of_range")
    plain = gate.counters.as_dict()
    assert plain["cmd_vel_forwarded"] == 2
    assert plain["cmd_vel_clamped"] == 1
    assert plain["cmd_vel_refused"] == {"not_finite": 1, "out_of_range": 2}


def test_the_timeout_must_be_positive() -> None:
    with pytest.raises(ValueError, match="> 0"):
        CommandGate(0.0)
