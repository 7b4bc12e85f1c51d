"""The bus itself on a real vcan: what the kernel can produce of bus faults, and what the drive
makes of it (issue 14, "The bus itself").

The simulator (``mecanum-drive sim``) and the daemon (``mecanum-drive run``) run as separate
processes on vcan, with :data:`drive_rig.GUEST_OVERRIDES`, started once for this module.

What vcan can and cannot produce:

* it has no CAN controller: no error frames of its own, no error counters, no bus-off, no
  ``restart-ms`` (``ip -details link show`` has none to show: the daemon and ``config check``
  say nothing there);
* a sender can inject error-flagged frames (``CAN_ERR_FLAG``): every socket with an error
  filter (python-can sets one) receives them as the controller's would be received;
* sends fail once the interface is down (``ENETDOWN``), which is how a dead transmit path
  shows on a real one too (a controller that cannot get rid of its frames fills the queue:
  ``ENOBUFS``); ``ip link set DEV down`` needs CAP_NET_ADMIN (root in the VM's guest).

Bounds are generous (behaviour, not timing): the guest's scheduling decides when frames move.
"""

from __future__ import annotations

import contextlib
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
from conftest import channel_required
from drive_rig import Rig, TruthLog, write_guest_config
from hil_process import LoggedProcess

from mecanum_drive.bus.can_port import restart_ms_warning, socketcan_restart_ms
from mecanum_drive.bus.receiver import (
    CAN_ERR_BUSOFF,
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_TX_PASSIVE,
    CAN_ERR_RESTARTED,
)
from mecanum_drive.config import CanConfig
from tests.helpers import wait_for

pytestmark = pytest.mark.vcan

#: Simulator tick in the guest, Hz (as test_drive_scenarios.py).
SIM_TICK_HZ = 20
#: How long a health condition may take to show in the guest, s.
SHOW_S = 60.0


