"""tools/bench_loop.py's baseline option: the baseline tree, and the figures it prints (the
measurement itself needs the boards' process and seconds of wall time: run the tool)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from tools import bench_loop


def test_resolve_rev_gives_a_commit() -> None:
    assert re.fullmatch(r"[0-9a-f]{40}", bench_loop.resolve_rev("HEAD"))
    with pytest.raises(SystemExit, match="--baseline-rev no-such-rev"):
        bench_loop.resolve_rev("no-such-rev")


def test_baseline_tree_checks_out_the_commit_and_removes_it(tmp_path: Path) -> None:
    head = bench_loop.resolve_rev("HEAD")
    with bench_loop.baseline_tree(head, tmp_path) as tree:
        assert (tree / "mecanum_drive" / "odometry" / "feed.py").is_file()
        assert (tree / "tools" / "bench_loop.py").is_file()
    assert not tree.exists()


def test_ratios_are_ours_over_before() -> None:
    ours = {"cpu_per_cycle_us": 300.0, "missed_per_10k": 0.0, "lateness_p99_us": 90.0}
    before = {"cpu_per_cycle_us": 600.0, "missed_per_10k": 0.0, "lateness_p99_us": 120.0}
    q = bench_loop.ratios(ours, before)
    assert q["cpu_per_cycle_us"] == 0.5
    assert q["lateness_p99_us"] == 0.75
    assert math.isnan(q["missed_per_10k"])  # 0 / 0: no ratio


def test_mean_of_repeats_keeps_a_fault_visible() -> None:
    a = {"cpu_per_cycle_us": 100.0, "cycles": 10, "state": "ACTIVE"}
    b = {"cpu_per_cycle_us": 200.0, "cycles": 20, "state": "FAULT"}
    out = bench_loop.mean_of([a, b])
    assert out["cpu_per_cycle_us"] == 150.0
    assert out["cycles"] == 15.0
    assert out["state"] == "FAULT"
    assert out["repeats"] == [a, b]
    failed = bench_loop.mean_of([{"error": "drive did not arm"}, a])
    assert failed["cpu_per_cycle_us"] == 100.0
    assert failed["state"] == "error"
