"""The host build (firmware_proto/c/board/host): its motor model equals the Python simulator's
bit for bit, and the program runs four C boards with the simulator's truth log and control
socket (here without a bus, ``--channel -``: this kernel has no CAN; the HIL suite runs it on
vcan0, tests/hil/test_drive_scenarios.py)."""

from __future__ import annotations

import json
import random
import socket
import struct
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mecanum_drive.sim.motor import Motor, MotorParams
from tests.protocol.cbuild import BOARD_DIR, BOARD_SOURCES, TEST_C_DIR, CBuild

HOST_DIR = BOARD_DIR / "host"
HOST_SOURCES = (*BOARD_SOURCES, HOST_DIR / "motor.c", HOST_DIR / "board_host.c")
WHEEL_ARGS = [
    arg
    for i, (name, direction) in enumerate(
        [("front_left", 1), ("front_right", -1), ("rear_left", 1), ("rear_right", -1)]
    )
    for arg in ("--wheel", f"{name},{i},{direction},9126.0")
]
#: T+ of a 0.0762 m wheel, lx 0.2, ly 0.15 (what the rig computes from the configuration).
FORWARD = ",".join(
    ["0.01905"] * 4 + ["-0.01905", "0.01905", "0.01905", "-0.01905"] + ["-0.0544", "0.0544"] * 2
)


def _bits(value: float) -> str:
    return f"{struct.unpack('<Q', struct.pack('<d', value))[0]:016x}"


def _motor_script(rng: random.Random) -> list[tuple[str, float, float]]:
    steps: list[tuple[str, float, float]] = []
    for _ in range(3000):
        if rng.random() < 0.01:
            steps.append(("reset", 0.0, 0.0))
            continue
        target = rng.choice([0.0, 5.0, -5.0, 30.0, -30.0, rng.uniform(-26.0, 26.0)])
        dt = rng.choice([1e-3, 1e-4, 1e-2, 0.05, 0.5, rng.uniform(1e-6, 0.1)])
        for _ in range(rng.randrange(1, 20)):
            steps.append(("step", target, dt))
    return steps