@pytest.fixture(scope="module")
def rig(
    vcan_channel: str,
    start_module_process: Callable[..., LoggedProcess],
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[Rig]:
    """The simulator and the daemon on vcan, and a client connected to the daemon."""
    directory = tmp_path_factory.mktemp("bus-faults")
    config = write_guest_config(directory / "guest.yaml")
    truth_path = directory / "truth.jsonl"
    socket_dir = Path(tempfile.mkdtemp(prefix="mecanum-hil-"))
    bus = ["--config", config, "--interface", "socketcan", "--channel", vcan_channel]
    sim = start_module_process(
        [
            "--log-level",
            "info",
            "sim",
            *bus,
            "--truth-log",
            truth_path,
            "--truth-rate",
            "10",
            "--control",
            socket_dir / "sim.sock",
            "--tick-hz",
            str(SIM_TICK_HZ),
        ],
        label="sim",
    )
    daemon = start_module_process(
        ["--log-level", "info", "run", *bus, "--socket", socket_dir / "drive.sock"],
        label="daemon",
    )
    rig = Rig(
        sim=sim,
        daemon=daemon,
        truth=TruthLog(truth_path),
        socket_path=socket_dir / "drive.sock",
        control_path=socket_dir / "sim.sock",
        config_path=config,
        channel=vcan_channel,
        progress_path=directory / "progress.log",
        start_child=start_module_process,
    )
    try:
        rig.wait_ready()
        yield rig
    finally:
        rig.close()
        shutil.rmtree(socket_dir, ignore_errors=True)


def wait_health(rig: Rig, check: Callable[[dict[str, Any]], bool], what: str) -> dict[str, Any]:
    last: dict[str, Any] = {}

    def probe() -> dict[str, Any] | None:
        last.clear()
        last.update(rig.health())
        return dict(last) if check(last) else None

    found: dict[str, Any] = wait_for(
        probe,
        SHOW_S,
        what=what,
        alive=rig.check_alive,
        detail=lambda: f"last: {last.get('state')}: {last.get('reason')}; link {last.get('link')}",
        poll_s=0.2,
    )
    return found


def inject_error_frame(
    open_bus: Callable[..., can.BusABC], arbitration_id: int, data: bytes = bytes(8)
) -> None:
    """Send an error-flagged frame on vcan, as a controller's driver would report one."""
    bus = open_bus()
    try:
        bus.send(
            can.Message(
                arbitration_id=arbitration_id,
                data=data,
                is_error_frame=True,
                is_extended_id=False,
            ),
            timeout=5.0,
        )
    except can.CanError as exc:
        pytest.fail(f"vcan refused an error-flagged frame: {exc}")


def test_vcan_has_no_restart_ms_and_nothing_is_warned(vcan_channel: str) -> None:
    assert socketcan_restart_ms(vcan_channel) is None
    assert restart_ms_warning(CanConfig("socketcan", vcan_channel, 500_000)) is None


def test_injected_error_frames_error_passive_warns_bus_off_faults_until_restart(
    rig: Rig, open_bus: Callable[..., can.BusABC]
) -> None:
    rig.activate()
    rig.drive(0.1, 0.0, 0.0, 1.0)
    passive = bytes([0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0])
    inject_error_frame(open_bus, CAN_ERR_CRTL, passive)
    health = wait_health(
        rig, lambda h: h["link"]["error_state"] == "passive", "the error-passive state"
    )
    assert health["state"] == "ACTIVE", health["reason"]
    assert any("error-passive" in w for w in health["link"]["warnings"]), health["link"]
    rig.note(f"error-passive: a warning: {health['link']['warnings']}")

    inject_error_frame(open_bus, CAN_ERR_BUSOFF)
    health = rig.wait_state("FAULT", timeout_s=SHOW_S)
    assert health["reason"].startswith("bus: bus-off (CAN error frame: "), health["reason"]
    rig.note(f"bus-off: {health['reason']}")
    client = rig.drive_client
    client.clear_faults()
    rig.wait_state("DISABLED", timeout_s=SHOW_S)
    client.arm()
    health = wait_health(
        rig, lambda h: h["reason"].startswith("arm pending: bus: bus-off"), "the arm held back"
    )
    assert health["state"] == "DISABLED"
    inject_error_frame(open_bus, CAN_ERR_RESTARTED)
    wait_health(rig, lambda h: not h["link"]["bus_off"], "the controller's restart")
    rig.activate()
    assert rig.health()["link"]["bus_off_count"] == 1


def _ip_link(channel: str, state: str) -> subprocess.CompletedProcess[str]:
    command = ["ip", "link", "set", channel, state]
    done = subprocess.run(command, capture_output=True, text=True, timeout=30, check=False)
    if done.returncode != 0 and shutil.which("sudo"):
        done = subprocess.run(
            ["sudo", "-n", *command], capture_output=True, text=True, timeout=30, check=False
        )
    return done


def test_interface_down_during_a_drive_is_host_cannot_transmit(rig: Rig, vcan_channel: str) -> None:
    rig.activate()
    rig.drive(0.2, 0.0, 0.0, 1.0)
    down = _ip_link(vcan_channel, "down")
    if down.returncode != 0:
        message = f"cannot set {vcan_channel} down (needs CAP_NET_ADMIN): {down.stderr.strip()}"
        if channel_required():
            pytest.fail(message)
        pytest.skip(message)
    try:
        t0 = time.monotonic()
        with contextlib.suppress(Exception):
            rig.drive_client.set_twist(0.2, 0.0, 0.0)
        health = rig.wait_state("FAULT", timeout_s=SHOW_S)
        rig.note(
            f"{vcan_channel} down: FAULT after {time.monotonic() - t0:.1f} s: {health['reason']}"
        )
        assert health["reason"].startswith("host: cannot transmit (WheelCommand: "), health[
            "reason"
        ]
        assert health["link"]["send_errors"] > 0
    finally:
        up = _ip_link(vcan_channel, "up")
        assert up.returncode == 0, up.stderr
    rig.activate()  # back up: clear_faults and arm, and it drives again
    rig.drive(0.1, 0.0, 0.0, 0.5)
    assert rig.health()["state"] == "ACTIVE"
