"""Worst-case bus load: frame lengths, the budget, and the rule in ``config check``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from firmware_proto.busload import (
    frame_bits,
    max_frames_per_s,
    worst_case_bus_load,
)
from firmware_proto.codec import default_codec
from mecanum_drive.cli.shell import EXIT_CONFIG, EXIT_OK, main
from mecanum_drive.config import bus_load, parse_config
from mecanum_drive.errors import ConfigError

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "config" / "robot.yaml"


def test_busload_frame_bits_per_dlc() -> None:
    # Stuffed span L = 19 + 8 dlc + 16; worst = L + (L - 1) // 4 + 9 + 3.
    # dlc 8: L = 99 -> 99 + 24 + 12 = 135; no stuffing: 99 + 12 = 111 (kernel can/length.h).
    assert frame_bits(8) == 135
    assert frame_bits(8, worst_case=False) == 111
    assert frame_bits(8, intermission=False) == 132
    assert frame_bits(8, worst_case=False, intermission=False) == 108
    # dlc 0: L = 35 -> 35 + 8 + 12 = 55.  Every extra byte adds 8 bits and 2 stuff bits.
    assert [frame_bits(n) for n in range(9)] == [55, 65, 75, 85, 95, 105, 115, 125, 135]
    with pytest.raises(ValueError, match="dlc"):
        frame_bits(9)


def test_busload_frames_per_second_match_the_anchor_numbers() -> None:
    assert round(max_frames_per_s(500_000, worst_case=False)) == 4505  # 500e3 / 111
    assert round(max_frames_per_s(500_000)) == 3704  # 500e3 / 135
    assert round(max_frames_per_s(1_000_000, worst_case=False)) == 9009
    assert round(max_frames_per_s(1_000_000)) == 7407


def test_busload_uses_the_dbc_dlcs() -> None:
    dlcs = {f.name: f.dlc for f in default_codec().frames}
    load = worst_case_bus_load(500_000, 100.0, 100.0, 10.0)
    assert {item.message: item.dlc for item in load.items} == {
        name: dlcs[name]
        for name in ("WheelCommand", "WheelFeedback", "WheelStatus", "EStop", "BoardControl")
    }


def test_busload_default_config_hand_computed() -> None:
    load = worst_case_bus_load(500_000, 100.0, 100.0, 10.0, boards=4)
    # WheelCommand (4 bytes, 95 bits): 4 x 100 x 95 = 38,000 bit/s
    # WheelFeedback (8 bytes, 135 bits): 4 x 100 x 135 = 54,000
    # WheelStatus (8 bytes): 4 x 10 x 135 = 5,400
    # EStop (2 bytes, 75 bits) and BoardControl (3 bytes, 85 bits) repeating at 10 Hz: 750 + 850
    # total 99,000 bit/s = 19.8 % of 500 kbit/s.
    per_message = {item.message: item.bits_per_s for item in load.items}
    assert per_message == pytest.approx(
        {
            "WheelCommand": 38_000,
            "WheelFeedback": 54_000,
            "WheelStatus": 5_400,
            "EStop": 750,
            "BoardControl": 850,
        }
    )
    assert load.bits_per_s == pytest.approx(99_000)
    assert load.fraction == pytest.approx(0.198)
    assert "19.8 %" in load.describe()


def test_busload_imu_and_event_frames_are_optional() -> None:
    base = worst_case_bus_load(500_000, 100.0, 100.0, 10.0, include_event_frames=False)
    with_imu = worst_case_bus_load(
        500_000, 100.0, 100.0, 10.0, imu_hz=100.0, include_event_frames=False
    )
    # ImuYawRate: 4 bytes -> 95 bits x 100 Hz = 9,500 bit/s.
    assert with_imu.bits_per_s - base.bits_per_s == pytest.approx(9_500)
    assert {i.message for i in base.items} == {"WheelCommand", "WheelFeedback", "WheelStatus"}


def test_busload_eight_byte_frames_cap_the_loop_at_926_hz_at_1_mbit() -> None:
    # Anchor: four 8-byte commands and four 8-byte feedback frames per cycle fill 1 Mbit/s
    # at 1e6 / (8 x 135) = 926 Hz.
    eight = {"WheelCommand": 8, "WheelFeedback": 8, "WheelStatus": 8}
    load = worst_case_bus_load(1_000_000, 926.0, 926.0, 0.0, dlc=eight, include_event_frames=False)
    assert load.fraction == pytest.approx(1.0, abs=0.001)


def _config(**changes: Any) -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(DEFAULT_CONFIG.read_text(encoding="utf-8"))
    for dotted, value in changes.items():
        section, key = dotted.split("__")
        data[section][key] = value
    return data


def test_config_bus_load_of_the_default_config() -> None:
    cfg = parse_config(_config())
    assert bus_load(cfg).fraction == pytest.approx(0.198)


def test_config_rejects_more_than_80_percent() -> None:
    # 1 kHz loop and feedback at 500 kbit/s: 4,000 x 95 + 4,000 x 135 + 5,400 + 1,600 bit/s
    # = 927,000 bit/s = 185 % of the bus.
    data = _config(control__loop_hz=1000.0, firmware__feedback_period_s=0.001)
    with pytest.raises(ConfigError) as excinfo:
        parse_config(data)
    issues = excinfo.value.issues
    assert [issue.path for issue in issues] == ["can.bitrate"]
    assert "control.loop_hz" in issues[0].message
    assert "185.4 %" in issues[0].message
    # The same rates fit 1 Mbit/s?  927,000 bit/s is 92.7 %: still rejected.
    with pytest.raises(ConfigError):
        parse_config(_config(control__loop_hz=1000.0, firmware__feedback_period_s=0.001,
                             can__bitrate=1_000_000))  # fmt: skip


def _write(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def test_config_check_prints_the_budget(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "check", str(_write(tmp_path, _config()))]) == EXIT_OK
    out = capsys.readouterr().out
    assert "# CAN bus load: 19.8 % of 500 kbit/s worst case" in out
    assert "WheelFeedback" in out
    assert "WARNING" not in out
    yaml.safe_load(out)  # the budget lines are comments: the output stays YAML


def test_config_check_warns_above_50_percent(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # 250 Hz loop, 500 Hz feedback: 1,000 x 95 + 2,000 x 135 + 5,400 + 1,600 = 372,000 bit/s
    # = 74.4 %: accepted, with a warning.
    data = _config(control__loop_hz=250.0, firmware__feedback_period_s=0.002)
    assert main(["config", "check", str(_write(tmp_path, data))]) == EXIT_OK
    out = capsys.readouterr().out
    warnings = [line for line in out.splitlines() if "WARNING" in line]
    assert len(warnings) == 1
    assert "74.4 %" in warnings[0]
    assert main(["config", "check", "--json", str(_write(tmp_path, data))]) == EXIT_OK
    captured = capsys.readouterr()
    assert "WARNING" in captured.err
    assert captured.out.lstrip().startswith("{")


def test_config_check_rejects_above_80_percent(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _config(control__loop_hz=1000.0, firmware__feedback_period_s=0.001)
    assert main(["config", "check", str(_write(tmp_path, data))]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert "can.bitrate" in err
    assert "control.loop_hz" in err
