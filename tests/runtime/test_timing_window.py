"""The loop's timing windows: percentiles exact when computed, reused while at most 1 % of the
window is newer (each np.percentile over 10,000 samples cost the HIL guest's daemon several ms
at every health snapshot)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mecanum_drive.runtime import health
from mecanum_drive.runtime.health import TimingWindow


def test_empty_window_gives_nan() -> None:
    assert all(math.isnan(v) for v in TimingWindow(10).percentiles_s(50, 99))


def test_small_window_recomputes_at_every_sample() -> None:
    window = TimingWindow(10_000)
    for i in range(50):
        window.add(float(i))
        assert window.percentiles_s(50, 100) == (i / 2.0, float(i))


def test_full_window_reuses_its_percentiles_until_one_percent_is_new(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    window = TimingWindow(10_000)
    rng = np.random.default_rng(0)
    samples = rng.uniform(0.0, 1e-3, 10_000)
    for value in samples:
        window.add(float(value))
    first = window.percentiles_s(50, 99, 99.9)
    assert first == tuple(float(v) for v in np.percentile(samples, (50, 99, 99.9)))

    calls: list[int] = []
    original = np.percentile

    def counting(*args: object, **kwargs: object) -> object:
        calls.append(1)
        return original(*args, **kwargs)  # type: ignore[call-overload]

    monkeypatch.setattr(health.np, "percentile", counting)
    for _ in range(100):  # 1 % of the window: large values, which would move p99.9
        window.add(1.0)
        assert window.percentiles_s(50, 99, 99.9) == first
    assert calls == []
    window.add(1.0)  # the 101st new sample: recomputed over the window as it is now
    now = window.percentiles_s(50, 99, 99.9)
    assert calls == [1]
    expected = np.percentile(np.concatenate([samples[101:], np.ones(101)]), (50, 99, 99.9))
    assert now == tuple(float(v) for v in expected)
    assert now[2] == 1.0


def test_other_percentiles_are_not_served_from_the_cache() -> None:
    window = TimingWindow(10_000)
    for i in range(1_000):
        window.add(float(i))
    assert window.percentiles_s(50) == (499.5,)
    assert window.percentiles_s(100) == (999.0,)
