"""The jog tool in a real terminal (tmux), against ``mecanum-drive run --simulate`` (a subprocess).

Keys go in with ``tmux send-keys``; a held key is a first press, the terminal's repeat delay
(0.6 s) and then repeats at 30 Hz, as a keyboard delivers it.  What the robot does is read from
the daemon through its own client: the ``target`` twist (the setpoint the daemon's watchdog
passes on), the ``commanded`` twist (after the limiter) and the drive state.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from mecanum_drive.api.client import DriveClient, DriveClientError

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux"),
]

REPO = Path(__file__).resolve().parents[2]
#: A typical keyboard: first repeat after 0.6 s, then 30 Hz.
REPEAT_DELAY_S = 0.6
REPEAT_HZ = 30.0
#: The stated stop time after a release: jog.repeat_timeout_s (0.3 s) + the limiter's ramp
#: from 0.2 m/s at 2 m/s^2 (0.1 s) + a control cycle (0.01 s) = 0.41 s; the test allows 1.0 s.
STOP_BOUND_S = 1.0


# --------------------------------------------------------------------------------------------
# The daemon and the terminal
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """``mecanum-drive run --simulate`` on a socket of its own; yields the socket path."""
    work = tmp_path_factory.mktemp("jog-daemon")
    sock = work / "drive.sock"
    # These tests are about the jog tool, not the daemon's fault detection: on a loaded machine
    # the in-process simulator can stall past the default feedback (0.2 s) and board command
    # (0.1 s) timeouts, which would fault the drive under the test.
    cfg = yaml.safe_load((REPO / "config" / "robot.yaml").read_text(encoding="utf-8"))
    cfg["health"].update(status_timeout_s=1.0, feedback_timeout_s=0.5)
    cfg["firmware"]["command_timeout_s"] = 0.3
    config = work / "robot.yaml"
    config.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    with (work / "daemon.err").open("wb") as err:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "mecanum_drive",
                "run",
                "--simulate",
                "--socket",
                str(sock),
                "--config",
                str(config),
            ],
            cwd=REPO,
            stdout=subprocess.DEVNULL,
            stderr=err,
            start_new_session=True,
        )
    try:
        deadline = time.monotonic() + 30.0
        while True:
            if proc.poll() is not None:
                pytest.fail(f"daemon exited {proc.returncode}: {(work / 'daemon.err').read_text()}")
            with contextlib.suppress(DriveClientError), DriveClient(sock, 1.0) as client:
                client.hello()
                client.wait_state("DISABLED", timeout_s=10.0)
                break
            if time.monotonic() > deadline:
                pytest.fail("the daemon did not answer within 30 s")
            time.sleep(0.1)
        yield sock
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.fixture
def drive(daemon: Path) -> Iterator[DriveClient]:
    """The test's own client, with the drive DISABLED and its faults cleared."""
    with DriveClient(daemon, 2.0, name="jog test") as client:
        client.clear_faults()
        client.disarm()
        client.wait_state("DISABLED", timeout_s=5.0)
        yield client


class Tmux:
    """A private tmux server (``-L``) with one 120 x 40 session running the jog."""

    def __init__(self, work: Path) -> None:
        self.server = f"jogtest-{uuid.uuid4().hex[:8]}"
        self.work = work
        self.rc_file = work / "jog.rc"
        self.err_file = work / "jog.err"

    def tmux(self, *args: str) -> str:
        done = subprocess.run(
            ["tmux", "-L", self.server, *args], capture_output=True, text=True, check=False
        )
        return done.stdout

    def start(self, *jog_args: str) -> None:
        jog = shlex.join([sys.executable, "-m", "mecanum_drive", "jog", *jog_args])
        command = (
            f"cd {shlex.quote(str(REPO))} && {jog} 2>{shlex.quote(str(self.err_file))}; "
            f"echo $? > {shlex.quote(str(self.rc_file))}; sleep 60"
        )
        self.tmux("new-session", "-d", "-x", "120", "-y", "40", "-s", "jog", command)

    def keys(self, *keys: str, literal: bool = False) -> None:
        self.tmux("send-keys", "-t", "jog", *(["-l"] if literal else []), *keys)

    def screen(self) -> str:
        return self.tmux("capture-pane", "-p", "-t", "jog")

    def wait_for(self, text: str, timeout_s: float = 10.0) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            screen = self.screen()
            if text in screen:
                return screen
            if time.monotonic() > deadline:
                err = self.err_file.read_text() if self.err_file.exists() else ""
                pytest.fail(f"{text!r} not on the screen after {timeout_s} s:\n{screen}\n{err}")
            time.sleep(0.05)

    def exit_status(self, timeout_s: float = 5.0) -> int:
        deadline = time.monotonic() + timeout_s
        while not self.rc_file.exists() or not self.rc_file.read_text().strip():
            if time.monotonic() > deadline:
                pytest.fail(f"the jog did not exit within {timeout_s} s:\n{self.screen()}")
            time.sleep(0.05)
        return int(self.rc_file.read_text())

    def kill(self) -> None:
        self.tmux("kill-server")


