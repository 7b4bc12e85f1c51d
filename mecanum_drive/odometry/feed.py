"""The odometry inside the daemon: fed by the control loop's cycles, read by the socket server.

:class:`OdometryFeed` is a :data:`mecanum_drive.runtime.loop.CycleObserver`: the loop thread
calls it after every cycle with the cycle's :class:`~mecanum_drive.bus.port.RxSnapshot`, and it
hands the filter each wheel's feedback sample once (by its reception stamp) and each new IMU
yaw rate.  Other threads read the latest immutable
:class:`~mecanum_drive.odometry.estimator.OdometrySnapshot` and ask for a reset, which the loop
thread applies at its next cycle.  An absolute pose (:meth:`OdometryFeed.add_pose`) is fused by
the calling thread, under the filter's lock, so its caller gets the outcome at once; the loop
thread holds the same lock while it feeds the filter (uncontended, except while a pose is
being fused: a replay of the history, about a millisecond per 0.1 s of it).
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


class OdometryFeed:
    """Feeds an :class:`~mecanum_drive.odometry.estimator.Odometry` from the loop (see the
    module docstring)."""

    def __init__(self, odometry: Odometry) -> None:
        self._odom = odometry
        self._lock = threading.Lock()
        # Held by whoever calls into the filter: the loop thread, or a thread adding a pose.
        self._filter_lock = threading.Lock()
        self._snapshot = odometry.snapshot()
        self._pending_reset: Pose2D | None = None
        self._last_stamp: dict[Wheel, float] = {}
        self._last_imu_s = -1.0
        self._outcomes: dict[UpdateOutcome, int] = {}
        self.resets = 0

    def __call__(self, now_s: float, result: CycleResult, snap: RxSnapshot) -> None:
        """One control cycle (loop thread only)."""
        del result  # the commanded twist is not an odometry input (feedback only)
        with self._filter_lock:
            self._cycle(now_s, snap)

    def _cycle(self, now_s: float, snap: RxSnapshot) -> None:
        with self._lock:
            reset, self._pending_reset = self._pending_reset, None
        changed = False
        if reset is not None:
            self._odom.reset(reset)
            self.resets += 1
            changed = True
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
        if samples:
            outcome = self._odom.update(now_s, samples)
            if outcome is not UpdateOutcome.NO_MEASUREMENT:
                changed = True
                with self._lock:
                    self._outcomes[outcome] = self._outcomes.get(outcome, 0) + 1
            changed |= not self._snapshot.initialized and self._odom.initialized
        imu = snap.imu
        if imu is not None and imu.stamp_s > self._last_imu_s:
            self._last_imu_s = imu.stamp_s
            if imu.valid:
                changed |= self._odom.update_yaw_rate(imu.stamp_s, imu.yaw_rate_radps)
        if changed:
            new = self._odom.snapshot()
            with self._lock:
                self._snapshot = new

    def snapshot(self) -> OdometrySnapshot:
        """The latest estimate (any thread)."""
        with self._lock:
            return self._snapshot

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
            new = self._odom.snapshot() if outcome is PoseOutcome.ACCEPTED else None
        if new is not None:
            with self._lock:
                self._snapshot = new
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
