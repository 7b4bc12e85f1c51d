"""The daemon's odometry feed: wheel updates at most ``odometry.max_update_hz``, the snapshot
built only for readers, and a loop that never waits for the filter (issue 18)."""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import cast

import pytest

from firmware_proto.messages import FeedbackFlags
from mecanum_drive.bus.port import FeedbackSample, LinkStats, RxSnapshot
from mecanum_drive.command.controller import CycleResult
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.odometry.estimator import Odometry, WheelSample
from mecanum_drive.odometry.feed import OdometryFeed
from tests.odometry.test_odometry import FakeWheels

LOOP_DT_S = 0.001
#: The feed ignores the cycle's result (feedback only).
NO_RESULT = cast(CycleResult, None)


def _fast(config: RobotConfig, max_update_hz: float = 250.0) -> RobotConfig:
    """1 kHz loop and feedback (the case the rate limit is for)."""
    return dataclasses.replace(
        config,
        control=dataclasses.replace(config.control, loop_hz=1000.0),
        firmware=dataclasses.replace(config.firmware, feedback_period_s=LOOP_DT_S),
        odometry=dataclasses.replace(config.odometry, max_update_hz=max_update_hz),
    )


def _rx(wheels: FakeWheels, t: float) -> RxSnapshot:
    feedback = {
        w: FeedbackSample(wheels.counts(i), 0.0, FeedbackFlags(0), 0, t)
        for i, w in enumerate(WHEEL_ORDER)
    }
    return RxSnapshot(feedback, {}, None, t, LinkStats())


def _twist(t: float) -> tuple[float, float, float]:
    # A curving, strafing course whose speed changes every cycle.
    return (0.4 + 0.2 * math.sin(3.0 * t), 0.15 * math.cos(2.0 * t), 0.8 * math.sin(1.5 * t))


def test_feed_fuses_four_cycles_at_once_as_one_sample(robot_config: RobotConfig) -> None:
    # 1 kHz cycles and feedback, max_update_hz 250: each wheel update takes the latest sample
    # of four cycles.  The counts are absolute, so its delta is the four deltas' sum exactly
    # (integers); the filter fed only those samples gives the same pose, bit for bit
    # (bound 1e-12 m / rad: float rounding of nothing but the same operations).
    cfg = _fast(robot_config)
    feed_odom = Odometry.from_config(cfg)
    feed = OdometryFeed(feed_odom)
    assert feed_odom.config.max_update_hz == 250.0
    ref = Odometry.from_config(cfg)
    wheels = FakeWheels(cfg, feed_odom)
    merged = [0.0] * 4  # the per-sample deltas, one by one, through a third set of trackers
    one_by_one = Odometry.from_config(cfg).encoders
    last_counts: list[int] = [wheels.counts(i) for i in range(4)]
    for i, tracker in enumerate(one_by_one):
        tracker.advance(last_counts[i], 0.0)
    feed(0.0, NO_RESULT, _rx(wheels, 0.0))
    start_angle = [tracker.angle_rad for tracker in one_by_one]
    ref.update(0.0, {w: WheelSample(wheels.counts(i), 0.0, 0.0) for i, w in enumerate(WHEEL_ORDER)})
    fused_at = [0.0]
    angle_at_fuse: list[float] = []
    merged_at_fuse: list[float] = []
    steps = 2000
    for k in range(1, steps + 1):
        t = k * LOOP_DT_S
        wheels.step(_twist(t), LOOP_DT_S, (0.0, 0.0, 0.0, 0.0))
        for i, tracker in enumerate(one_by_one):
            delta = tracker.advance(wheels.counts(i), t)
            assert delta is not None
            merged[i] += delta
        before = feed.updates
        feed(t, NO_RESULT, _rx(wheels, t))
        if feed.updates != before:
            fused_at.append(t)
            angle_at_fuse = [tracker.angle_rad for tracker in one_by_one]
            merged_at_fuse = list(merged)
            ref.update(
                t, {w: WheelSample(wheels.counts(i), 0.0, t) for i, w in enumerate(WHEEL_ORDER)}
            )
    # 2 s at 250 Hz: 500 updates after the first (priming) one, every 4th cycle.
    assert feed.updates == 501
    gaps = {round((b - a) / LOOP_DT_S) for a, b in itertools.pairwise(fused_at[1:])}
    assert gaps == {4}
    pose, ref_pose = feed.snapshot().pose, ref.pose
    assert pose.x == pytest.approx(ref_pose.x, abs=1e-12)
    assert pose.y == pytest.approx(ref_pose.y, abs=1e-12)
    assert pose.theta == pytest.approx(ref_pose.theta, abs=1e-12)
    # The merged deltas are the one-by-one deltas' sum (to float rounding of 2000 additions):
    # both trackers' angles moved by the same amount.
    for i, tracker in enumerate(feed_odom.encoders):
        assert tracker.angle_rad == angle_at_fuse[i]
        assert merged_at_fuse[i] == pytest.approx(tracker.angle_rad - start_angle[i], abs=1e-9)
    # And it followed the course: 2 s at about 0.4 m/s.
    assert 0.6 < pose.x < 1.0
    assert feed.snapshot().counters.updates_accepted == 500


