"""The fuzzers' checker (tools/fuzz_checks.py) fails on what it must catch: a bad WheelCommand,
a wrong counter, an exception escaping a thread."""

from __future__ import annotations

import math
import threading

import pytest

from firmware_proto.messages import CommandMode, EStop, WheelCommand
from mecanum_drive.command.drive_state import DriveState
from tools.fuzz_checks import Checker, ThreadWatch


def _command(speed: float, mode: CommandMode = CommandMode.VELOCITY) -> WheelCommand:
    return WheelCommand(node_id=1, velocity_radps=speed, mode=mode, counter=0)


def test_checker_passes_commands_within_the_rules() -> None:
    checker = Checker(20.0)
    checker.command(_command(19.9), DriveState.ACTIVE)
    checker.command(_command(-20.0), DriveState.ACTIVE)
    checker.command(_command(0.0, CommandMode.HOLD), DriveState.FAULT)
    checker.command(EStop(counter=1), DriveState.ESTOP)  # not a WheelCommand: passes
    assert checker.total == 0
    assert checker.commands_checked == 3


@pytest.mark.parametrize(
    ("command", "state", "kind"),
    [
        (_command(math.nan), DriveState.ACTIVE, "non_finite_command"),
        (_command(math.inf), DriveState.ACTIVE, "non_finite_command"),
        (_command(20.01), DriveState.ACTIVE, "over_limit_command"),
        (_command(-25.0), DriveState.ACTIVE, "over_limit_command"),
        (_command(0.0), DriveState.FAULT, "velocity_while_not_active"),
        (_command(1.0, CommandMode.HOLD), DriveState.DISABLED, "velocity_while_not_active"),
        (_command(0.5), DriveState.ESTOP, "velocity_while_not_active"),
    ],
)
def test_checker_flags_a_bad_command(command: WheelCommand, state: DriveState, kind: str) -> None:
    checker = Checker(20.0)
    checker.command(command, state, at=7)
    assert checker.counts[kind] == 1
    assert checker.kept[0].at == 7


def test_checker_allows_one_lsb_on_the_wire_only() -> None:
    # 20.0005 rad/s is 20.001 after the encoder's rounding to 0.001: on the wire, not before.
    checker = Checker(20.0)
    checker.command(_command(20.0005), DriveState.ACTIVE, on_wire=True)
    assert checker.total == 0
    checker.command(_command(20.0005), DriveState.ACTIVE)
    assert checker.counts["over_limit_command"] == 1


def test_checker_flags_a_wrong_counter() -> None:
    checker = Checker(20.0)
    checker.counters("decode_errors", {"CrcError": 5, "FrameLengthError": 2}, {"CrcError": 5})
    checker.counters("link", {"error_frames": 1}, {"error_frames": 1, "frames_ignored": 3})
    assert checker.counts["counter_mismatch"] == 2
    details = [v.detail for v in checker.kept]
    assert "decode_errors[FrameLengthError]: injected 2, counted 0" in details
    assert "link[frames_ignored]: injected 0, counted 3" in details


def test_thread_watch_counts_an_exception_escaping_a_thread() -> None:
    checker = Checker(20.0)

    def boom() -> None:
        raise RuntimeError("escaped")

    with ThreadWatch(checker):
        thread = threading.Thread(target=boom, name="victim")
        thread.start()
        thread.join()
    assert checker.counts["exception"] == 1
    assert "thread victim: RuntimeError: escaped" in checker.kept[0].detail
