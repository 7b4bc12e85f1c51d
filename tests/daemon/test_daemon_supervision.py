"""The daemon's main thread watches the control loop for a stall without building health
snapshots (each costs about 1 ms of CPU and takes the loop's lock)."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import pytest

from mecanum_drive.config import RobotConfig
from mecanum_drive.daemon.app import SUPERVISE_PERIOD_S, Daemon, DaemonSettings
from mecanum_drive.runtime.loop import DriveLoop, HealthSnapshot

pytestmark = pytest.mark.integration

RUN_S = 1.5


def test_main_loop_watches_the_cycle_count_not_the_health_snapshot(
    robot_config: RobotConfig, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[str] = []
    original = DriveLoop.health

    def counting(self: DriveLoop) -> HealthSnapshot:
        calls.append(threading.current_thread().name)
        return original(self)

    monkeypatch.setattr(DriveLoop, "health", counting)
    daemon = Daemon(
        DaemonSettings(cfg=robot_config, simulate=True, socket_path=str(tmp_path / "d.sock"))
    )
    timer = threading.Timer(RUN_S, daemon.request_exit)
    timer.start()
    try:
        assert daemon.run() == 0
    finally:
        timer.cancel()
    assert daemon.loop is not None
    assert original(daemon.loop).loop.cycles > 0  # the loop ran, and was watched
    # Before: one snapshot per supervision period (RUN_S / SUPERVISE_PERIOD_S = 15), plus the
    # start-up's wait for the first cycle, one every 5 ms.
    assert len(calls) < RUN_S / SUPERVISE_PERIOD_S / 3, calls


def test_status_text_is_built_only_for_a_notify_socket(
    robot_config: RobotConfig, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """STATUS= for systemd needs a health snapshot (numpy percentiles: about 3 % of the HIL
    guest's daemon): not built when there is no NOTIFY_SOCKET to send it to."""
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    calls: list[str] = []
    original = DriveLoop.health

    def counting(self: DriveLoop) -> HealthSnapshot:
        calls.append(threading.current_thread().name)
        return original(self)

    monkeypatch.setattr(DriveLoop, "health", counting)
    cfg = robot_config.replace(
        daemon=dataclasses.replace(robot_config.daemon, notify_status_period_s=0.05)
    )
    daemon = Daemon(DaemonSettings(cfg=cfg, simulate=True, socket_path=str(tmp_path / "d.sock")))
    timer = threading.Timer(RUN_S, daemon.request_exit)
    timer.start()
    try:
        assert daemon.run() == 0
    finally:
        timer.cancel()
    # Before: one per status period from the main thread (RUN_S / 0.05 = 30).
    assert calls.count("MainThread") < 5, calls
