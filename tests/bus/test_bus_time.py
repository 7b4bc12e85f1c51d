"""A frame's bus timestamp on the monotonic clock (mecanum_drive.bus.timestamps)."""

from __future__ import annotations

import pytest

from mecanum_drive.bus.timestamps import (
    MAX_BUS_STAMP_AGE_S,
    MAX_BUS_STAMP_LEAD_S,
    bus_stamp_on_monotonic,
)

NOW_S = 100.0  # monotonic
WALL_S = 1_800_000_000.0  # the wall clock, read with it


def test_a_frame_stamped_earlier_maps_by_the_clock_offset() -> None:
    assert bus_stamp_on_monotonic(WALL_S - 0.25, NOW_S, WALL_S) == pytest.approx(NOW_S - 0.25)


def test_a_stamp_a_little_ahead_of_the_reading_is_the_reading() -> None:
    # The two clocks are read microseconds apart: a frame can look stamped just after now.
    assert bus_stamp_on_monotonic(WALL_S + 0.5 * MAX_BUS_STAMP_LEAD_S, NOW_S, WALL_S) == NOW_S


@pytest.mark.parametrize(
    "timestamp_s",
    [
        0.0,  # no timestamp
        WALL_S - MAX_BUS_STAMP_AGE_S - 0.01,  # older than plausible
        WALL_S + 2.0 * MAX_BUS_STAMP_LEAD_S,  # from the future
        12.5,  # a device clock of its own epoch (seconds since its power-up)
    ],
)
def test_a_missing_or_implausible_stamp_is_not_used(timestamp_s: float) -> None:
    assert bus_stamp_on_monotonic(timestamp_s, NOW_S, WALL_S) is None
