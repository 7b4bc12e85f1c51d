"""The optional chassis IMU: the true yaw rate, with bias and noise, as ``ImuYawRate`` frames.

Pure: the robot calls :meth:`ImuSensor.sample` at the times :meth:`ImuSensor.next_event_s`
names (``firmware.imu_period_s`` apart, on an absolute schedule from power-up) with the true yaw
rate of the body over the ground.
"""

from __future__ import annotations

import numpy as np

from firmware_proto.codec import Codec
from firmware_proto.counter import AliveCounter
from firmware_proto.messages import ImuYawRate


class ImuSensor:
    """A yaw-rate gyro on the chassis.

    :param period_s: frame period, s.
    :param codec: the firmware_proto codec.
    :param rng: the generator of the measurement noise.
    :param noise_radps: 1-sigma white noise, rad/s.
    :param bias_radps: constant bias, rad/s.
    """

    def __init__(
        self,
        period_s: float,
        codec: Codec,
        rng: np.random.Generator,
        *,
        noise_radps: float = 0.0,
        bias_radps: float = 0.0,
    ) -> None:
        if not period_s > 0.0:
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        self._period_s = period_s
        self._codec = codec
        self._rng = rng
        self._noise_radps = noise_radps
        self._bias_radps = bias_radps
        # What the DBC's YawRate signal carries: the measurement saturates to it.
        self._range_radps = codec.field_range(ImuYawRate, "yaw_rate_radps")
        self._counter = AliveCounter()
        self._origin_s = 0.0
        self._slot = 0
        self.frames_sent = 0

    def power_up(self, now_s: float) -> None:
        """Start the schedule at ``now_s``."""
        self._origin_s = now_s
        self._slot = 0

    def next_event_s(self) -> float:
        """When the next frame is due, s."""
        return self._origin_s + self._slot * self._period_s

    def sample(self, yaw_rate_radps: float) -> tuple[int, bytes]:
        """The frame for the slot now due, measuring the true ``yaw_rate_radps`` (rad/s)."""
        noise = float(self._rng.normal(0.0, self._noise_radps)) if self._noise_radps > 0 else 0.0
        measured = yaw_rate_radps + self._bias_radps + noise
        low, high = self._range_radps
        measured = min(max(measured, low), high)
        self._slot += 1
        self.frames_sent += 1
        return self._codec.encode(
            ImuYawRate(yaw_rate_radps=measured, valid=True, counter=self._counter.next())
        )
