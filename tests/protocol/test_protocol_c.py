"""The generated C codec and mecanum_e2e.c agree with every vector (compiled and run here)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

C_DIR = Path(__file__).resolve().parents[2] / "firmware_proto" / "c"
SOURCES = ["mecanum.c", "mecanum_e2e.c", "test_vectors.c"]
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O1"]


def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        if os.environ.get("CI") == "true":
            pytest.fail("no C compiler (cc) found: CI must compile the C codec")
        pytest.skip("no C compiler (cc) found")
    return cc


def test_c_codec_agrees_with_every_vector(tmp_path: Path) -> None:
    cc = _compiler()
    binary = tmp_path / "test_vectors"
    build = subprocess.run(
        [cc, *FLAGS, "-I", str(C_DIR), *(str(C_DIR / s) for s in SOURCES), "-o", str(binary),
         "-lm"],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
    )  # fmt: skip
    assert build.returncode == 0, f"compile failed:\n{build.stderr}"
    assert build.stderr == "", build.stderr  # no warnings at all
    run = subprocess.run([str(binary)], check=False, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, f"{run.stdout}\n{run.stderr}"
    assert run.stderr == ""
    assert "0 failures" in run.stdout
