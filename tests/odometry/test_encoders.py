"""Encoder tracking: wrap-around, board sign, missed frames, reboots, gaps, bad samples."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_drive.odometry.encoders import (
    COUNTS_MODULUS,
    EncoderEvent,
    EncoderTracker,
    to_int32,
    wrap_counts_delta,
)

CPR = 4096 * 14 / math.tau  # counts per wheel radian of the default configuration
INT32_MAX = (1 << 31) - 1
INT32_MIN = -(1 << 31)


def test_wrap_counts_delta_across_positive_limit() -> None:
    # INT32_MAX - 9 -> (INT32_MAX + 6) wraps to INT32_MIN + 5: 15 counts forward.
    assert wrap_counts_delta(INT32_MIN + 5, INT32_MAX - 9) == 15


def test_wrap_counts_delta_across_negative_limit() -> None:
    # INT32_MIN + 3 -> 12 counts backwards = INT32_MAX - 8.
    assert wrap_counts_delta(INT32_MAX - 8, INT32_MIN + 3) == -12


def test_wrap_counts_delta_accepts_unsigned_readings() -> None:
    # 0xFFFFFFF0 is -16 as int32; to 4 is +20.
    assert wrap_counts_delta(4, 0xFFFFFFF0) == 20
    assert to_int32(0xFFFFFFF0) == -16


@given(
    start=st.integers(INT32_MIN, INT32_MAX),
    step=st.integers(-(1 << 30), 1 << 30),
)
def test_wrap_counts_delta_inverts_wrapped_addition(start: int, step: int) -> None:
    assert wrap_counts_delta(to_int32(start + step), start) == step


def test_tracker_first_sample_primes_without_delta() -> None:
    tracker = EncoderTracker(CPR)
    assert tracker.update(1000, 0.0) is None
    assert tracker.last_event is EncoderEvent.PRIMED
    assert tracker.primed
    assert tracker.angle_rad == pytest.approx(1000 / CPR)


@pytest.mark.parametrize("direction", [1, -1])
def test_tracker_wraps_at_plus_minus_2_pow_31(direction: int) -> None:
    # A wheel turning at 10 rad/s (board sign: direction * wheel) crosses the int32 limit.
    tracker = EncoderTracker(CPR, direction)
    dt = 0.01
    per_step = round(10.0 * CPR * dt)  # counts per sample, wheel sign
    board = INT32_MAX - 2 * per_step if direction == 1 else INT32_MIN + 2 * per_step
    tracker.update(board, 0.0)
    start_angle = tracker.angle_rad
    total = 0.0
    for k in range(1, 6):
        board = to_int32(board + direction * per_step)
        delta = tracker.update(board, k * dt)
        assert delta is not None
        # Expected: +per_step counts of forward wheel rotation every sample.
        assert delta.delta_rad == pytest.approx(per_step / CPR)
        assert delta.rate_radps == pytest.approx(per_step / CPR / dt)
        total += delta.delta_rad
    assert tracker.angle_rad - start_angle == pytest.approx(total)
    assert tracker.resyncs == 0


def test_tracker_missed_frame_gives_delta_over_actual_interval() -> None:
    tracker = EncoderTracker(CPR)
    tracker.update(0, 0.00)
    tracker.update(900, 0.01)
    # The 0.02 s frame is lost: the next delta covers 0.02 s and 1800 counts.
    delta = tracker.update(2700, 0.03)
    assert delta is not None
    assert delta.interval_s == pytest.approx(0.02)
    assert delta.delta_counts == 1800
    assert delta.rate_radps == pytest.approx(1800 / CPR / 0.02)


def test_tracker_reboot_resyncs_instead_of_huge_delta() -> None:
    tracker = EncoderTracker(CPR, jump_limit_radps=60.0)
    tracker.update(5_000_000, 0.00)
    tracker.update(5_000_900, 0.01)
    angle = tracker.angle_rad
    # The board reboots and restarts from 0: -5,000,900 counts in 10 ms would be ~55,000 rad/s.
    assert tracker.update(0, 0.02) is None
    assert tracker.last_event is EncoderEvent.RESYNC_JUMP
    assert tracker.jump_resyncs == 1
    assert tracker.angle_rad == angle  # continuous across the reset
    delta = tracker.update(900, 0.03)
    assert delta is not None
    assert delta.delta_counts == 900
    assert tracker.angle_rad == pytest.approx(angle + 900 / CPR)


def test_tracker_fast_but_plausible_motion_is_not_a_jump() -> None:
    tracker = EncoderTracker(CPR, jump_limit_radps=60.0)
    tracker.update(0, 0.0)
    counts = round(50.0 * CPR * 0.01)  # 50 rad/s, below the 60 rad/s limit
    assert tracker.update(counts, 0.01) is not None


def test_tracker_frames_arriving_back_to_back_are_not_a_jump() -> None:
    # 10 rad/s, feedback every 10 ms; one frame reaches the host 9.99 ms late, right before the
    # next: their stamps are 10 us apart, but they are a period apart on the board's clock.
    per_step = round(10.0 * CPR * 0.01)
    stamps = (0.00, 0.01, 0.02 + 0.00999, 0.03, 0.04)
    plain = EncoderTracker(CPR, jump_limit_radps=60.0)
    floored = EncoderTracker(CPR, jump_limit_radps=60.0, min_interval_s=0.01)
    for k, stamp in enumerate(stamps):
        plain.update(5_000_000 + k * per_step, stamp)
        floored.update(5_000_000 + k * per_step, stamp)
    assert plain.jump_resyncs == 1  # by the stamps alone: 900 counts in 10 us
    assert floored.jump_resyncs == 0
    assert floored.angle_rad == pytest.approx((5_000_000 + 4 * per_step) / CPR)
    # A reboot is still a jump, however far apart the frames.
    assert floored.update(0, 0.05) is None
    assert floored.last_event is EncoderEvent.RESYNC_JUMP


def test_tracker_rejects_a_bad_min_interval() -> None:
    with pytest.raises(ValueError, match="min_interval_s"):
        EncoderTracker(CPR, max_interval_s=0.5, min_interval_s=1.0)
    with pytest.raises(ValueError, match="min_interval_s"):
        EncoderTracker(CPR, min_interval_s=-0.01)


def test_tracker_gap_resyncs() -> None:
    tracker = EncoderTracker(CPR, max_interval_s=0.5)
    tracker.update(0, 0.0)
    assert tracker.update(1000, 0.8) is None
    assert tracker.last_event is EncoderEvent.RESYNC_GAP
    assert tracker.gap_resyncs == 1
    assert tracker.update(1900, 0.81) is not None


def _event(tracker: EncoderTracker) -> EncoderEvent:
    return tracker.last_event


def test_tracker_ignores_duplicate_out_of_order_and_nan_stamps() -> None:
    tracker = EncoderTracker(CPR)
    tracker.update(0, 1.0)
    assert tracker.update(0, 1.0) is None
    assert _event(tracker) is EncoderEvent.DUPLICATE
    assert tracker.update(10, 0.5) is None
    assert _event(tracker) is EncoderEvent.OUT_OF_ORDER
    assert tracker.update(10, math.nan) is None
    assert tracker.ignored_samples == 3
    delta = tracker.update(100, 1.01)
    assert delta is not None
    assert delta.delta_counts == 100


def test_tracker_reset_reprimes_and_keeps_angle() -> None:
    tracker = EncoderTracker(CPR)
    tracker.update(0, 0.0)
    tracker.update(500, 0.01)
    angle = tracker.angle_rad
    tracker.reset()
    assert tracker.update(123_456, 5.0) is None
    assert tracker.angle_rad == angle


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"counts_per_wheel_rad": 0.0}, "counts_per_wheel_rad"),
        ({"counts_per_wheel_rad": CPR, "direction": 0}, "direction"),
        ({"counts_per_wheel_rad": CPR, "jump_limit_radps": -1.0}, "jump_limit_radps"),
        ({"counts_per_wheel_rad": CPR, "max_interval_s": 0.0}, "max_interval_s"),
    ],
)
def test_tracker_rejects_bad_parameters(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        EncoderTracker(**kwargs)  # type: ignore[arg-type]


@given(
    start=st.integers(0, COUNTS_MODULUS - 1),
    steps=st.lists(st.integers(-4000, 4000), min_size=1, max_size=60),  # < 50 rad/s
    direction=st.sampled_from([1, -1]),
)
def test_tracker_deltas_sum_to_true_rotation(start: int, steps: list[int], direction: int) -> None:
    # Whatever the start value and the wraps, the deltas add up to the true board rotation.
    tracker = EncoderTracker(CPR, direction)
    tracker.update(start, 0.0)
    raw = start
    total_rad = 0.0
    for k, step in enumerate(steps, start=1):
        raw = (raw + step) % COUNTS_MODULUS
        delta = tracker.update(raw, k * 0.01)
        assert delta is not None
        total_rad += delta.delta_rad
    assert total_rad == pytest.approx(direction * sum(steps) / CPR, abs=1e-9)
