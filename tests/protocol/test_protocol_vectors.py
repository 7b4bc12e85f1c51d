"""The shared test vectors, in Python; and the generated files equal what is checked in."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from firmware_proto import errors
from firmware_proto.codec import default_codec
from firmware_proto.crc import frame_crc
from firmware_proto.generate import GENERATED, PACKAGE_DIR, differences, generate_files
from firmware_proto.messages import MESSAGE_TYPES, message_from_dict

VECTORS_FILE = PACKAGE_DIR / "vectors" / "mecanum_vectors.json"
DOCUMENT = json.loads(VECTORS_FILE.read_text(encoding="utf-8"))
VALID = DOCUMENT["vectors"]
INVALID = DOCUMENT["invalid"]


def test_vectors_cover_every_message_and_every_enum_value() -> None:
    assert {v["message"] for v in VALID} == set(MESSAGE_TYPES)
    seen: dict[str, set[str]] = {}
    for vector in VALID:
        for key in ("mode", "state", "action"):
            if key in vector["fields"]:
                seen.setdefault(key, set()).add(vector["fields"][key])
        for key in ("faults", "flags"):
            for name in vector["fields"].get(key, []):
                seen.setdefault(key, set()).add(name)
    assert seen["mode"] == {"HOLD", "VELOCITY"}
    assert seen["state"] == {"IDLE", "ARMED", "FAULT"}
    assert seen["action"] == {"ARM", "DISARM", "CLEAR_FAULTS"}
    assert len(seen["faults"]) == 7
    assert seen["flags"] == {"ARMED", "FAULT", "LIMITED", "RESTARTED"}
    feedback = [v["fields"] for v in VALID if v["message"] == "WheelFeedback"]
    positions = {f["position_counts"] for f in feedback}
    assert {2**18 - 1, -(2**18), -1} <= positions  # the 19-bit wrap and a negative value
    times = {f["sample_time_s"] for f in feedback}
    assert {0.0, 0.00005, 0.40955} <= times  # zero, one tick, the last before the wrap


@pytest.mark.parametrize("vector", VALID, ids=[v["name"] for v in VALID])
def test_vectors_decode_and_reencode_byte_for_byte(vector: dict[str, Any]) -> None:
    codec = default_codec()
    data = bytes.fromhex(vector["data"])
    expected = message_from_dict(vector["message"], vector["fields"])
    assert data[0] == frame_crc(vector["frame_id"], data)
    assert codec.decode(vector["frame_id"], data) == expected
    assert codec.encode(expected) == (vector["frame_id"], data)
    assert codec.to_signals(expected) == pytest.approx(vector["signals"])


@pytest.mark.parametrize("vector", INVALID, ids=[v["name"] for v in INVALID])
def test_vectors_invalid_frames_raise_their_error(vector: dict[str, Any]) -> None:
    error = getattr(errors, vector["error"])
    with pytest.raises(error):
        default_codec().decode(vector["frame_id"], bytes.fromhex(vector["data"]))


def test_generated_files_equal_checked_in(tmp_path: Path) -> None:
    files = generate_files()
    assert sorted(files) == sorted(GENERATED)
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    for name in GENERATED:
        regenerated = (tmp_path / name).read_text(encoding="utf-8")
        checked_in = (PACKAGE_DIR / name).read_text(encoding="utf-8")
        assert regenerated == checked_in, (
            f"{name} is stale: run tools/gen-protocol (differences: "
            f"{''.join(differences({name: regenerated}))[:2000]})"
        )
