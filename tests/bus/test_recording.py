"""Traffic recording from two threads in every format, read back by python-can; the offline replay
of a synthesized recording reproduces the known motion; the replay command writes CSV and JSON."""

from __future__ import annotations

import csv
import json
import math
import threading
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
from mecanum_drive.bus.recording import (
    TrafficRecorder,
    check_recording_path,
    read_recording,
    replay_odometry,
)
from mecanum_drive.cli.shell import EXIT_CONFIG, main
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.kinematics import kinematics_from_config
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.errors import ConfigError


def _rx(arbitration_id: int, data: bytes, t: float) -> can.Message:
    return can.Message(
        timestamp=t, arbitration_id=arbitration_id, data=data, is_extended_id=False, channel="vcan0"
    )


def _tx(arbitration_id: int, data: bytes) -> can.Message:
    # What CanDriveHardware.send hands to on_frame: built locally, no timestamp.
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


@pytest.mark.integration  # threads: two producers and the recorder's writer
@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_recorder_writes_frames_from_two_threads(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"traffic{suffix}"
    recorder = TrafficRecorder(path, channel="vcan0")
    per_thread = 500

    def receiver() -> None:
        for i in range(per_thread):
            recorder(_rx(0x040, bytes([i % 256, 1, 2, 3, 4, 5, 6, 7]), 1_700_000_000.0 + i * 1e-3))

    def sender() -> None:
        for i in range(per_thread):
            recorder(_tx(0x020, bytes([i % 256, 0, 0, 0])))

    threads = [threading.Thread(target=receiver), threading.Thread(target=sender)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    recorder.close()
    assert (recorder.recorded, recorder.dropped, recorder.write_errors) == (2 * per_thread, 0, 0)
    frames = list(read_recording(path))
    assert len(frames) == 2 * per_thread
    rx = [f for f in frames if f.arbitration_id == 0x040]
    tx = [f for f in frames if f.arbitration_id == 0x020]
    assert len(rx) == len(tx) == per_thread
    assert [f.data[0] for f in rx] == [i % 256 for i in range(per_thread)]  # order kept
    assert all(f.is_rx for f in rx)
    assert not any(f.is_rx for f in tx)
    if suffix != ".asc":  # ASC stores times relative to the first frame
        assert all(f.timestamp > 1e9 for f in tx)  # stamped with the wall clock on hand-over


def test_recorder_refuses_an_unknown_extension(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"--record.*\.log, \.asc, \.blf"):
        TrafficRecorder(tmp_path / "traffic.pcap")
    with pytest.raises(ConfigError, match="does not exist"):
        check_recording_path(tmp_path / "missing.log", "FILE", for_writing=False)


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
    assert main(["replay", str(tmp_path / "missing.log")]) == EXIT_CONFIG
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "x.log").write_text("")
    assert (
        main(["replay", str(tmp_path / "x.log"), "--output", str(tmp_path / "t.txt")])
        == EXIT_CONFIG
    )
    assert "--output" in capsys.readouterr().err
