"""The odometry inside the daemon: fed by the control loop's cycles, read by the socket server.

:class:`OdometryFeed` is a :data:`mecanum_drive.runtime.loop.CycleObserver`: the loop thread
calls it after every cycle with the cycle's :class:`~mecanum_drive.bus.port.RxSnapshot`.  It
hands the filter the latest feedback sample of each wheel (by its reception stamp) when there
is a new one, but at most ``odometry.max_update_hz`` times a second: the encoder positions are
absolute, so the delta between two samples a few cycles apart is the sum of the deltas in
between (docs/odometry.md, "Update rate").  Each new IMU yaw rate is fused as it arrives.

Other threads read the latest immutable
:class:`~mecanum_drive.odometry.estimator.OdometrySnapshot`, built when a reader asks for it and
kept until the filter changes (a reader never waits for a pose's replay: it gets the snapshot
built before it), and ask for a reset, which the loop thread applies at its next
cycle.  An absolute pose (:meth:`OdometryFeed.add_pose`) is fused by the calling thread, under
the filter's lock, so its caller gets the outcome at once.  The loop thread never waits for
that lock: while a reader or a pose holds it (a pose's replay of the history takes about a
millisecond per 0.1 s of it), the cycle leaves the filter alone and the next one catches up
(the samples merge), so nothing here delays the next command.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

from mecanum_drive.bus.port import RxSnapshot
from mecanum_drive.command.controller import CycleResult
from mecanum_drive.core.se2 import Pose2D
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.odometry.estimator import (
    POSE_REJECTIONS,
    Odometry,
    OdometrySnapshot,
    PoseOutcome,
    UpdateOutcome,
    WheelSample,
)

#: A wheel update may come this fraction of an interval before its point on the rate's grid:
#: the loop's jitter does not push it one cycle later (0.4, not 0.5: no tie with a loop whose
#: period divides the interval, whose cycles fall on the half points).
_EARLY = 0.4


class OdometryFeed:
    """Feeds an :class:`~mecanum_drive.odometry.estimator.Odometry` from the loop (see the
    module docstring).

    :param odometry: the filter; from now on only this feed calls it.
    :param max_update_hz: most wheel updates per second (``odometry.max_update_hz``); default
        the filter's configuration.
    """

    def __init__(self, odometry: Odometry, max_update_hz: float | None = None) -> None:
        self._odom = odometry
        rate_hz = odometry.config.max_update_hz if max_update_hz is None else max_update_hz
        if not rate_hz > 0.0:
            raise ValueError(f"max_update_hz must be > 0, got {rate_hz!r}")
        self._interval_s = 1.0 / rate_hz
        # The next wheel update is due at this time of the loop's clock (a point of the rate's
        # grid less _EARLY of an interval; on average still at most max_update_hz).
        self._due_s = -float("inf")
        self._lock = threading.Lock()
        # Held by whoever calls into the filter or reads it: the loop thread, a thread adding a
        # pose, a reader building the snapshot.
        self._filter_lock = threading.Lock()
        # The latest snapshot built, and whether the filter changed since (both written under
        # the filter lock; a reader that finds the lock busy takes the reference as it is).
        self._snapshot: OdometrySnapshot | None = None
        self._stale = True
        self._pending_reset: Pose2D | None = None
        self._last_stamp: dict[Wheel, float] = {}
        self._last_imu_s = -1.0
        self._outcomes: dict[UpdateOutcome, int] = {}
        self.resets = 0
        #: Wheel updates handed to the filter (each with every wheel's latest new sample).
        self.updates = 0
        #: Snapshots built (one per reader's request after a change of the filter).
        self.snapshot_builds = 0
        #: Cycles that left the filter alone because another thread held it.
        self.busy_cycles = 0

    def __call__(self, now_s: float, result: CycleResult, snap: RxSnapshot) -> None:
        """One control cycle (loop thread only)."""
        del result  # the commanded twist is not an odometry input (feedback only)
        imu = snap.imu
        imu_new = imu is not None and imu.stamp_s > self._last_imu_s
        if now_s < self._due_s and not imu_new and self._pending_reset is None:
            return  # the common cycle at a high loop rate: nothing due
        if not self._filter_lock.acquire(blocking=False):
            self.busy_cycles += 1  # a pose or a reader holds the filter: the next cycle
            return
        try:
            self._cycle(now_s, snap)
        finally:
            self._filter_lock.release()

    def _cycle(self, now_s: float, snap: RxSnapshot) -> None:
        with self._lock:
            reset, self._pending_reset = self._pending_reset, None
        changed = False
        if reset is not None:
            self._odom.reset(reset)
            self.resets += 1
            changed = True
        if now_s >= self._due_s:
            changed |= self._wheels(now_s, snap)
        imu = snap.imu
        if imu is not None and imu.stamp_s > self._last_imu_s:
            self._last_imu_s = imu.stamp_s
            if imu.valid:
                changed |= self._odom.update_yaw_rate(imu.stamp_s, imu.yaw_rate_radps)
        if changed:
            self._stale = True

    def _wheels(self, now_s: float, snap: RxSnapshot) -> bool:
        """Hand the filter each wheel's latest new sample; True when the estimate changed."""
        samples: dict[Wheel, WheelSample | None] = {}
        for wheel in WHEEL_ORDER:
            fb = snap.feedback.get(wheel)
            if fb is None or self._last_stamp.get(wheel) == fb.stamp_s:
                continue
            self._last_stamp[wheel] = fb.stamp_s
            # The board's own sample time, when the frame carries one, times the displacement
            # (docs N4); the host's sample time orders the samples and times the measurement.
            samples[wheel] = WheelSample(
                fb.position_counts, fb.velocity_radps, fb.sample_s, fb.board_time_s
            )
        if not samples:
            return False  # nothing new: due again at the next cycle
        # On the grid of the rate while the loop keeps up; a late update starts a new one.
        interval_s = self._interval_s
        due_s = self._due_s + interval_s
        self._due_s = due_s if due_s > now_s else now_s + (1.0 - _EARLY) * interval_s
        self.updates += 1
        outcome = self._odom.update(now_s, samples)
        if outcome is not UpdateOutcome.NO_MEASUREMENT:
            with self._lock:
                self._outcomes[outcome] = self._outcomes.get(outcome, 0) + 1
        # Even without a measurement the counters or the start may have changed.
        return True

    def snapshot(self) -> OdometrySnapshot:
        """The latest estimate (any thread, the loop's observers too): built at the first
        request after a change.

        Never waits for a pose's replay: while the filter is busy (a pose, another reader
        building) this returns the snapshot built before (what a reader got before the pose
        either way).
        """
        if not self._filter_lock.acquire(blocking=False):
            snap = self._snapshot
            if snap is not None:
                return snap
            self._filter_lock.acquire()  # nothing built yet: wait for the first
        try:
            snap = self._snapshot
            if snap is None or self._stale:
                snap = self._snapshot = self._odom.snapshot()
                self._stale = False
                self.snapshot_builds += 1
            return snap
        finally:
            self._filter_lock.release()

    def outcomes(self) -> dict[UpdateOutcome, int]:
        """How many wheel measurements were fused, down-weighted, rejected ... so far (any
        thread); updates without a measurement are not counted."""
        with self._lock:
            return dict(self._outcomes)

    def request_reset(self, pose: Pose2D) -> None:
        """Re-anchor the pose at the next control cycle (any thread)."""
        with self._lock:
            self._pending_reset = pose

    def add_pose(
        self, stamp_s: float, pose: Pose2D, covariance: Sequence[Sequence[float]]
    ) -> PoseOutcome:
        """Fuse an absolute pose at its time now (any thread; see the module docstring).

        :param stamp_s: when it was taken, on the loop's clock, s.
        :param covariance: 3 x 3 over (x, y, theta), m^2 and rad^2.
        """
        with self._filter_lock:
            outcome = self._odom.add_pose(stamp_s, pose, covariance)
            # A refusal is counted too: the next reader gets a new snapshot either way.
            self._stale = True
        return outcome