def test_feed_builds_the_snapshot_only_for_a_reader(robot_config: RobotConfig) -> None:
    cfg = _fast(robot_config)
    odom = Odometry.from_config(cfg)
    feed = OdometryFeed(odom)
    wheels = FakeWheels(cfg, odom)
    for k in range(200):
        t = k * LOOP_DT_S
        wheels.step((0.3, 0.0, 0.0), LOOP_DT_S, (0.0, 0.0, 0.0, 0.0))
        feed(t, NO_RESULT, _rx(wheels, t))
    # 200 cycles, 51 wheel updates (at 0, then 3, 7, ... 199 ms: each point of the 4 ms grid
    # may be taken up to 0.4 of an interval early), nobody read: nothing built.
    assert feed.updates == 51
    assert feed.snapshot_builds == 0
    first = feed.snapshot()
    assert feed.snapshot() is first  # cached until the filter changes
    assert feed.snapshot_builds == 1
    t = 200 * LOOP_DT_S
    wheels.step((0.3, 0.0, 0.0), LOOP_DT_S, (0.0, 0.0, 0.0, 0.0))
    feed(t, NO_RESULT, _rx(wheels, t))  # a cycle with no update due: the estimate is the same
    assert feed.snapshot() is first
    for k in range(201, 205):
        t = k * LOOP_DT_S
        wheels.step((0.3, 0.0, 0.0), LOOP_DT_S, (0.0, 0.0, 0.0, 0.0))
        feed(t, NO_RESULT, _rx(wheels, t))
    second = feed.snapshot()
    assert second is not first
    assert second.stamp_s > first.stamp_s
    assert feed.snapshot_builds == 2


def test_feed_never_waits_for_the_filter_lock(robot_config: RobotConfig) -> None:
    # A reader or a pose holding the filter: the cycle returns at once (no command waits on
    # the odometry) and the next one fuses what it skipped (the samples merge).
    cfg = _fast(robot_config)
    odom = Odometry.from_config(cfg)
    feed = OdometryFeed(odom)
    wheels = FakeWheels(cfg, odom)
    feed(0.0, NO_RESULT, _rx(wheels, 0.0))
    primed = feed.snapshot()
    wheels.step((0.3, 0.0, 0.0), 0.01, (0.0, 0.0, 0.0, 0.0))
    with feed._filter_lock:
        feed(0.01, NO_RESULT, _rx(wheels, 0.01))
        # A reader (the recorder is one, on the loop thread) does not wait either: it gets the
        # snapshot built before.
        assert feed.snapshot() is primed
    assert feed.busy_cycles == 1
    assert feed.updates == 1
    feed(0.011, NO_RESULT, _rx(wheels, 0.011))
    assert feed.updates == 2
    assert feed.snapshot().pose.x == pytest.approx(0.003, abs=2e-4)


def test_default_max_update_hz(robot_config: RobotConfig) -> None:
    assert robot_config.odometry.max_update_hz == 250.0
    # At the default 100 Hz loop the limit never binds: every feedback is fused as it comes.
    assert 1.0 / robot_config.odometry.max_update_hz < 1.0 / robot_config.control.loop_hz
