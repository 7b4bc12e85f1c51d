"""``mecanum-drive sim-inject`` against a control socket: every problem of an event is named."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator

import pytest

from mecanum_drive.cli.shell import EXIT_USAGE, main
from mecanum_drive.sim.control import SimControlServer


@pytest.fixture
def control_socket() -> Iterator[str]:
    """A control socket served without a simulator behind it: a refused request never reaches
    the runner, so none is needed."""
    directory = tempfile.mkdtemp(prefix="siminject-")
    path = os.path.join(directory, "sim.sock")
    try:
        with SimControlServer(path, runner=None):
            yield path
    finally:
        os.rmdir(directory)


@pytest.mark.integration
def test_sim_inject_bad_fault_and_wheel_typo_names_both_keys(
    control_socket: str, capsys: pytest.CaptureFixture[str]
) -> None:
    event = "{fault: silense, wheel: rear_rigth}"
    status = main(["sim-inject", "--control", control_socket, event])
    err = capsys.readouterr().err
    assert status == EXIT_USAGE
    # One line (the shell's rule), naming both keys with what was expected.
    lines = [line for line in err.splitlines() if line.startswith("mecanum-drive: error:")]
    assert lines == [
        "mecanum-drive: error: refused: fault: got 'silense' (str), expected one of silence, "
        "latch_fault, freeze_encoder, slip, corrupt, latency, reboot; did you mean 'silence'?; "
        "refused: wheel: got 'rear_rigth' (str), expected one of front_left, front_right, "
        "rear_left, rear_right, all; did you mean 'rear_right'?"
    ]
