"""CAN frames in an MCAP recording: written by the telemetry recorder, read back by the replay
port's reader, and a file the MCAP reader cannot parse refused as the candump ones are."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from mecanum_drive.bus.mcap_frames import frame_direction
from mecanum_drive.bus.recording import read_recording
from mecanum_drive.cli.shell import EXIT_USAGE, main
from mecanum_drive.config import RobotConfig
from mecanum_drive.errors import UsageError
from mecanum_drive.runtime.replay import replay_odometry
from tests.ros2.conftest import require
from tests.runtime.test_replay import _synthetic_recording

require("mcap", "mcap_ros2")

from mecanum_drive.telemetry.mcap_sink import McapSink  # noqa: E402
from mecanum_drive.telemetry.messages import CHANNELS  # noqa: E402
from mecanum_drive.telemetry.recorder import TelemetryRecorder  # noqa: E402


def _record(path: Path, cfg: RobotConfig, frames: list[can.Message]) -> TelemetryRecorder:
    recorder = TelemetryRecorder(cfg, [McapSink(path, CHANNELS)], channel_name="vcan0")
    for frame in frames:
        recorder(frame)
    recorder.close()
    return recorder


@pytest.mark.integration  # the recorder's writer thread
def test_frames_written_to_mcap_read_back_as_they_were(
    tmp_path: Path, robot_config: RobotConfig
) -> None:
    frames = _synthetic_recording(robot_config, 0.5, 0.0, 0.0, 0.2)
    path = tmp_path / "drive.mcap"
    recorder = _record(path, robot_config, frames)
    assert (recorder.dropped, recorder.write_errors) == (0, 0)
    back = list(read_recording(path))
    assert len(back) == len(frames)
    # Sent frames are stamped when handed over (as in the candump recording); received ones
    # keep the bus's stamp, in order.
    assert sum(not f.is_rx for f in back) == sum(not f.is_rx for f in frames)
    received = [f for f in frames if f.is_rx]
    for original, read in zip(received, [f for f in back if f.is_rx], strict=True):
        assert read.arbitration_id == original.arbitration_id
        assert bytes(read.data) == bytes(original.data)
        assert read.dlc == original.dlc
        assert read.is_rx == original.is_rx
        assert read.channel == "vcan0"
        assert read.timestamp == pytest.approx(original.timestamp, abs=1e-6)


@pytest.mark.integration
def test_replay_of_an_mcap_recording_reproduces_the_motion(
    tmp_path: Path, robot_config: RobotConfig
) -> None:
    # 0.5 m/s forward for 2 s, as tests/runtime/test_replay.py does from a list of frames.
    path = tmp_path / "drive.mcap"
    _record(path, robot_config, _synthetic_recording(robot_config, 0.5, 0.0, 0.0, 2.0))
    result = replay_odometry(read_recording(path), robot_config)
    assert result.final is not None
    assert result.final.x_m == pytest.approx(1.0, abs=0.01)
    assert result.stats.sent_frames > 0  # the host's own, on /to_can_bus


def test_a_file_the_mcap_reader_cannot_parse_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    with pytest.raises(UsageError, match="is not a MCAP file the MCAP reader can read"):
        list(read_recording(garbage))
    assert main(["replay", str(garbage)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("mecanum-drive: error: FILE: ")


def test_frame_topics_of_ros2_socketcan_read_too() -> None:
    assert frame_direction("/from_can_bus") is True
    assert frame_direction("/robot/can0/to_can_bus") is False
    assert frame_direction("/odom") is None
