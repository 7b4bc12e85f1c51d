"""tools/bench_odometry.py's quick smoke run: the real host path against the simulator, a table
and JSON, the same numbers for the same seed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tools import bench_odometry

pytestmark = pytest.mark.integration


def test_bench_odometry_quick_run_writes_its_table_and_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bench.json"
    args = ["--quick", "--case", "clean", "--case", "slip", "--json", str(out)]
    assert bench_odometry.main(args) == 0
    table = capsys.readouterr().out
    assert "ekf/dr" in table
    assert "EKF step" in table
    data = json.loads(out.read_text())
    cases = {c["case"]: c for c in data["cases"]}
    assert set(cases) == {"clean", "slip"}
    clean, slip = cases["clean"], cases["slip"]
    for case in (clean, slip):
        assert case["state"] == "ACTIVE"  # the drive armed and drove the whole course
        assert case["path_m"] > 0.5
    # Clean: both estimators within a few mm (quantisation and timing only).
    assert clean["ekf"]["max_pos_err_m"] < 0.005
    assert clean["dead_reckoning"]["max_pos_err_m"] < 0.005
    # A spinning wheel misleads dead reckoning; the gate names it and the EKF holds on.
    assert slip["dead_reckoning"]["final_pos_err_m"] > 0.01
    assert slip["ekf_over_dr_final"] < 0.5
    assert slip["slip_named_fraction"] > 0.5
    assert data["ekf_step"]["median_us"] > 0.0

    again = tmp_path / "again.json"
    assert bench_odometry.main(["--quick", "--case", "slip", "--json", str(again)]) == 0
    rerun = json.loads(again.read_text())["cases"][0]
    # Seeded and lock-step: the same run.  Not bit for bit: one CI run (a full session) gave
    # final errors 6e-5 apart (relative), which 40 standalone reruns under load, hash seeds and
    # a slowed reader thread never reproduced (cause not found; docs/odometry.md).  Another
    # seed moves the EKF's final error by 5 %.
    assert rerun["ekf"] == pytest.approx(slip["ekf"], rel=1e-3)
    assert rerun["dead_reckoning"] == pytest.approx(slip["dead_reckoning"], rel=1e-3)
