"""Traffic recording from two threads in every format, read back by python-can; paths that cannot
be used are usage errors naming the argument.  The replay: tests/runtime/test_replay.py."""

from __future__ import annotations

import threading
from pathlib import Path

import can
import pytest

from mecanum_drive.bus.recording import TrafficRecorder, check_recording_path, read_recording
from mecanum_drive.cli.shell import EXIT_USAGE, main
from mecanum_drive.errors import UsageError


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
    # Usage errors (exit 2) since issue 13; they were configuration errors (exit 78).
    with pytest.raises(UsageError, match=r"--record.*\.log, \.asc, \.blf"):
        TrafficRecorder(tmp_path / "traffic.pcap")
    with pytest.raises(UsageError, match="does not exist"):
        check_recording_path(tmp_path / "missing.log", "FILE", for_writing=False)


def test_recorder_refuses_a_path_it_cannot_write(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"^--record: cannot write .*: no directory"):
        TrafficRecorder(tmp_path / "nope" / "x.log")
    (tmp_path / "dir.log").mkdir()
    with pytest.raises(UsageError, match=r"^--record: cannot write .*: it is a directory"):
        TrafficRecorder(tmp_path / "dir.log")


def test_run_record_in_a_missing_directory_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Refused before anything starts (it was exit 78, "configuration error: command line").
    socket_path = tmp_path / "d.sock"
    argv = ["run", "--simulate", "--socket", str(socket_path), "--log-format", "text"]
    assert main([*argv, "--record", str(tmp_path / "nope" / "x.log")]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("mecanum-drive: error: --record: cannot write ")
    assert not socket_path.exists()
