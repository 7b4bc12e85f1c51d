"""The offline replay: the live drive's cycles over a recording.  A synthesized recording
reproduces the known motion; the replay command writes CSV and JSON; a file it cannot use is one
line and exit 2."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import can
import pytest

from firmware_proto.codec import default_codec
from firmware_proto.messages import (
    CommandMode,
    FeedbackFlags,
    WheelCommand,
    WheelFeedback,
    wrap_position_counts,
)
from mecanum_drive.bus.recording import TrafficRecorder
from mecanum_drive.cli.shell import EXIT_USAGE, main
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.kinematics import kinematics_from_config
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.runtime.replay import TRACK_COLUMNS, TrackPoint, replay_odometry


def _rx(arbitration_id: int, data: bytes, t: float) -> can.Message:
    return can.Message(
        timestamp=t, arbitration_id=arbitration_id, data=data, is_extended_id=False, channel="vcan0"
    )


def _synthetic_recording(
    cfg: RobotConfig, vx: float, vy: float, wz: float, duration_s: float
) -> list[can.Message]:
    """Feedback frames of four wheels turning exactly as ``(vx, vy, wz)`` asks, 100 Hz each,
    plus the host's commands in between (which the replay must skip)."""
    codec = default_codec()
    speeds = kinematics_from_config(cfg).inverse_array(vx, vy, wz)
    t0 = 1_700_000_000.0
    period = cfg.firmware.feedback_period_s
    frames = []
    steps = round(duration_s / period)
    for k in range(steps + 1):
        t = t0 + k * period
        for i, wheel in enumerate(WHEEL_ORDER):
            wcfg = cfg.wheels[wheel]
            board_rad = wcfg.direction * float(speeds[i]) * k * period
            counts = wrap_position_counts(round(board_rad * wcfg.counts_per_wheel_rad))
            fid, data = codec.encode(
                WheelFeedback(
                    node_id=wcfg.node_id,
                    position_counts=counts,
                    velocity_radps=wcfg.direction * float(speeds[i]),
                    flags=FeedbackFlags.ARMED,
                    counter=k % 16,
                    # The board's clock (protocol 2), wrapping as the field does.
                    sample_time_s=round((k * period) % 0.4096, 5),
                )
            )
            frames.append(_rx(fid, data, t + 1e-4 * i))
        cid, cdata = codec.encode(
            WheelCommand(node_id=0, velocity_radps=0.0, mode=CommandMode.HOLD, counter=k % 16)
        )
        command = _rx(cid, cdata, t + 5e-3)
        command.is_rx = False
        frames.append(command)
    return frames


def test_replay_reproduces_a_straight_line(robot_config: RobotConfig) -> None:
    # 0.5 m/s forward for 2 s: x = 1.0 m, y = theta = 0 (within encoder quantisation).
    result = replay_odometry(_synthetic_recording(robot_config, 0.5, 0.0, 0.0, 2.0), robot_config)
    assert result.final is not None
    assert result.final.x_m == pytest.approx(1.0, abs=0.01)
    assert result.final.y_m == pytest.approx(0.0, abs=0.005)
    assert result.final.theta_rad == pytest.approx(0.0, abs=0.005)
    assert result.final.vx_mps == pytest.approx(0.5, abs=0.02)
    assert result.stats.sent_frames == 201
    assert result.stats.decode_errors == 0
    assert result.distance_m == pytest.approx(1.0, abs=0.02)


def test_replay_reproduces_a_turn_in_place(robot_config: RobotConfig) -> None:
    # 1 rad/s for 1.5 s: theta = 1.5 rad, no translation.
    result = replay_odometry(_synthetic_recording(robot_config, 0.0, 0.0, 1.0, 1.5), robot_config)
    assert result.final is not None
    assert result.final.theta_rad == pytest.approx(1.5, abs=0.02)
    assert math.hypot(result.final.x_m, result.final.y_m) < 0.01


def test_replay_skips_frames_the_codec_refuses(robot_config: RobotConfig) -> None:
    frames = _synthetic_recording(robot_config, 0.5, 0.0, 0.0, 1.0)
    broken = frames[41]
    frames[41] = _rx(broken.arbitration_id, bytes(8), broken.timestamp)  # bad CRC
    result = replay_odometry(frames, robot_config)
    assert result.stats.decode_errors == 1
    assert result.final is not None
    assert result.final.x_m == pytest.approx(0.5, abs=0.01)


def _record(path: Path, frames: list[can.Message]) -> None:
    recorder = TrafficRecorder(path)
    for frame in frames:
        recorder(frame)
    recorder.close()


