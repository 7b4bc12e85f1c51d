"""The simulator's control socket: request validation (pure) and a live server on a runner."""

from __future__ import annotations

import json
import os
import socket
import stat
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from test_sim_cli import sim_command

from mecanum_drive.config import RobotConfig
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import MecanumDriveError
from mecanum_drive.sim.control import (
    MAX_REQUEST_BYTES,
    ControlRequestError,
    SimControlServer,
    parse_control_request,
    sim_request,
)
from mecanum_drive.sim.faults import LatchFault, SilenceFrames
from mecanum_drive.sim.robot import SimulatedRobot
from mecanum_drive.sim.runner import SimRunner


def request(**fields: object) -> bytes:
    return json.dumps(fields).encode()


# -- validation -------------------------------------------------------------------------------


def test_inject_request_parses_like_a_scenario_event_with_after_s() -> None:
    parsed = parse_control_request(
        request(op="inject", fault="silence", wheel="rear_right", frames="status", duration_s=2)
    )
    assert parsed.op == "inject"
    (event,) = parsed.events
    assert event.at_s == 0.0
    assert event.fault == SilenceFrames(Wheel.REAR_RIGHT, frames="status", duration_s=2.0)
    delayed = parse_control_request(
        request(op="inject", fault="latch_fault", wheel="all", flag="estop", after_s=1.5)
    )
    assert [e.fault.wheel for e in delayed.events] == list(WHEEL_ORDER)
    assert {e.at_s for e in delayed.events} == {1.5}
    assert all(isinstance(e.fault, LatchFault) for e in delayed.events)


def test_bad_inject_request_names_every_bad_key() -> None:
    with pytest.raises(ControlRequestError) as info:
        parse_control_request(
            request(
                op="inject",
                fault="silence",
                wheel="rear_rigth",
                duration_s=-1,
                after_s="soon",
                colour="red",
            )
        )
    keys = [k for k, _ in info.value.issues]
    assert sorted(keys) == ["after_s", "colour", "duration_s", "wheel"]
    messages = dict(info.value.issues)
    assert "did you mean 'rear_right'" in messages["wheel"]
    assert "unknown key" in messages["colour"]
    reply = info.value.reply()
    assert reply["ok"] is False
    assert reply["error"]["code"] == "bad_request"
    assert {i["key"] for i in reply["error"]["issues"]} == set(keys)


@pytest.mark.parametrize(
    ("packet", "code"),
    [
        (b"{not json", "bad_json"),
        (b"\xff\xfe", "bad_json"),
        (b"[1, 2]", "bad_request"),
        (request(op="explode"), "bad_request"),
        (request(), "bad_request"),
        (request(op="truth", wheel="front_left"), "bad_request"),
        (request(op="inject", fault="silense", wheel="front_left"), "bad_request"),
        (request(op="inject", wheel="front_left"), "bad_request"),
        (b" " * (MAX_REQUEST_BYTES + 1), "too_large"),
    ],
)
def test_malformed_requests_are_refused_with_a_code(packet: bytes, code: str) -> None:
    with pytest.raises(ControlRequestError) as info:
        parse_control_request(packet)
    assert info.value.code == code


def test_non_finite_after_s_is_refused() -> None:
    with pytest.raises(ControlRequestError) as info:
        parse_control_request(
            b'{"op": "inject", "fault": "reboot", "wheel": "front_left", "after_s": NaN}'
        )
    assert [k for k, _ in info.value.issues] == ["after_s"]


# -- a live server ----------------------------------------------------------------------------


@pytest.fixture
def socket_path() -> Iterator[str]:
    directory = tempfile.mkdtemp(prefix="simctl-")
    yield os.path.join(directory, "sim.sock")
    for name in os.listdir(directory):
        os.unlink(os.path.join(directory, name))
    os.rmdir(directory)


@pytest.fixture
def channel() -> str:
    return f"simctl-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def runner(robot_config: RobotConfig, channel: str) -> Iterator[SimRunner]:
    robot = SimulatedRobot(robot_config)
    with SimRunner.open(robot, interface="virtual", channel=channel) as sim:
        yield sim


@pytest.mark.integration
def test_server_injects_now_and_reports_the_fault_log(runner: SimRunner, socket_path: str) -> None:
    with SimControlServer(socket_path, runner):
        assert stat.S_IMODE(os.stat(socket_path).st_mode) == 0o600
        assert sim_request(socket_path, {"op": "ping"}) == {"ok": True, "op": "ping"}
        reply = sim_request(
            socket_path,
            {"op": "inject", "fault": "latch_fault", "wheel": "front_left", "flag": "over_current"},
        )
        assert reply["ok"], reply
        (applied,) = reply["injected"]
        assert applied["wheel"] == "front_left"
        assert applied["at_s"] >= 0.0
        # Applied at once: the board is in FAULT in the very next truth.
        truth = sim_request(socket_path, {"op": "truth"})["truth"]
        assert truth["wheels"]["front_left"]["state"] == "FAULT"
        assert "OVER_CURRENT" in truth["wheels"]["front_left"]["faults"]
        assert truth["elapsed_s"] >= applied["at_s"]
        faults = sim_request(socket_path, {"op": "faults"})["faults"]
        assert [(f["event"], f["wheel"]) for f in faults] == [("start", "front_left")]
        # A refused request changes nothing.
        refused = sim_request(socket_path, {"op": "inject", "fault": "reboot", "wheel": "x"})
        assert refused["ok"] is False
        assert refused["error"]["issues"][0]["key"] == "wheel"
        assert len(sim_request(socket_path, {"op": "faults"})["faults"]) == 1
    assert not os.path.exists(socket_path)  # removed on stop