def odometry_to_dict(snap: OdometrySnapshot) -> dict[str, Any]:
    """The ``odometry`` payload of the socket API (docs/api.md), nav_msgs/Odometry-shaped."""
    c = snap.counters
    qx, qy, qz, qw = snap.orientation_quaternion
    return {
        "stamp_s": snap.stamp_s,
        "frame_id": snap.frame_id,
        "child_frame_id": snap.child_frame_id,
        "initialized": snap.initialized,
        "pose": {"x": snap.pose.x, "y": snap.pose.y, "theta": snap.pose.theta},
        "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
        "twist": {"vx": snap.twist.vx, "vy": snap.twist.vy, "wz": snap.twist.wz},
        "pose_covariance": list(snap.pose_covariance),
        "twist_covariance": list(snap.twist_covariance),
        "suspected_slip_wheel": (
            None if snap.suspected_slip_wheel is None else snap.suspected_slip_wheel.value
        ),
        "counters": {
            "updates_accepted": c.updates_accepted,
            "updates_downweighted": c.updates_downweighted,
            "updates_rejected": c.updates_rejected,
            "wheel_exclusions": dict(
                zip((w.value for w in WHEEL_ORDER), c.wheel_exclusions, strict=True)
            ),
            "three_wheel_updates": c.three_wheel_updates,
            "encoder_resyncs": c.encoder_resyncs,
            "encoder_gaps": c.encoder_gaps,
            "ignored_samples": c.ignored_samples,
            "imu_accepted": c.imu_accepted,
            "imu_rejected": c.imu_rejected,
            "covariance_clamps": c.covariance_clamps,
            "numerical_faults": c.numerical_faults,
            "imu_overrides": c.imu_overrides,
            "poses_accepted": c.poses_accepted,
            "pose_rejections": dict(
                zip((r.value for r in POSE_REJECTIONS), c.pose_rejections, strict=True)
            ),
        },
        "gyro_bias_radps": snap.gyro_bias_radps,
        "imu_yaw_override": snap.imu_yaw_override,
    }
