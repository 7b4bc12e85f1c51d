"""The C board logic: its own test program, the Cortex-M4F build and the static analyser.

``firmware_proto/c/board/test_board.c`` has one case per normative rule of
firmware_proto/README.md; it is compiled once per session at the firmware's warning level
(``-Wall -Wextra -Werror -Wconversion -pedantic``) and run.  ``tools/board-target`` builds the
board logic for a Cortex-M4F and prints its size; cppcheck must find nothing in it.  The tools
install themselves (``tools/c-toolchain``); under ``CI=true`` a tool that cannot be had fails.
"""

from __future__ import annotations

import re
import subprocess

from tests.protocol.cbuild import BOARD_DIR, BOARD_SOURCES, C_DIR, REPO_ROOT, CBuild, require_tool

#: The README's rule sections, each of which test_board.c must have a case for.
RULE_SECTIONS = (
    "states",
    "commands",
    "frame checks",
    "command timeout",
    "e-stop",
    "faults",
    "cyclic",
    "reboot",
)


def test_c_board_passes_one_case_per_rule(c_build: CBuild) -> None:
    program = c_build.program("test_board", (*BOARD_SOURCES, BOARD_DIR / "test_board.c"))
    run = subprocess.run([str(program)], check=False, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, f"{run.stdout}\n{run.stderr}"
    assert run.stderr == ""
    match = re.search(r"(\d+) cases, (\d+) checks, 0 failures", run.stdout)
    assert match is not None, run.stdout
    source = (BOARD_DIR / "test_board.c").read_text(encoding="utf-8")
    names = re.findall(r'begin\("([a-z -]+):', source)
    assert set(RULE_SECTIONS) <= set(names), set(RULE_SECTIONS) - set(names)
    print(run.stdout.strip())


def test_board_builds_for_cortex_m4f_without_a_warning() -> None:
    require_tool("arm", "arm-none-eabi-gcc")
    run = subprocess.run(
        [str(REPO_ROOT / "tools" / "board-target")],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert run.stderr == "", run.stderr  # not a single diagnostic
    print(run.stdout)
    sizes = {
        fields[5]: (int(fields[0]), int(fields[1]), int(fields[2]))
        for fields in (line.split() for line in run.stdout.splitlines())
        if len(fields) == 6 and fields[0].isdigit()
    }
    assert set(sizes) == {"mecanum.o", "mecanum_e2e.o", "board.o", "board.elf"}
    text, data, bss = sizes["board.elf"]
    # A small part: it must fit the smallest Cortex-M4F parts with room to spare.
    assert text + data < 32 * 1024, sizes
    assert data + bss < 4 * 1024, sizes


def test_cppcheck_finds_nothing_in_the_board_logic() -> None:
    cppcheck = require_tool("cppcheck", "cppcheck")
    run = subprocess.run(
        [
            cppcheck,
            "--enable=warning,style,performance,portability",
            "--std=c99",
            "--error-exitcode=1",
            "--quiet",
            "--inline-suppr",
            "-I",
            str(C_DIR),
            "-I",
            str(BOARD_DIR),
            str(BOARD_DIR / "board.c"),
            str(C_DIR / "mecanum_e2e.c"),
            str(C_DIR / "mecanum.c"),
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert run.stderr == "", run.stderr
