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


@pytest.fixture
def health_calls(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The name of the thread of every ``DriveLoop.health`` call from now on."""
    calls: list[str] = []
    original = DriveLoop.health

    def counting(self: DriveLoop) -> HealthSnapshot:
        calls.append(threading.current_thread().name)
        return original(self)

    monkeypatch.setattr(DriveLoop, "health", counting)
    return calls


def run_daemon(cfg: RobotConfig, tmp_path: Path) -> Daemon:
    """A simulated daemon, run for RUN_S and asked to exit."""
    daemon = Daemon(DaemonSettings(cfg=cfg, simulate=True, socket_path=str(tmp_path / "d.sock")))
    timer = threading.Timer(RUN_S, daemon.request_exit)
    timer.start()
    try:
        assert daemon.run() == 0
    finally:
        timer.cancel()
    assert daemon.loop is not None
    return daemon


def test_main_loop_watches_the_cycle_count_not_the_health_snapshot(
    robot_config: RobotConfig, tmp_path: Path, health_calls: list[str]
) -> None:
    daemon = run_daemon(robot_config, tmp_path)
    assert daemon.loop is not None
    assert daemon.loop.cycles > 0  # the loop ran, and was watched
    # Before: one snapshot per supervision period (RUN_S / SUPERVISE_PERIOD_S = 15), plus the
    # start-up's wait for the first cycle, one every 5 ms.
    assert len(health_calls) < RUN_S / SUPERVISE_PERIOD_S / 3, health_calls


def test_status_text_is_built_only_for_a_notify_socket(
    robot_config: RobotConfig,
    tmp_path: Path,
    health_calls: list[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """STATUS= for systemd needs a health snapshot (numpy percentiles: about 3 % of the HIL
    guest's daemon): not built when there is no NOTIFY_SOCKET to send it to."""
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    cfg = robot_config.replace(
        daemon=dataclasses.replace(robot_config.daemon, notify_status_period_s=0.05)
    )
    run_daemon(cfg, tmp_path)
    # Before: one per status period from the main thread (RUN_S / 0.05 = 30).
    assert health_calls.count("MainThread") < 5, health_calls
