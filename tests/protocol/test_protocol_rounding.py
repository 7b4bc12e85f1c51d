"""One rounding rule for scaled signals, in both codecs (firmware_proto/rounding.py).

The issue's finding: at half-LSB values the Python codec rounded a tie to even, the generated C
away from zero (24.125 V -> 96 vs 97).  The rule is C's: a tie goes away from zero, the value
computed as ``(value - offset) / scale`` in double precision.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
from decimal import Decimal
from typing import Any

import pytest

from firmware_proto.codec import default_codec
from firmware_proto.errors import ValueRangeError
from firmware_proto.generate import PACKAGE_DIR, scaled_vectors
from firmware_proto.messages import (
    BoardState,
    CommandMode,
    FaultFlags,
    FeedbackFlags,
    ImuYawRate,
    Message,
    WheelCommand,
    WheelFeedback,
    WheelStatus,
)
from firmware_proto.rounding import round_half_away_from_zero, scaled_to_raw
from tests.protocol.cbuild import CODEC_SOURCES, TEST_C_DIR, CBuild

SCALED = json.loads((PACKAGE_DIR / "vectors" / "mecanum_vectors.json").read_text("utf-8"))["scaled"]

#: (the grid program's signal index, template message, field, DBC signal); the templates are
#: those of tests/protocol/c/grid_encode.c.
GRID_SIGNALS: tuple[tuple[int, Message, str, str], ...] = (
    (0, WheelCommand(0, 0.0, CommandMode.VELOCITY, 0), "velocity_radps", "VelocitySetpoint"),
    (
        1,
        WheelStatus(0, BoardState.IDLE, FaultFlags(0), 24.0, 0.0, 25.0, 1, 0, 0, 0),
        "bus_voltage_v",
        "BusVoltage",
    ),
    (
        2,
        WheelStatus(0, BoardState.IDLE, FaultFlags(0), 24.0, 0.0, 25.0, 1, 0, 0, 0),
        "motor_current_a",
        "MotorCurrent",
    ),
    (
        3,
        WheelStatus(0, BoardState.IDLE, FaultFlags(0), 24.0, 0.0, 25.0, 1, 0, 0, 0),
        "temperature_c",
        "Temperature",
    ),
    (4, WheelFeedback(0, 0, 0.0, FeedbackFlags(0), 0), "velocity_radps", "Velocity"),
    (5, ImuYawRate(0.0, True, 0), "yaw_rate_radps", "YawRate"),
    (6, WheelFeedback(0, 0, 0.0, FeedbackFlags(0), 0), "sample_time_s", "SampleTime"),
)


def test_round_half_away_from_zero_rounds_ties_away_from_zero() -> None:
    assert [round_half_away_from_zero(x) for x in (0.5, 1.5, 2.5, -0.5, -1.5, -2.5)] == [
        1,
        2,
        3,
        -1,
        -2,
        -3,
    ]
    # Just inside a tie stays on its side: the fraction is computed exactly.
    assert round_half_away_from_zero(math.nextafter(0.5, 0.0)) == 0
    assert round_half_away_from_zero(math.nextafter(-0.5, 0.0)) == 0
    assert round_half_away_from_zero(4503599627370497.0) == 4503599627370497  # 2^52 + 1
    assert round_half_away_from_zero(-0.0) == 0
    with pytest.raises(ValueError, match="NaN"):
        round_half_away_from_zero(math.nan)
    with pytest.raises(OverflowError, match="infinity"):
        round_half_away_from_zero(math.inf)


def test_scaled_to_raw_gives_the_issue_values() -> None:
    # The issue's examples: C's values, which Python now gives too.
    assert scaled_to_raw(24.125, 0.25, 0.0) == 97
    assert scaled_to_raw(-3.125, 0.25, 0.0) == -13
    assert scaled_to_raw(20.5, 1.0, -40.0) == 61
    assert scaled_to_raw(0.0025, 0.001, 0.0) == 3


@pytest.mark.parametrize("vector", SCALED, ids=[v["name"] for v in SCALED])
def test_python_codec_encodes_every_scaled_vector(vector: dict[str, Any]) -> None:
    """Every scaled-signal vector: half-LSB ties, saturation ends, the sign boundary."""
    codec = default_codec()
    template = next(t for _, t, f, s in GRID_SIGNALS if s == vector["signal"])
    changes: dict[str, Any] = {vector["field"]: vector["value"]}
    message = dataclasses.replace(template, **changes)
    if vector["raw"] is None:
        with pytest.raises(ValueRangeError):
            codec.encode(message)
        return
    _, data = codec.encode(message)
    raw = codec.database.decode_message(
        vector["message"], data, scaling=False, decode_choices=False
    )[vector["signal"]]
    assert raw == vector["raw"]


def test_scaled_vectors_cover_ties_saturation_and_sign_for_every_scaled_signal() -> None:
    by_signal: dict[str, set[str]] = {}
    for vector in SCALED:
        by_signal.setdefault(vector["signal"], set()).add(vector["name"].split("/")[1])
    assert set(by_signal) == {s for _, _, _, s in GRID_SIGNALS}
    for signal, labels in by_signal.items():
        assert {"tie-0.5", "tie-2.5", "max", "min", "max-plus-0.4-lsb", "zero"} <= labels, signal
        assert {"above-max", "below-min", "minus-0.4-lsb"} <= labels, signal
    for signal in ("VelocitySetpoint", "MotorCurrent", "Velocity", "YawRate"):
        assert {"tie-minus-0.5", "tie-minus-2.5", "negative-zero"} <= by_signal[signal]
    assert scaled_vectors(default_codec()) == SCALED


#: Half-LSB steps near the ends and around zero that the grid takes one by one; in between it
#: takes every GRID_STRIDE-th (odd: ties and raw values alike).
GRID_DENSE_HALF_STEPS = 2000
GRID_STRIDE = 7


def _grid() -> list[tuple[int, Message, float]]:
    """Half-LSB ties and raw values of every scaled signal across its whole range (all of them
    for the 8-bit signals; for the 16-bit ones all near the ends and zero, every
    GRID_STRIDE-th elsewhere), and the issue's examples, each as the decimal a user types
    (the double nearest to it)."""
    codec = default_codec()
    out: list[tuple[int, Message, float]] = []
    for index, template, _field, signal in GRID_SIGNALS:
        lay = codec.signal_layouts(type(template).__name__)[signal]
        scale, offset = Decimal(repr(lay.scale)), Decimal(repr(lay.offset))
        low, high = 2 * lay.raw_min, 2 * lay.raw_max
        dense = GRID_DENSE_HALF_STEPS
        for half_steps in range(low, high + 1):
            near = min(half_steps - low, high - half_steps, abs(half_steps)) < dense
            if near or half_steps % GRID_STRIDE == 0:
                out.append((index, template, float(Decimal(half_steps) / 2 * scale + offset)))
    issue = [(1, 24.125), (2, -3.125), (3, 20.5), (0, 0.0025)]
    out += [(i, GRID_SIGNALS[i][1], value) for i, value in issue]
    return out


def test_c_and_python_codecs_encode_the_half_lsb_grid_byte_for_byte(c_build: CBuild) -> None:
    """The issue's check, over every scaled signal's range: the issue found 229 of 965 values
    differing; before the fix, 18,346 of this grid's 78,280 did."""
    program = c_build.program("grid_encode", (*CODEC_SOURCES, TEST_C_DIR / "grid_encode.c"))
    codec = default_codec()
    grid = _grid()
    python_frames = []
    for index, template, value in grid:
        field = GRID_SIGNALS[index][2]
        changes: dict[str, Any] = {field: value}
        _, data = codec.encode(dataclasses.replace(template, **changes))
        python_frames.append(data.hex(" "))
    run = subprocess.run(
        [str(program)],
        input="".join(f"{index} {value!r}\n" for index, _, value in grid),
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    c_frames = run.stdout.splitlines()
    assert len(c_frames) == len(grid)
    differing = [
        (GRID_SIGNALS[index][3], value, p, c)
        for (index, _, value), p, c in zip(grid, python_frames, c_frames, strict=True)
        if p != c
    ]
    assert differing == [], f"{len(differing)} of {len(grid)} differ, e.g. {differing[:5]}"
    assert tuple(repr(v) for _, _, v in grid[-4:]) == ("24.125", "-3.125", "20.5", "0.0025")
    # The issue's values as C encodes them: 97, -13 (0xF3), 61 (0x3D); 3 mrad/s.
    assert c_frames[-4].split()[4] == "61"
    assert c_frames[-3].split()[5] == "f3"
    assert c_frames[-2].split()[6] == "3d"
    assert c_frames[-1].split()[2:] == ["03", "00"]