@pytest.mark.integration
def test_server_delayed_silence_reaches_the_bus(
    runner: SimRunner, socket_path: str, robot_config: RobotConfig, channel: str
) -> None:
    node = robot_config.wheels[Wheel.REAR_LEFT].node_id
    feedback_id = 0x40 + node
    with (
        can.Bus(interface="virtual", channel=channel) as host,
        SimControlServer(socket_path, runner),
    ):
        reply = sim_request(
            socket_path,
            {
                "op": "inject",
                "fault": "silence",
                "wheel": "rear_left",
                "frames": "feedback",
                "duration_s": 0.3,
                "after_s": 0.2,
            },
        )
        assert reply["ok"], reply
        start = time.monotonic()
        seen_before = False
        while time.monotonic() - start < 0.15:  # before after_s: still talking
            msg = host.recv(0.01)
            seen_before = seen_before or (msg is not None and msg.arbitration_id == feedback_id)
        assert seen_before
        time.sleep(0.1)  # now inside the silence
        while host.recv(0.0) is not None:
            pass
        silent_end = time.monotonic() + 0.15
        while time.monotonic() < silent_end:
            msg = host.recv(0.01)
            assert msg is None or msg.arbitration_id != feedback_id, "feedback during silence"
        faults = sim_request(socket_path, {"op": "faults"})["faults"]
        assert faults[0]["wheel"] == "rear_left"
        assert faults[0]["t_s"] == pytest.approx(reply["injected"][0]["at_s"], abs=0.05)


@pytest.mark.integration
def test_server_refuses_a_path_where_another_simulator_listens(
    runner: SimRunner, socket_path: str
) -> None:
    with (
        SimControlServer(socket_path, runner),
        pytest.raises(MecanumDriveError, match="another simulator listens"),
    ):
        SimControlServer(socket_path, runner)
    # A stale socket file (nobody listening) is replaced.
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    stale.bind(socket_path)
    stale.close()
    with SimControlServer(socket_path, runner):
        assert sim_request(socket_path, {"op": "ping"})["ok"]


@pytest.mark.integration
def test_server_refuses_a_path_that_is_not_a_socket(runner: SimRunner, tmp_path: Path) -> None:
    path = tmp_path / "plain"
    path.write_text("x")
    with pytest.raises(MecanumDriveError, match="not a socket"):
        SimControlServer(str(path), runner)
    assert path.read_text() == "x"


# -- the command line -------------------------------------------------------------------------


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    """``python -m mecanum_drive ARGS``, output captured."""
    return subprocess.run(
        [sys.executable, "-m", "mecanum_drive", *args],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )


@pytest.mark.integration
def test_sim_inject_cli_against_a_running_sim(socket_path: str) -> None:
    sim = subprocess.Popen(
        sim_command("--control", socket_path, "--duration", "30", "--tick-hz", "200"),
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 20.0
        while not os.path.exists(socket_path):
            assert sim.poll() is None, sim.communicate()[1]
            assert time.monotonic() < deadline, "the control socket never appeared"
            time.sleep(0.05)

        def inject(*args: str) -> subprocess.CompletedProcess[str]:
            return run_cli("sim-inject", "--control", socket_path, *args)

        ok = inject("{fault: silence, wheel: rear_right, duration_s: 20}")
        assert ok.returncode == 0, ok.stderr
        assert json.loads(ok.stdout)["injected"][0]["wheel"] == "rear_right"
        bad = inject("{fault: silence, wheel: rear_right, duration_s: 0}")
        assert bad.returncode == 2
        assert "refused: duration_s: got 0, expected a number > 0" in bad.stderr
        not_yaml = inject("{fault: [")
        assert not_yaml.returncode == 2
        assert "not YAML" in not_yaml.stderr
        faults = inject("--faults")
        assert faults.returncode == 0
        assert [f["wheel"] for f in json.loads(faults.stdout)["faults"]] == ["rear_right"]
        truth = inject("--truth")
        assert truth.returncode == 0
        assert json.loads(truth.stdout)["truth"]["wheels"]["rear_right"]["state"] == "IDLE"
    finally:
        sim.terminate()
        _, stderr = sim.communicate(timeout=30)
    assert sim.returncode == 0, stderr
    assert "tick 200 Hz" in stderr
    assert "sim control: injected rear_right: silence all frames for 20 s" in stderr
    assert not os.path.exists(socket_path)
    nobody = run_cli("sim-inject", "--control", socket_path, "--truth")
    assert nobody.returncode == 1
    assert "no simulator answers" in nobody.stderr


@pytest.mark.parametrize("rate", ["5", "20000", "nan"])
@pytest.mark.integration
def test_sim_rejects_a_tick_rate_out_of_range(rate: str) -> None:
    result = run_cli("sim", "--interface", "virtual", "--tick-hz", rate, "--duration", "0.1")
    assert result.returncode == 2
    assert "--tick-hz" in result.stderr
