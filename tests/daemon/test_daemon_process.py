"""The daemon as a separate process (``mecanum-drive run --simulate``), driven through its socket.

Every wait is bounded; timing is judged by the daemon's own counters (missed cycles, cycles run),
with the tolerance stated where it is used, never by the test's clock.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import stat
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from firmware_proto.codec import default_codec
from firmware_proto.messages import BoardAction, BoardControl, CommandMode, WheelCommand
from mecanum_drive.api.client import DriveClient, DriveClientError
from mecanum_drive.bus.recording import read_recording

pytestmark = pytest.mark.integration

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = REPO_ROOT / "config" / "robot.yaml"
START_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 15.0


@dataclass
class Daemon:
    proc: subprocess.Popen[bytes]
    socket_path: Path
    log_path: Path

    def client(self, timeout_s: float = 2.0) -> DriveClient:
        return DriveClient(self.socket_path, timeout_s=timeout_s, name="pytest")

    def log(self) -> str:
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    def arm(self, client: DriveClient, timeout_s: float = 5.0) -> None:
        """Arm and wait for ACTIVE; a failure shows the daemon's health and log."""
        client.arm()
        try:
            client.wait_state("ACTIVE", timeout_s=timeout_s)
        except DriveClientError as exc:
            health = json.dumps(client.health(), indent=1, default=str)
            pytest.fail(f"{exc}\nhealth: {health}\ndaemon log:\n{self.log()}")

    def terminate(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                pytest.fail(f"daemon ignored SIGTERM for {STOP_TIMEOUT_S:g} s:\n{self.log()}")
        return self.proc.returncode


def _command(socket_path: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "mecanum_drive",
        "--log-level",
        "info",
        "run",
        "--simulate",
        "--socket",
        str(socket_path),
        *extra,
    ]


def _start(
    tmp_path: Path, *extra: str, env: dict[str, str] | None = None, name: str = "d"
) -> Daemon:
    """Start the daemon; without ``--config`` in ``extra``, on :func:`_config_file`'s config."""
    if "--config" not in extra:
        extra = ("--config", str(_config_file(tmp_path)), *extra)
    socket_path = tmp_path / f"{name}.sock"
    log_path = tmp_path / f"{name}.log"
    with log_path.open("wb") as log_file:
        proc = subprocess.Popen(
            _command(socket_path, *extra),
            stdout=subprocess.DEVNULL,
            stderr=log_file,
            cwd=REPO_ROOT,
            env={**os.environ, **(env or {})},
        )
    daemon = Daemon(proc, socket_path, log_path)
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        if proc.poll() is not None:
            pytest.fail(f"daemon exited with {proc.returncode} during start-up:\n{daemon.log()}")
        if socket_path.exists():
            try:
                with daemon.client() as c:
                    c.hello()
                return daemon
            except DriveClientError:
                pass
        if time.monotonic() > deadline:
            daemon.terminate()
            pytest.fail(f"daemon did not answer within {START_TIMEOUT_S:g} s:\n{daemon.log()}")
        time.sleep(0.05)


@pytest.fixture
def daemon(tmp_path: Path) -> Iterator[Daemon]:
    d = _start(tmp_path)
    try:
        yield d
    finally:
        status = d.terminate()
        assert status == 0, d.log()


def _config_file(tmp_path: Path, **daemon_keys: Any) -> Path:
    """The default config with ``daemon_keys``, and tolerant staleness limits and board watchdog.

    These tests are about the daemon's process, socket, signals and API, not fault detection
    (tests/runtime/test_drive_integration.py has that), so a loaded machine's scheduling must
    not fault them.  (The in-process simulator's silences of 0.2-0.36 s right after an arm,
    "status stale (0.358 s > 0.35 s)", were a simulator bug, fixed: docs/sim.md.)
    """
    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    data["daemon"].update(daemon_keys)
    data["health"].update(status_timeout_s=1.0, feedback_timeout_s=0.5)
    data["firmware"].update(command_timeout_s=0.3)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _drive_for(client: DriveClient, vx: float, vy: float, wz: float, seconds: float) -> None:
    """Re-send a twist at 20 Hz (the command timeout is 0.5 s) for ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        client.set_twist(vx, vy, wz)
        client.poll(0.05)


def _odometry_x(client: DriveClient) -> float:
    return float(client.latest["odometry"]["data"]["pose"]["x"])


def test_daemon_drives_estops_clears_and_rearms(daemon: Daemon) -> None:
    with daemon.client() as c:
        info = c.hello()
        assert info["simulate"] is True
        assert "truth" in info["topics"]
        daemon.arm(c)
        c.subscribe(20.0, ["odometry", "truth"])
        _drive_for(c, 0.3, 0.0, 0.0, 1.0)
        x1 = _odometry_x(c)
        assert x1 > 0.1  # 0.3 m/s for 1 s, less the acceleration ramp
        truth_x = c.latest["truth"]["data"]["pose"]["x"]
        assert abs(truth_x - x1) < 0.05
        sim = c.health()["sim"]  # the simulated boards' counters, with --simulate
        assert sim["frames_sent"] > 0, sim
        assert sim["frames_received"] > 0, sim
        assert sim["send_errors"] == 0, sim

        c.estop()
        health = c.wait_state("ESTOP", timeout_s=2.0)
        assert "e-stop" in health["reason"]
        c.set_twist(0.3, 0.0, 0.0)  # accepted as a setpoint, but nothing moves while latched
        time.sleep(0.3)
        assert c.health()["commanded"] == {"vx": 0.0, "vy": 0.0, "wz": 0.0}
        with pytest.raises(DriveClientError) as info_err:
            c.set_twist(0.0, 0.0, float("inf"))
        assert info_err.value.code == "not_finite"

        c.clear_faults()
        c.wait_state("DISABLED", timeout_s=2.0)
        daemon.arm(c)
        c.poll(0.2)
        x2 = _odometry_x(c)
        # Moving again after re-arming: 0.1 m takes about 0.6 s at 0.3 m/s; on a loaded machine
        # the odometry stream lags, so keep driving (up to 4 s) until it shows the motion.
        deadline = time.monotonic() + 4.0
        while _odometry_x(c) <= x2 + 0.1 and time.monotonic() < deadline:
            _drive_for(c, 0.3, 0.0, 0.0, 0.2)
        assert _odometry_x(c) > x2 + 0.1
        c.set_twist(0.0, 0.0, 0.0)
        c.reset_odometry(1.0, 2.0, 0.0)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            c.poll(0.1)
            if abs(_odometry_x(c) - 1.0) < 0.05:
                break
        assert abs(_odometry_x(c) - 1.0) < 0.05
        # The reset emptied the filter's history: a pose older than the reset is refused
        # (too_old, "just reset").  The first estimate after the reset can be younger than
        # 50 ms (a CI run refused the pose below so), so let the history grow past that first.
        time.sleep(0.2)
        # An absolute pose where the robot stands, 50 ms old: fused at its time.  One 5 s old
        # is beyond odometry.pose_history_s: refused with its reason.
        cov = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4]
        fused = c.add_pose(1.0, 2.0, 0.0, cov, age_s=0.05)
        assert (fused["accepted"], fused["reason"]) == (True, "accepted"), fused
        old = c.add_pose(1.0, 2.0, 0.0, cov, age_s=5.0)
        assert (old["accepted"], old["reason"]) == (False, "too_old")
        c.disarm()
        c.wait_state("DISABLED", timeout_s=2.0)


_FLOODER = textwrap.dedent(
    """
    import json, socket, sys, time
    path, seconds = sys.argv[1], float(sys.argv[2])
    conns, rate = int(sys.argv[3]), float(sys.argv[4])
    socks = []
    for _ in range(conns):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        s.connect(path)
        s.setblocking(False)
        socks.append(s)
    packets = [
        b'{"type": "set_twist", "vx": 0.05, "vy": 0, "wz": 0}',
        b'{"type": "set_twist", "vx": NaN, "vy": 0, "wz": 0}',
        b'not json at all',
        b'{"type": "get_health"}',
    ]
    # Paced at `rate` attempts per second (1 ms ticks), so the flooder tests the daemon's
    # handling of the traffic rather than a CPU hog's effect on a small machine.
    sent = attempts = 0
    start = time.monotonic()
    tick = start
    while tick < start + seconds:
        due = int((tick - start) * rate)
        while attempts < due:
            s = socks[attempts % conns]
            try:
                s.send(packets[attempts % len(packets)])
                sent += 1
            except BlockingIOError:
                pass
            attempts += 1
        for s in socks:
            try:
                while True:
                    s.recv(65536)
            except BlockingIOError:
                pass
        tick += 0.001
        time.sleep(max(0.0, tick - time.monotonic()))
    elapsed = time.monotonic() - start
    print(json.dumps({"sent": sent, "attempts": attempts, "seconds": elapsed}))
    """
)

_DRIVER = textwrap.dedent(
    """
    import sys, time
    from mecanum_drive.api.client import DriveClient
    with DriveClient(sys.argv[1]) as c:
        c.set_twist(0.2, 0.0, 0.0)
        print("driving", flush=True)
        while True:
            c.set_twist(0.2, 0.0, 0.0)
            time.sleep(0.05)
    """
)

#: Missed control cycles the abuse below may add to the machine's own noise: 5 % of the cycles
#: it lasted, at least 10 (on a quiet machine the abuse added 0-2 of ~310; with a VM running
#: beside it, 10 more than the noisier quiet window).  The noise is the worse of two quiet
#: windows of the same length, one before and one after, measured in the same run (other
#: work on a small machine also makes the loop miss cycles, and that is not the clients' doing).
MISSED_FRACTION = 0.05
MISSED_FLOOR = 10
QUIET_WINDOW_S = 4.0


def _loop_counters(client: DriveClient) -> tuple[int, int]:
    loop = client.health()["loop"]
    return int(loop["cycles"]), int(loop["missed_cycles"])


def _quiet_window(client: DriveClient, seconds: float) -> tuple[int, int]:
    """(cycles, missed) over ``seconds`` of normal use: a twist at 20 Hz."""
    cycles0, missed0 = _loop_counters(client)
    _drive_for(client, 0.0, 0.0, 0.0, seconds)
    cycles1, missed1 = _loop_counters(client)
    return cycles1 - cycles0, missed1 - missed0


def _wait_counter(client: DriveClient, name: str, at_least: int, what: str) -> None:
    deadline = time.monotonic() + 2.0
    while client.health()["server"][name] < at_least:
        assert time.monotonic() < deadline, what
        time.sleep(0.02)


def test_daemon_keeps_time_under_killed_flooding_and_malformed_clients(daemon: Daemon) -> None:
    with daemon.client() as c:
        daemon.arm(c)
        quiet_before = _quiet_window(c, QUIET_WINDOW_S)
        cycles0, missed0 = _loop_counters(c)
        t0 = time.monotonic()

        # 1. A client killed while it drives: the daemon zeroes its twist at once.
        driver = subprocess.Popen(
            [sys.executable, "-c", _DRIVER, str(daemon.socket_path)],
            stdout=subprocess.PIPE,
            cwd=REPO_ROOT,
        )
        assert driver.stdout is not None
        assert driver.stdout.readline().strip() == b"driving"
        driver.kill()
        driver.wait(10)
        _wait_counter(c, "zeroed_on_disconnect", 1, "the killed client's twist was not zeroed")

        # 2. Malformed messages of every kind, each answered with an error naming the field.
        raw = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        raw.settimeout(2.0)
        raw.connect(str(daemon.socket_path))
        for packet, code in [
            (b"\x00\xff", "malformed"),
            (b'{"type": "set_twist", "vx": Infinity, "vy": 0, "wz": 0}', "not_finite"),
            (b'{"type": "set_twist", "vx": 99, "vy": 0, "wz": 0}', "out_of_range"),
            (b'{"type": "set_twist", "vx": 0, "vy": 0}', "missing_field"),
            (b'{"type": "subscribe", "topics": ["gossip"]}', "invalid_value"),
            (b"{" + b" " * 5000 + b"}", "oversized"),
        ]:
            raw.send(packet)
            reply = json.loads(raw.recv(65536))
            assert (reply["ok"], reply["error"]["code"]) == (False, code)
        raw.close()

        # 3. A flood: four connections, non-blocking, 20,000 attempts/s for 3 s.
        flood = subprocess.run(
            [sys.executable, "-c", _FLOODER, str(daemon.socket_path), "3", "4", "20000"],
            capture_output=True,
            timeout=30,
            check=True,
            cwd=REPO_ROOT,
        )
        stats = json.loads(flood.stdout)
        rate = stats["sent"] / stats["seconds"]
        assert rate > 2000, f"the flood was too weak to mean anything: {stats}"
        # The flooder drove too (vx = 0.05): its connections closing zero the twist again,
        # once a muted connection is read again (within MUTE_S).
        _wait_counter(c, "zeroed_on_disconnect", 2, "the flooder's twist was not zeroed")

        after = c.health()
        cycles1, missed1 = after["loop"]["cycles"], after["loop"]["missed_cycles"]
        elapsed = time.monotonic() - t0
        quiet_after = _quiet_window(c, QUIET_WINDOW_S)

    cycles, missed = cycles1 - cycles0, missed1 - missed0
    noise = max(quiet_before[1], quiet_after[1])
    print(
        f"flood {rate:.0f} packets/s delivered ({stats}); abuse: {cycles} cycles, {missed} "
        f"missed; quiet windows (cycles, missed): {quiet_before}, {quiet_after}"
    )
    assert missed <= noise + max(MISSED_FLOOR, MISSED_FRACTION * cycles), (missed, noise)
    # What "missed" does not count: a loop that runs slowly without ever being a period late.
    # The cycles run match the elapsed time at loop_hz (5 % allowance for the reads' timing).
    assert cycles + missed >= 0.95 * after["loop"]["loop_hz"] * elapsed * 0.95
    if noise <= 5:
        # On a machine quiet enough to keep its own time, the drive stayed ACTIVE throughout.
        # (On an overloaded one the simulator's thread starves and a board's feedback goes
        # stale, abuse or not: the quiet windows show that, and the check would say nothing.)
        assert after["state"] == "ACTIVE", after["reason"]
    server = after["server"]
    assert server["rate_limited"] > 0
    assert server["errors"]["not_finite"] >= 1
    assert after["setpoints"]["rejected"] >= 1  # the out-of-range one, refused by the loop


def _decode_tx(path: Path) -> list[Any]:
    codec = default_codec()
    return [
        codec.decode(f.arbitration_id, bytes(f.data)) for f in read_recording(path) if not f.is_rx
    ]


def test_daemon_sigterm_sends_zero_then_disarm(tmp_path: Path) -> None:
    record = tmp_path / "run.log"
    d = _start(tmp_path, "--record", str(record))
    try:
        with d.client() as c:
            d.arm(c)
            _drive_for(c, 0.4, 0.0, 0.0, 0.5)
            c.set_twist(0.4, 0.0, 0.0)  # still driving when the signal comes
            d.proc.send_signal(signal.SIGTERM)
            d.proc.wait(STOP_TIMEOUT_S)
    finally:
        status = d.terminate()
    assert status == 0, d.log()
    assert "Traceback" not in d.log()
    sent = _decode_tx(record)
    commands = [m for m in sent if isinstance(m, WheelCommand)]
    assert any(m.mode is CommandMode.VELOCITY and m.velocity_radps != 0.0 for m in commands)
    last = sent[-1]
    assert isinstance(last, BoardControl)
    assert last.action is BoardAction.DISARM
    # Before the DISARM: at least control.shutdown_zero_cycles (5) cycles of four zero commands.
    tail = sent[-1 - 5 * 4 : -1]
    assert all(
        isinstance(m, WheelCommand) and m.velocity_radps == 0.0 and m.mode is CommandMode.HOLD
        for m in tail
    ), tail
    assert "sent zero commands and DISARM" in d.log()


def test_daemon_socket_has_the_default_mode(daemon: Daemon) -> None:
    assert stat.S_IMODE(daemon.socket_path.stat().st_mode) == 0o660


def test_daemon_socket_honours_another_mode(tmp_path: Path) -> None:
    d = _start(tmp_path, "--config", str(_config_file(tmp_path, socket_mode="0600")))
    try:
        assert stat.S_IMODE(d.socket_path.stat().st_mode) == 0o600
    finally:
        assert d.terminate() == 0
    assert not d.socket_path.exists()  # removed on shutdown


@pytest.mark.parametrize(
    ("keys", "extra", "expected"),
    [
        ({"socket_mode": "999"}, (), "daemon.socket_mode"),
        ({"telemetry_hz": 1000.0}, (), "daemon.telemetry_hz"),
        ({"bogus_key": 1}, (), "daemon.bogus_key"),
        # A --socket path that cannot be used is a usage error (exit 2) since issue 13:
        # tests/daemon/test_daemon_socket_cli.py.
    ],
)
def test_daemon_config_error_exits_78_without_traceback(
    tmp_path: Path, keys: dict[str, Any], extra: tuple[str, ...], expected: str
) -> None:
    config = _config_file(tmp_path, **keys)
    cmd = [
        sys.executable,
        "-m",
        "mecanum_drive",
        "run",
        "--simulate",
        "--config",
        str(config),
        "--socket",
        str(tmp_path / "d.sock"),
        *extra,
    ]
    result = subprocess.run(
        cmd, capture_output=True, text=True, timeout=60, check=False, cwd=REPO_ROOT
    )
    assert result.returncode == 78, result.stderr
    assert expected in result.stderr
    assert "Traceback" not in result.stderr


def test_daemon_notifies_systemd(tmp_path: Path) -> None:
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify_path = tmp_path / "notify"
    notify.bind(str(notify_path))
    notify.settimeout(15.0)
    # A 0.4 s watchdog: WATCHDOG=1 every 0.2 s while cycles advance.
    env = {"NOTIFY_SOCKET": str(notify_path), "WATCHDOG_USEC": "400000"}
    d = _start(tmp_path, env=env)
    try:
        messages = [notify.recv(4096).decode()]
        assert messages[0].startswith("READY=1\nSTATUS=")
        for _ in range(3):
            messages.append(notify.recv(4096).decode())
        assert messages.count("WATCHDOG=1") >= 2
    finally:
        assert d.terminate() == 0
    while True:
        message = notify.recv(4096).decode()
        if message.startswith("STOPPING=1"):
            break
    notify.close()


def test_daemon_survives_a_burst_of_signals_and_exits_0(tmp_path: Path) -> None:
    # A handler that took a lock could deadlock against the interrupted main thread; a burst
    # of signals makes that race likely.  The daemon must still shut down and exit 0.
    d = _start(tmp_path)
    for i in range(200):
        try:
            d.proc.send_signal(signal.SIGINT if i % 2 else signal.SIGTERM)
        except ProcessLookupError:
            break
    try:
        status = d.proc.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        d.proc.kill()
        d.proc.wait()
        pytest.fail(f"daemon hung after a burst of signals:\n{d.log()}")
    assert status == 0, d.log()
    assert "shutdown complete" in d.log()


def test_daemon_sighup_shuts_down_safely_and_removes_the_socket(tmp_path: Path) -> None:
    # SIGHUP: the terminal that started the daemon closed (an SSH link dropped).  Its default
    # action killed the daemon without the safe shutdown and left the socket file behind.
    record = tmp_path / "run.log"
    d = _start(tmp_path, "--record", str(record))
    d.proc.send_signal(signal.SIGHUP)
    try:
        status = d.proc.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        status = d.terminate()
        pytest.fail(f"daemon ignored SIGHUP for {STOP_TIMEOUT_S:g} s:\n{d.log()}")
    assert status == 0, d.log()
    assert not d.socket_path.exists()
    assert "signal SIGHUP received: shutting down" in d.log()
    last = _decode_tx(record)[-1]
    assert isinstance(last, BoardControl)
    assert last.action is BoardAction.DISARM


def test_daemon_estop_gets_through_16_idle_clients_and_a_flood(daemon: Daemon) -> None:
    """Issue 14 defect 6 and the e-stop that is never refused: idle connections fill
    daemon.max_clients (16) beside a flooding one; a new client's estop still latches ESTOP
    (it got a connection reset: the 17th connection was refused)."""
    with daemon.client() as c:
        daemon.arm(c)
        idle = []
        for _ in range(14):  # with c and the flooder: 16
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            sock.connect(str(daemon.socket_path))
            idle.append(sock)
        flood = subprocess.Popen(
            [sys.executable, "-c", _FLOODER, str(daemon.socket_path), "4", "1", "20000"],
            stdout=subprocess.PIPE,
            cwd=REPO_ROOT,
        )
        try:
            deadline = time.monotonic() + 10.0
            while c.health()["server"]["rate_limited"] == 0:  # the flood is on
                assert time.monotonic() < deadline, "the flood never started"
                time.sleep(0.05)
            assert len(c.health()["server"]["clients"]) == 16
            for _ in range(2):  # a 17th and an 18th connection
                with DriveClient(daemon.socket_path, timeout_s=2.0) as late:
                    assert late.estop()["queued"] == "estop"
            health = c.wait_state("ESTOP", timeout_s=2.0)
            assert "e-stop" in health["reason"]
            assert health["server"]["estops_past_limits"] >= 2
        finally:
            flood.kill()
            flood.wait(10)
            for sock in idle:
                sock.close()


def test_daemon_two_clients_commanding_opposite_twists_one_is_refused(daemon: Daemon) -> None:
    """Issue 14 defect 8: two clients commanding opposite twists both got ``ok`` and the robot
    barely moved.  The first owns the drive; the other is refused, naming it."""
    with daemon.client() as a, DriveClient(daemon.socket_path, 2.0, name="other") as b:
        a.hello()
        daemon.arm(a)
        a.subscribe(20.0, ["truth"])
        end = time.monotonic() + 1.5
        refusals = 0
        while time.monotonic() < end:
            a.set_twist(0.3, 0.0, 0.0)
            with pytest.raises(DriveClientError) as refused:
                b.set_twist(-0.3, 0.0, 0.0)
            assert refused.value.code == "busy"
            assert "'pytest'" in refused.value.message
            refusals += 1
            a.poll(0.05)
        assert a.latest["truth"]["data"]["twist"]["vx"] > 0.25  # it drives as a commands
        assert a.health()["server"]["busy"] >= refusals
        b.estop()  # an e-stop from anyone
        a.wait_state("ESTOP", timeout_s=2.0)


@pytest.mark.parametrize("stop_s", [1.5, 3.0])
def test_daemon_sigstop_sigcont_gives_one_stated_reason(tmp_path: Path, stop_s: float) -> None:
    """Issue 14 defect 7: a 1-5 s process stop gave varying reasons (and one of 3 s ended the
    daemon: its supervisor saw no cycle for 2 s).  Now it stays up, in FAULT, saying why."""
    d = _start(tmp_path)
    try:
        with d.client() as c:
            d.arm(c)
            _drive_for(c, 0.2, 0.0, 0.0, 0.5)
            d.proc.send_signal(signal.SIGSTOP)
            time.sleep(stop_s)
            d.proc.send_signal(signal.SIGCONT)
            health = c.wait_state("FAULT", timeout_s=5.0)
            assert health["reason"].startswith("host: stalled (control cycle: "), health["reason"]
            time.sleep(0.5)
            assert c.health()["reason"] == health["reason"]
            assert d.proc.poll() is None
            assert health["loop"]["stalls"] == 1
            c.clear_faults()
            d.arm(c)  # and it drives again after the explicit recovery
    finally:
        assert d.terminate() == 0, d.log()
