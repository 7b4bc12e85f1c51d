"""Scenario files: parsing, validation with key paths, the shipped examples."""

from __future__ import annotations

from pathlib import Path

import pytest

from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import ConfigError, IssueKind
from mecanum_drive.sim.faults import CorruptFrames, FreezeEncoder, LatchFault, Reboot, Slip
from mecanum_drive.sim.scenario import load_scenario, parse_scenario

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "config" / "scenarios"


def test_scenario_parses_events_in_time_order() -> None:
    scenario = parse_scenario(
        {
            "name": "demo",
            "events": [
                {"at_s": 2.0, "fault": "reboot", "wheel": "rear_right", "downtime_s": 0.2},
                {"at_s": 0.5, "fault": "freeze_encoder", "wheel": "front_left"},
                {"at_s": 1, "fault": "slip", "wheel": "front_right", "ground_fraction": 0.25},
            ],
        }
    )
    assert scenario.name == "demo"
    assert [e.at_s for e in scenario.events] == [0.5, 1.0, 2.0]
    assert scenario.events[0].fault == FreezeEncoder(Wheel.FRONT_LEFT)
    assert scenario.events[1].fault == Slip(Wheel.FRONT_RIGHT, ground_fraction=0.25)
    assert scenario.events[2].fault == Reboot(Wheel.REAR_RIGHT, downtime_s=0.2)


def test_scenario_wheel_all_expands_to_one_event_per_wheel() -> None:
    scenario = parse_scenario(
        {"events": [{"at_s": 1.0, "fault": "corrupt", "wheel": "all", "count": 3}]}
    )
    assert [e.fault.wheel for e in scenario.events] == list(WHEEL_ORDER)
    assert all(e.fault == CorruptFrames(e.fault.wheel, count=3) for e in scenario.events)


def test_scenario_reports_every_problem_with_its_key_path() -> None:
    with pytest.raises(ConfigError) as info:
        parse_scenario(
            {
                "events": [
                    {"at_s": -1.0, "fault": "slip", "wheel": "front_lft", "ground_fraction": 2},
                    {"at_s": 1.0, "fault": "latch_fault", "wheel": "rear_left", "fault_": 1},
                    {"at_s": 1.0, "fault": "explode", "wheel": "rear_left"},
                    {"at_s": 1.0, "fault": "corrupt", "wheel": "all", "corruption": "zap"},
                ],
                "evnts": [],
            },
            "s.yaml",
        )
    paths = {issue.path: issue.message for issue in info.value.issues}
    assert "got -1.0" in paths["events[0].at_s"]
    assert "did you mean 'front_left'" in paths["events[0].wheel"]
    assert "<= 1" in paths["events[0].ground_fraction"]
    assert "missing required key" in paths["events[1].flag"]
    assert "did you mean 'fault'" in paths["events[1].fault_"]
    assert "expected one of" in paths["events[2].fault"]
    assert "expected one of crc, length" in paths["events[3].corruption"]
    assert "did you mean 'events'" in paths["evnts"]
    assert str(info.value).startswith("s.yaml:")


def test_scenario_load_rejects_bad_yaml(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("events: [\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_scenario(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_scenario_shipped_files_are_valid(path: Path) -> None:
    scenario = load_scenario(path)
    assert scenario.events


def test_scenario_shipped_files_exist() -> None:
    assert len(list(SCENARIO_DIR.glob("*.yaml"))) >= 3


def test_scenario_latch_fault_parses() -> None:
    scenario = parse_scenario(
        {
            "events": [
                {
                    "at_s": 0.25,
                    "fault": "latch_fault",
                    "wheel": "rear_left",
                    "flag": "encoder_fault",
                }
            ]
        }
    )
    assert scenario.events[0].fault == LatchFault(Wheel.REAR_LEFT, "encoder_fault")
    assert scenario.events[0].at_s == 0.25


def test_scenario_bad_fault_does_not_hide_the_other_keys() -> None:
    with pytest.raises(ConfigError) as info:
        parse_scenario({"events": [{"at_s": "soon", "fault": "silense", "wheel": "rear_rigth"}]})
    paths = {issue.path: issue for issue in info.value.issues}
    assert sorted(paths) == ["events[0].at_s", "events[0].fault", "events[0].wheel"]
    assert "did you mean 'silence'" in paths["events[0].fault"].message
    assert paths["events[0].fault"].kind is IssueKind.INVALID_VALUE
    assert paths["events[0].at_s"].kind is IssueKind.WRONG_TYPE


def test_scenario_non_utf8_file_names_the_byte(tmp_path: Path) -> None:
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes(b"name: d\xe9mo\nevents: []\n")  # the Latin-1 0xe9 is at offset 7
    with pytest.raises(ConfigError) as info:
        load_scenario(bad)
    assert str(info.value).startswith(f"{bad}: byte 7 (line 1): not UTF-8")
