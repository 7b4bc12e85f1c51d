"""Bounded runs of the frame fuzzer (tools/fuzz_frames.py) with fixed seeds, and proof that its
checks fail when the drive misbehaves: a broken desaturation, a miscounting receive path."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import can
import pytest

import mecanum_drive.command.controller as controller_module
from firmware_proto.codec import default_codec
from firmware_proto.messages import FeedbackFlags, WheelFeedback
from mecanum_drive.bus.receiver import FrameReceiver
from tools import fuzz_frames
from tools.fuzz_frames import Oracle, fuzz_config


def _args(tmp_path: Path, *extra: str) -> list[str]:
    return ["--seed", "1", "--found", str(tmp_path / "found"), *extra]


def _run(tmp_path: Path, *extra: str) -> dict[str, object]:
    args = fuzz_frames.parser().parse_args(_args(tmp_path, *extra))
    doc = fuzz_frames.fuzz(args)
    return doc


@pytest.mark.parametrize("source", ["random", "mutate", "replay"])
def test_fuzz_frames_direct_holds_every_invariant(tmp_path: Path, source: str) -> None:
    doc = _run(tmp_path, "--frames", "3000", "--source", source)
    assert doc["violations"] == {"total": 0, "by_kind": {}, "first": []}
    assert doc["frames"] >= 3000
    # Commands were checked, in ACTIVE and out of it (a run that never drove proves little).
    assert doc["commands_checked"] > 0
    states = doc["cycles_by_state"]
    assert isinstance(states, dict)
    assert states.get("ACTIVE", 0) > 0
    assert set(states) - {"ACTIVE"}


def test_fuzz_frames_random_injects_every_decode_error_class(tmp_path: Path) -> None:
    doc = _run(tmp_path, "--frames", "3000")
    outcomes = doc["outcomes"]
    assert isinstance(outcomes, dict)
    for kind in ("UnknownFrameError", "FrameLengthError", "CrcError", "ValueRangeError"):
        assert outcomes.get(kind, 0) > 0, kind
    for kind in ("error_frame", "ignored", "used"):
        assert outcomes.get(kind, 0) > 0, kind


def test_fuzz_frames_same_seed_same_run(tmp_path: Path) -> None:
    first = _run(tmp_path, "--frames", "1000", "--source", "mutate")
    second = _run(tmp_path, "--frames", "1000", "--source", "mutate")
    for key in ("outcomes", "board_frames", "cycles_by_state", "commands_checked"):
        assert first[key] == second[key], key


@pytest.mark.integration
def test_fuzz_frames_bus_harness_holds_every_invariant(tmp_path: Path) -> None:
    doc = _run(tmp_path, "--frames", "2000", "--harness", "bus", "--burst-ms", "200")
    assert doc["violations"] == {"total": 0, "by_kind": {}, "first": []}
    outcomes = doc["outcomes"]
    assert isinstance(outcomes, dict)
    assert outcomes.get("filtered", 0) > 0  # the port's id filters, applied by python-can


def test_fuzz_frames_catches_an_over_limit_command_and_writes_a_replayable_log(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = controller_module.desaturate_values

    def broken(speeds: Sequence[float], max_speed: float) -> tuple[list[float], float]:
        wheels, factor = real(speeds, max_speed)
        return [10.0 * s for s in wheels], factor  # desaturation forgotten, as a bug would

    monkeypatch.setattr(controller_module, "desaturate_values", broken)
    doc = _run(tmp_path, "--frames", "3000")
    violations = doc["violations"]
    assert isinstance(violations, dict)
    assert violations["by_kind"].get("over_limit_command", 0) > 0
    logs = doc["found_logs"]
    assert isinstance(logs, list)
    assert len(logs) == 1  # one per kind of violation
    assert "over_limit_command" in logs[0]
    # The found case is a candump log python-can reads back: the frames before the violation.
    frames = list(can.LogReader(logs[0]))
    assert 0 < len(frames) <= fuzz_frames.LOG_TAIL
    monkeypatch.setattr(controller_module, "desaturate_values", real)
    replayed = _run(
        tmp_path, "--frames", "2000", "--source", "replay", "--log", logs[0], "--mutate-p", "0"
    )
    assert replayed["violations"] == {"total": 0, "by_kind": {}, "first": []}


def test_fuzz_frames_catches_a_receive_path_that_miscounts(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = FrameReceiver.count_decode_error

    def miscount(self: FrameReceiver, kind: str) -> None:
        real(self, "FrameLengthError" if kind == "CrcError" else kind)

    monkeypatch.setattr(FrameReceiver, "count_decode_error", miscount)
    doc = _run(tmp_path, "--frames", "2000")
    violations = doc["violations"]
    assert isinstance(violations, dict)
    assert violations["by_kind"].get("counter_mismatch", 0) == 2  # CrcError and FrameLength
    details = [v["detail"] for v in violations["first"]]
    assert any("decode_errors[CrcError]" in d for d in details)


def test_oracle_agrees_with_the_codec_on_a_valid_frame_and_its_corruptions() -> None:
    oracle = Oracle(fuzz_config())
    arbitration_id, data = default_codec().encode(
        WheelFeedback(
            node_id=1, position_counts=-5, velocity_radps=1.5, flags=FeedbackFlags(0), counter=3
        )
    )
    msg = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
    assert oracle.outcome(msg) == fuzz_frames.USED
    flipped = bytearray(data)
    flipped[3] ^= 0x10
    msg = can.Message(arbitration_id=arbitration_id, data=bytes(flipped), is_extended_id=False)
    assert oracle.outcome(msg) == "CrcError"
    msg = can.Message(arbitration_id=arbitration_id, data=data[:5], is_extended_id=False)
    assert oracle.outcome(msg) == "FrameLengthError"
    msg = can.Message(arbitration_id=0x7FF, data=data, is_extended_id=False)
    assert oracle.outcome(msg) == "UnknownFrameError"
