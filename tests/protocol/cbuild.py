"""Builds the C programs of the protocol tests, once per session (``c_build`` fixture).

Every program is compiled with the firmware's warning level (:data:`WARNINGS`, ``-Werror``) and
must compile without a single diagnostic.  A missing compiler is installed by
``tools/c-toolchain``; where it cannot be, the test is skipped, except under ``CI=true``, where
that is a failure (the C side is part of the contract).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
C_DIR = REPO_ROOT / "firmware_proto" / "c"
BOARD_DIR = C_DIR / "board"
TEST_C_DIR = Path(__file__).resolve().parent / "c"
TOOLCHAIN = REPO_ROOT / "tools" / "c-toolchain"
#: The warning level of every C file of the firmware, host and target alike.
WARNINGS = ("-Wall", "-Wextra", "-Werror", "-Wconversion", "-pedantic")
#: Host builds (C99, or C11 for the SocketCAN program): no floating-point contraction, so that
#: the doubles are computed operation by operation as Python computes them (the trace
#: comparison is byte for byte).
HOST_FLAGS = (*WARNINGS, "-O1", "-ffp-contract=off")
CODEC_SOURCES = (C_DIR / "mecanum.c", C_DIR / "mecanum_e2e.c")
BOARD_SOURCES = (*CODEC_SOURCES, BOARD_DIR / "board.c")


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in {"true", "1"}


def require_tool(kind: str, command: str) -> str:
    """The path of ``command``, installed by ``tools/c-toolchain KIND`` when missing.

    Skips the test when it cannot be had, fails it under ``CI=true``.
    """
    found = shutil.which(command)
    if found is None:
        run = subprocess.run(
            [str(TOOLCHAIN), kind], check=False, capture_output=True, text=True, timeout=900
        )
        found = shutil.which(command)
        if found is None:
            message = (
                f"{command} is missing and tools/c-toolchain {kind} could not install it "
                f"(exit {run.returncode}): {run.stderr.strip()}"
            )
            if in_ci():
                pytest.fail(f"{message} [CI: failing, not skipping]", pytrace=False)
            pytest.skip(message)
    return found


@dataclass
class CBuild:
    """Compiles programs into ``directory`` on first request; remembers each one."""

    directory: Path
    cc: str
    programs: dict[str, Path] = field(default_factory=dict)
    #: Seconds spent compiling, by program (reported by the tests that measure it).
    seconds: dict[str, float] = field(default_factory=dict)

    def program(
        self,
        name: str,
        sources: tuple[Path, ...],
        *,
        include: tuple[Path, ...] = (),
        std: str = "c99",
    ) -> Path:
        """The binary ``name`` built from ``sources`` (with the codec's, the board's and
        ``include`` directories on the include path), in C99 unless ``std`` says otherwise."""
        if name in self.programs:
            return self.programs[name]
        binary = self.directory / name
        start = time.perf_counter()
        build = subprocess.run(
            [
                self.cc,
                f"-std={std}",
                *HOST_FLAGS,
                *(f"-I{d}" for d in (C_DIR, BOARD_DIR, *include)),
                *(str(s) for s in sources),
                "-o",
                str(binary),
                "-lm",
            ],
            check=False,
            capture_output=True,
            text=True,
            timeout=300,
        )
        self.seconds[name] = time.perf_counter() - start
        assert build.returncode == 0, f"compiling {name} failed:\n{build.stderr}"
        assert build.stderr == "", f"{name}: the compiler warned:\n{build.stderr}"
        self.programs[name] = binary
        return binary