@pytest.fixture
def term(tmp_path: Path) -> Iterator[Tmux]:
    tmux = Tmux(tmp_path)
    try:
        yield tmux
    finally:
        tmux.kill()


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def _sample(drive: DriveClient) -> tuple[float, str, float, float]:
    health = drive.health()
    return (
        time.monotonic(),
        str(health["state"]),
        float(health["target"]["vx"]),
        float(health["commanded"]["vx"]),
    )


def hold(
    term: Tmux, drive: DriveClient, key: str, hold_s: float
) -> tuple[float, float, list[tuple[float, str, float, float]]]:
    """Hold ``key`` as a keyboard does; sample the daemon's health between keys.

    :returns: the time of the first key, of the last key, and the samples.
    """
    samples = []
    first = time.monotonic()
    term.keys(key, literal=True)
    t = first + REPEAT_DELAY_S
    last = first
    while True:
        while time.monotonic() < t:
            samples.append(_sample(drive))
            time.sleep(0.005)
        if t > first + hold_s:
            return first, last, samples
        term.keys(key, literal=True)
        last = time.monotonic()
        t += 1.0 / REPEAT_HZ


def start_armed(term: Tmux, drive: DriveClient, daemon: Path, *extra: str) -> None:
    term.start("--socket", str(daemon), *extra)
    term.wait_for("drive: DISABLED")
    term.keys("r")
    drive.wait_state("ACTIVE", timeout_s=5.0)
    term.wait_for("drive: ACTIVE")


def time_to_stop(drive: DriveClient, since: float, timeout_s: float = 3.0) -> float:
    """Seconds from ``since`` until the target and the commanded twist are both zero."""
    while True:
        now, _state, target, commanded = _sample(drive)
        if target == 0.0 and commanded == 0.0:
            return now - since
        if now - since > timeout_s:
            pytest.fail(f"still moving {timeout_s} s after the release: {target=} {commanded=}")
        time.sleep(0.005)


# --------------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------------


def test_jog_tmux_holding_a_key_is_steady_and_release_stops(
    daemon: Path, drive: DriveClient, term: Tmux
) -> None:
    start_armed(term, drive, daemon)
    first, last, samples = hold(term, drive, "i", hold_s=2.0)
    # From the first key (plus a generous 0.15 s to get through tmux, the jog and the daemon)
    # to the last one, the setpoint never drops: not even in the repeat delay's 0.6 s gap.
    during = [s for s in samples if first + 0.15 < s[0] <= last]
    assert len(during) > 50
    dips = [s for s in during if s[2] != pytest.approx(0.2)]
    assert not dips, f"the held key stuttered: {dips[:5]}"
    assert any(s[3] == pytest.approx(0.2) for s in during)  # the limiter reached 0.2 m/s
    stop_s = time_to_stop(drive, last)
    print(f"\nstop time after the release: {stop_s:.3f} s (bound {STOP_BOUND_S} s)")
    assert stop_s < STOP_BOUND_S
    # And the robot does not move again on its own.
    time.sleep(0.5)
    assert _sample(drive)[2:] == (0.0, 0.0)


def test_jog_tmux_estop_latches_and_r_clears_after_a_confirmation(
    daemon: Path, drive: DriveClient, term: Tmux
) -> None:
    start_armed(term, drive, daemon)
    hold(term, drive, "i", hold_s=0.7)
    term.keys("!", literal=True)
    health = drive.wait_state("ESTOP", timeout_s=2.0)
    assert health["commanded"]["vx"] == 0.0
    term.wait_for("drive: ESTOP")
    term.keys("r")
    term.wait_for("Clear the E-STOP and arm?")
    assert drive.health()["state"] == "ESTOP"  # nothing happens before the y
    term.keys("y")
    drive.wait_state("ACTIVE", timeout_s=5.0)


