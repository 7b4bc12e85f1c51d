"""The names of the four wheels and the one order in which arrays hold them.

Wheels are named everywhere in this package.  Where numpy needs an array, :data:`WHEEL_ORDER`
is the order, and :meth:`WheelSpeeds.as_array` / :meth:`WheelSpeeds.from_array` are the only
conversions.
"""

from __future__ import annotations

import enum
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt


class Wheel(enum.StrEnum):
    """A wheel of the four-mecanum robot (REP-103 body frame: x forward, y left)."""

    FRONT_LEFT = "front_left"
    FRONT_RIGHT = "front_right"
    REAR_LEFT = "rear_left"
    REAR_RIGHT = "rear_right"


#: The one order in which arrays hold per-wheel values.
WHEEL_ORDER: tuple[Wheel, ...] = (
    Wheel.FRONT_LEFT,
    Wheel.FRONT_RIGHT,
    Wheel.REAR_LEFT,
    Wheel.REAR_RIGHT,
)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class WheelSpeeds:
    """Angular speeds of the four wheels in rad/s; positive rolls the robot forward."""

    front_left: float
    front_right: float
    rear_left: float
    rear_right: float

    def __getitem__(self, wheel: Wheel) -> float:
        value: float = getattr(self, wheel.value)
        return value

    def __iter__(self) -> Iterator[float]:
        return iter(self.as_tuple())

    def as_tuple(self) -> tuple[float, float, float, float]:
        """The four speeds in :data:`WHEEL_ORDER`."""
        return (self.front_left, self.front_right, self.rear_left, self.rear_right)

    def as_array(self) -> FloatArray:
        """The four speeds as a float64 array in :data:`WHEEL_ORDER`."""
        return np.array(self.as_tuple(), dtype=np.float64)

    def as_dict(self) -> dict[str, float]:
        """The four speeds keyed by wheel name."""
        return {w.value: self[w] for w in WHEEL_ORDER}

    @classmethod
    def from_array(cls, values: npt.ArrayLike) -> WheelSpeeds:
        """Build from four values in :data:`WHEEL_ORDER`."""
        arr = np.asarray(values, dtype=np.float64).reshape(-1)
        if arr.shape != (4,):
            raise ValueError(f"expected 4 wheel values, got shape {arr.shape}")
        return cls(float(arr[0]), float(arr[1]), float(arr[2]), float(arr[3]))

    @classmethod
    def from_mapping(cls, values: Mapping[Wheel | str, float]) -> WheelSpeeds:
        """Build from a mapping keyed by wheel (or wheel name)."""
        lookup = {str(k): float(v) for k, v in values.items()}
        missing = [w.value for w in WHEEL_ORDER if w.value not in lookup]
        if missing:
            raise KeyError(f"missing wheels: {', '.join(missing)}")
        return cls(*(lookup[w.value] for w in WHEEL_ORDER))

    @classmethod
    def zero(cls) -> WheelSpeeds:
        """All four wheels at rest."""
        return cls(0.0, 0.0, 0.0, 0.0)