def test_host_motor_model_equals_the_python_model_bit_for_bit(c_build: CBuild) -> None:
    program = c_build.program(
        "motor_trace", (HOST_DIR / "motor.c", TEST_C_DIR / "motor_trace.c"), include=(HOST_DIR,)
    )
    params = MotorParams(0.03, 200.0, 25.0, 9126.0)
    motor = Motor(params, np.random.default_rng(0))
    steps = _motor_script(random.Random(16))
    expected = []
    lines = ["params 0.03 200.0 25.0 9126.0"]
    for kind, target, dt in steps:
        if kind == "reset":
            motor.reset_encoder()
            lines.append("reset")
            continue
        motor.step(target, dt)
        lines.append(f"step {target!r} {dt!r}")
        expected.append(
            f"{_bits(motor.velocity_radps)} {_bits(motor.angle_rad)} {_bits(motor.current_a())} "
            f"{motor.encoder_counts()}"
        )
    run = subprocess.run(
        [str(program)], input="\n".join(lines) + "\n", check=False, capture_output=True,
        text=True, timeout=60,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    actual = run.stdout.splitlines()
    assert len(actual) == len(expected)
    differing = [i for i, (a, b) in enumerate(zip(actual, expected, strict=True)) if a != b]
    assert differing == [], (
        f"{len(differing)} of {len(expected)} steps differ, first at {differing[0]}: "
        f"C {actual[differing[0]]} vs Python {expected[differing[0]]}"
    )


@pytest.fixture
def host_run(c_build: CBuild) -> Iterator[tuple[subprocess.Popen[str], Path, Path]]:
    """board_host without a bus, with a truth log, a control socket and a startup latch."""
    program = c_build.program("board_host", HOST_SOURCES, include=(HOST_DIR,), std="c11")
    with tempfile.TemporaryDirectory(prefix="mecanum-host-") as directory:
        truth = Path(directory) / "truth.jsonl"
        control = Path(directory) / "sim.sock"
        process = subprocess.Popen(
            [
                str(program), "--channel", "-", *WHEEL_ARGS, "--forward", FORWARD,
                "--firmware", "0.01,0.1,0.1,100", "--motor", "0.03,200,25,0.005",
                "--truth-log", str(truth), "--truth-rate", "20", "--control", str(control),
                "--latch", "front_left,over_temperature,0.2", "--duration", "30",
            ],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            yield process, truth, control
        finally:
            process.terminate()
            process.wait(timeout=10)


def _request(path: Path, request: dict[str, Any]) -> dict[str, Any]:
    with socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET) as sock:
        sock.settimeout(5.0)
        sock.connect(str(path))
        sock.send(json.dumps(request).encode())
        reply: dict[str, Any] = json.loads(sock.recv(65536))
        return reply


def _wait(predicate: Any, timeout_s: float = 10.0) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {predicate}")


def test_host_program_writes_truth_and_serves_the_control_socket(
    host_run: tuple[subprocess.Popen[str], Path, Path],
) -> None:
    process, truth, control = host_run
    _wait(lambda: control.exists() and truth.exists() and truth.stat().st_size > 0)
    assert _request(control, {"op": "ping"}) == {"ok": True, "op": "ping"}
    faults = _wait(lambda: _request(control, {"op": "faults"})["faults"], 5.0)
    assert faults[0]["event"] == "start"
    assert faults[0]["wheel"] == "front_left"
    assert faults[0]["what"] == "latch over_temperature"
    reply = _request(
        control, {"op": "inject", "fault": "silence", "wheel": "rear_right", "duration_s": 0.3}
    )
    assert reply["ok"], reply
    (injected,) = reply["injected"]
    assert injected["wheel"] == "rear_right"
    assert injected["fault"] == "silence all frames for 0.3 s"
    _wait(lambda: any(f["event"] == "end" for f in _request(control, {"op": "faults"})["faults"]))
    refused = _request(control, {"op": "inject", "fault": "reboot", "wheel": "rear_right"})
    assert refused["ok"] is False
    assert refused["error"]["issues"][0]["key"] == "fault"
    assert _request(control, {"op": "inject", "fault": "silence", "wheel": "nope"})["ok"] is False
    state = _request(control, {"op": "truth"})["truth"]
    assert state["wheels"]["front_left"]["state"] == "FAULT"
    assert state["wheels"]["front_left"]["faults"] == ["OVER_TEMPERATURE"]
    assert state["wheels"]["rear_right"]["state"] == "IDLE"
    process.terminate()
    assert process.wait(timeout=10) == 0
    lines = [json.loads(line) for line in truth.read_text(encoding="utf-8").splitlines()]
    assert len(lines) >= 2
    for line in lines:  # the keys tests/hil/drive_rig.py's TruthRecord reads
        assert {"t", "elapsed_s", "pose", "distance_m", "wheels", "twist"} <= set(line)
        assert set(line["wheels"]) == {"front_left", "front_right", "rear_left", "rear_right"}
        for wheel in line["wheels"].values():
            assert {"state", "faults", "speed_radps", "encoder_counts"} <= set(wheel)
    assert lines[1]["t"] - lines[0]["t"] == pytest.approx(0.05, abs=0.02)
    stderr = process.stderr.read() if process.stderr else ""
    assert "sim fault: t=0.2000 s front_left: latch over_temperature" in stderr


def test_host_program_refuses_bad_arguments(c_build: CBuild) -> None:
    program = c_build.program("board_host", HOST_SOURCES, include=(HOST_DIR,), std="c11")
    run = subprocess.run(
        [str(program), "--channel", "-", "--wheel", "front_left,16,1,9126"],
        check=False, capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert run.returncode == 2
    assert "--wheel: expected NAME,NODE_ID(0-15)" in run.stderr