@pytest.mark.parametrize("keys", [("Escape", "y"), ("C-c",)], ids=["esc-confirm", "ctrl-c"])
def test_jog_tmux_quitting_stops_and_disarms(
    daemon: Path, drive: DriveClient, term: Tmux, keys: tuple[str, ...]
) -> None:
    start_armed(term, drive, daemon)
    # Keep a key going while quitting: the robot is moving when the quit arrives.
    hold(term, drive, "i", hold_s=0.7)
    if keys[0] == "Escape":
        term.keys("Escape")  # stops at once, like any command key, then asks
        term.wait_for("Quit the jog?")
        assert drive.health()["state"] == "ACTIVE"
    else:
        assert _sample(drive)[2] == pytest.approx(0.2)  # still moving when Ctrl-C arrives
    quit_at = time.monotonic()
    term.keys(keys[-1])
    stop_s = time_to_stop(drive, quit_at)
    print(f"\nstop time after quitting ({' '.join(keys)}): {stop_s:.3f} s")
    assert stop_s < STOP_BOUND_S
    assert term.exit_status() == 0
    assert drive.wait_state("DISABLED", timeout_s=2.0)["state"] == "DISABLED"


def test_jog_tmux_closing_the_terminal_stops_and_disarms(
    daemon: Path, drive: DriveClient, term: Tmux
) -> None:
    start_armed(term, drive, daemon)
    hold(term, drive, "i", hold_s=0.7)
    assert _sample(drive)[2] == pytest.approx(0.2)
    closed_at = time.monotonic()
    term.kill()  # SIGHUP to the jog, as a closed terminal or a dropped SSH link
    stop_s = time_to_stop(drive, closed_at)
    print(f"\nstop time after closing the terminal: {stop_s:.3f} s")
    assert stop_s < STOP_BOUND_S
    # DISARM proves the jog's own exit path ran (a dropped client is only zeroed).
    assert drive.wait_state("DISABLED", timeout_s=2.0)["state"] == "DISABLED"


def test_jog_tmux_direct_is_refused_while_the_daemon_answers(
    daemon: Path, drive: DriveClient, term: Tmux
) -> None:
    term.start("--direct", "--socket", str(daemon))
    assert term.exit_status(timeout_s=15.0) == 2
    assert "a daemon answers on" in term.err_file.read_text()
    assert drive.health()["state"] == "DISABLED"


def test_jog_tmux_without_a_daemon_exits_1_with_the_reason(tmp_path: Path, term: Tmux) -> None:
    term.start("--socket", str(tmp_path / "nobody.sock"))
    assert term.exit_status(timeout_s=15.0) == 1
    assert "cannot use the daemon at" in term.err_file.read_text()


def test_jog_tmux_direct_simulated_drives_and_quits(tmp_path: Path, term: Tmux) -> None:
    # --direct --simulate: the jog's own loop and the simulated firmware, no daemon; the screen
    # is the only witness here.
    term.start("--direct", "--simulate", "--socket", str(tmp_path / "nobody.sock"))
    term.wait_for("drive: DISABLED", timeout_s=20.0)
    term.keys("r")
    term.wait_for("drive: ACTIVE")
    deadline = time.monotonic() + 5.0
    while "commanded     0.200" not in term.screen():
        term.keys("i")
        time.sleep(1.0 / REPEAT_HZ)
        assert time.monotonic() < deadline, term.screen()
    term.wait_for("commanded     0.000", timeout_s=STOP_BOUND_S + 1.0)
    term.keys("C-c")
    assert term.exit_status(timeout_s=10.0) == 0


def test_jog_tmux_sigterm_stops_and_disarms(daemon: Path, drive: DriveClient, term: Tmux) -> None:
    start_armed(term, drive, daemon)
    shell = int(term.tmux("display-message", "-p", "-t", "jog", "#{pane_pid}").strip())
    children = Path(f"/proc/{shell}/task/{shell}/children").read_text().split()
    assert len(children) == 1, children  # the jog, started by the pane's shell
    hold(term, drive, "i", hold_s=0.7)
    assert _sample(drive)[2] == pytest.approx(0.2)
    signalled = time.monotonic()
    os.kill(int(children[0]), signal.SIGTERM)
    assert time_to_stop(drive, signalled) < STOP_BOUND_S
    assert term.exit_status() == 0
    assert drive.wait_state("DISABLED", timeout_s=2.0)["state"] == "DISABLED"
