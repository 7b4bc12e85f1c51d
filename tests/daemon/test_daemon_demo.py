"""The README's main job: ``python -m mecanum_drive.demo`` (what ./tools/demo runs) starts the
daemon with ``--simulate``, drives its course through the socket, and passes its error bounds."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]

REPO_ROOT = Path(__file__).resolve().parents[2]


def test_demo_drives_the_course_and_writes_the_plot(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "mecanum_drive.demo", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=180,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    for leg in ("forward", "strafe left", "rotate ccw", "diagonal", "arc", "stop"):
        assert leg in out
    assert "PASS: odometry within bounds" in out
    assert "simulate=True" in out
    plot = tmp_path / "demo_track.png"
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        assert "no plot written" in out
    else:
        assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
