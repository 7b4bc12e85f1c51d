"""The one rounding rule from a physical value to a scaled signal's raw value.

``raw = round_half_away_from_zero((value - offset) / scale)``, evaluated in IEEE 754 double
precision exactly in that order (a subtraction where the offset is not 0, a division where the
scale is not 1): what C's ``round()`` does to the expression that cantools' ``generate_c_source
--use-round`` writes into ``c/mecanum.c`` (``round(value / 0.001)``, ``round(value - -40.0)``).
A value exactly half-way between two raw values goes to the one further from zero (24.125 V in
0.25 V steps is raw 97, -3.125 A is raw -13).  Python's built-in :func:`round` goes to the even
one instead, and ``value * 1000`` can round differently from ``value / 0.001``; the compiled
codec (:mod:`firmware_proto.compiler`) therefore inlines this function's arithmetic, and the
tests hold both codecs to it on a grid of half-LSB values (firmware_proto/README.md,
"Resolution and range").
"""

from __future__ import annotations

import math


def round_half_away_from_zero(value: float) -> int:
    """C's ``round()``: the nearest integer, a tie away from zero.

    :raises ValueError: ``value`` is NaN.
    :raises OverflowError: ``value`` is infinite.
    """
    whole = math.trunc(value)
    # value - trunc(value) is exact in binary floating point: no tie is lost to rounding.
    fraction = value - whole
    if fraction >= 0.5:
        return whole + 1
    if fraction <= -0.5:
        return whole - 1
    return whole


def scaled_to_raw(value: float, scale: float, offset: float) -> int:
    """The raw value of a physical ``value`` of a signal with ``scale`` and ``offset``
    (unchecked: the caller checks the signal's range).

    :raises ValueError: ``value`` is NaN.
    :raises OverflowError: ``value`` is infinite.
    """
    x = float(value)
    if offset != 0.0:
        x = x - offset
    if scale != 1.0:
        x = x / scale
    return round_half_away_from_zero(x)