@pytest.mark.integration  # the recorder's writer thread makes the input file
def test_replay_command_writes_csv_and_json(
    tmp_path: Path, robot_config: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "run.log"
    _record(log, _synthetic_recording(robot_config, 0.0, 0.4, 0.0, 1.0))
    out_csv = tmp_path / "track.csv"
    assert main(["replay", str(log), "--output", str(out_csv)]) == 0
    rows = list(csv.DictReader(out_csv.open()))
    assert float(rows[-1]["y_m"]) == pytest.approx(0.4, abs=0.01)
    assert "final pose" in capsys.readouterr().err
    out_json = tmp_path / "track.json"
    assert main(["replay", str(log), "--output", str(out_json), "--every", "0"]) == 0
    doc = json.loads(out_json.read_text())
    assert doc["final"]["y_m"] == pytest.approx(0.4, abs=0.01)
    assert len(doc["track"]) > len(rows)
    # No --output: the CSV goes to stdout.
    assert main(["replay", str(log)]) == 0
    assert capsys.readouterr().out.startswith("t_s,x_m,y_m,theta_rad")


def test_replay_command_refuses_bad_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # A missing file is a usage error naming the argument (it was exit 78, issue 13).
    assert main(["replay", str(tmp_path / "missing.log")]) == EXIT_USAGE
    assert "FILE: " in capsys.readouterr().err
    # So are an --output of the wrong kind and one that cannot be written (both were exit 78).
    (tmp_path / "x.log").write_text("")
    assert (
        main(["replay", str(tmp_path / "x.log"), "--output", str(tmp_path / "t.txt")]) == EXIT_USAGE
    )
    assert "--output" in capsys.readouterr().err


def _refused_replay(path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """``replay path`` exits 2 with one line on stderr about FILE, nothing on stdout."""
    assert main(["replay", str(path)]) == EXIT_USAGE
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1, captured.err
    assert captured.err.startswith("mecanum-drive: error: FILE: ")
    assert captured.out == ""
    return captured.err


def test_replay_output_that_cannot_be_written_is_a_usage_error(
    tmp_path: Path, robot_config: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    # Issue 13: a bad argument is exit 2 with one line naming the option (was exit 78, keyed as
    # a configuration error).
    log = tmp_path / "run.log"
    _record(log, _synthetic_recording(robot_config, 0.0, 0.4, 0.0, 1.0))
    out = tmp_path / "no-such-dir" / "track.csv"
    assert main(["replay", str(log), "--output", str(out)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith("mecanum-drive: error: --output: cannot write"), err


def test_track_point_as_dict_has_the_track_columns() -> None:
    point = TrackPoint(1.0, 2.0, 3.0, 0.5, 0.1, 0.2, 0.3)
    assert tuple(point.as_dict()) == TRACK_COLUMNS
    assert point.as_dict()["theta_rad"] == 0.5


def test_replay_counts_what_it_read(robot_config: RobotConfig) -> None:
    frames = _synthetic_recording(robot_config, 0.5, 0.0, 0.0, 1.0)
    stray = default_codec().encode(WheelFeedback(9, 0, 0.0, FeedbackFlags(0), 0))
    frames.append(_rx(*stray, frames[-1].timestamp + 0.001))  # a board not in the config
    stats = replay_odometry(frames, robot_config).stats
    # 101 cycles of four feedback frames and one command.
    assert (stats.frames, stats.sent_frames, stats.feedback_frames) == (506, 101, 404)
    assert (stats.unknown_nodes, stats.decode_errors, stats.counter_repeats) == (1, 0, 0)
    assert stats.board_frames == 404
    # From the first feedback frame at t0 to the stray one, 1 ms after the last command (t0 +
    # 1.0 s + 5 ms).
    assert stats.last_stamp_s - stats.first_stamp_s == pytest.approx(1.006, abs=1e-6)
    assert sum(stats.outcomes.values()) >= 95  # about one update per 10 ms cycle


@pytest.mark.parametrize(
    ("name", "content", "expected"),
    [
        ("garbage.log", b"hello world\n", "garbage.log' is not a candump log python-can can read"),
        ("random.log", bytes(range(128, 256)), "is not a candump log python-can can read"),
        ("garbage.blf", b"hello", "garbage.blf' is not a Vector BLF file python-can can read"),
        ("empty.blf", b"", "is not a Vector BLF file python-can can read"),
        ("BADHEADER.blf", b"LOGG" + bytes(300), "is not a Vector BLF file python-can can read"),
        (
            "half.log",
            b"(1700000000.000000) vcan0 040#0011223344556677 R\nnot a frame\n",
            "half.log' is not a candump log python-can can read after 1 frame",
        ),
    ],
)
def test_replay_of_a_file_python_can_cannot_parse_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, content: bytes, expected: str
) -> None:
    # Issue 13: a traceback from python-can (ValueError, struct.error) before.
    (tmp_path / name).write_bytes(content)
    assert expected in _refused_replay(tmp_path / name, capsys)


@pytest.mark.parametrize(
    ("name", "content", "expected"),
    [
        ("empty.log", "", "empty.log' holds no CAN frames"),
        ("garbage.asc", "hello\nworld\n", "garbage.asc' holds no CAN frames"),
        (
            "other_robot.log",
            "(1700000000.000000) vcan0 049#0011223344556677 R\n"  # feedback of node 9
            "(1700000000.001000) vcan0 123#00 R\n",
            "holds 2 CAN frames, none that this robot's boards (node ids 0, 1, 2, 3) or its IMU",
        ),
    ],
)
def test_replay_of_a_file_without_frames_of_this_robot_is_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, content: str, expected: str
) -> None:
    # Issue 13: a CSV header and exit 0 before.
    (tmp_path / name).write_text(content)
    assert expected in _refused_replay(tmp_path / name, capsys)


def test_replay_of_a_missing_file_is_a_usage_error_naming_the_argument(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Issue 13: exit 78 "configuration error: command line" before.
    assert main(["replay", str(tmp_path / "nope.log")]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err == f"mecanum-drive: error: FILE: {str(tmp_path / 'nope.log')!r} does not exist\n"
