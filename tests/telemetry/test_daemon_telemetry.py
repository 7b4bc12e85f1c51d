"""The daemon's telemetry end to end: ``run --simulate --record FILE.mcap --foxglove 0`` driven
through the socket API, the MCAP file read back by an independent reader (rosbags, its own CDR
decoder), a websocket client on the live view, and the replay of the recording.

One daemon for the module (the MCAP file is read after it stopped); a second, short one shows
that the live view listens exactly where it is told.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml

from firmware_proto.codec import default_codec
from mecanum_drive.api.client import DriveClient
from mecanum_drive.cli.shell import EXIT_OK, main
from mecanum_drive.telemetry.messages import CHANNELS
from mecanum_drive.telemetry.schemas import schema_text
from tests.helpers import wait_for
from tests.ros2.conftest import require

require("mcap", "mcap_ros2", "foxglove", "rosbags", "websockets")

from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from websockets.sync.client import connect  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.slow]

REPO_ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 30.0
FOXGLOVE_SUBPROTOCOL = "foxglove.sdk.v1"


@dataclass
class Run:
    """What the module's daemon did, and where its files are."""

    tmp: Path
    mcap: Path
    log: Path
    port: int
    listening: set[str] = field(default_factory=set)
    events: list[dict[str, Any]] = field(default_factory=list)
    truth: dict[str, Any] = field(default_factory=dict)
    health: dict[str, Any] = field(default_factory=dict)
    live: list[tuple[str, bytes]] = field(default_factory=list)
    advertised: list[dict[str, Any]] = field(default_factory=list)
    server_info: dict[str, Any] = field(default_factory=dict)
    returncode: int | None = None


def _start(tmp: Path, name: str, *extra: str) -> tuple[subprocess.Popen[bytes], Path, Path]:
    cfg = yaml.safe_load((REPO_ROOT / "config" / "robot.yaml").read_text())
    cfg["daemon"]["telemetry_hz"] = 50.0
    config = tmp / f"{name}.yaml"
    config.write_text(yaml.safe_dump(cfg))
    socket_path, log = tmp / f"{name}.sock", tmp / f"{name}.log"
    command = [sys.executable, "-m", "mecanum_drive", "--log-level", "info", "run", "--simulate"]
    with log.open("wb") as log_file:
        proc = subprocess.Popen(
            [*command, "--config", str(config), "--socket", str(socket_path), *extra],
            stdout=subprocess.DEVNULL,
            stderr=log_file,
            cwd=REPO_ROOT,
        )

    def alive() -> None:
        if proc.poll() is not None:
            pytest.fail(f"daemon exited with {proc.returncode}:\n{log.read_text()}")

    wait_for(socket_path.exists, START_TIMEOUT_S, what="the daemon's socket", alive=alive)
    wait_for(lambda: "ready:" in log.read_text(), START_TIMEOUT_S, what="ready", alive=alive)
    return proc, socket_path, log


def _live_port(log: Path) -> int:
    found = re.search(r"Foxglove live view on ws://[0-9.]+:([0-9]+)", log.read_text())
    assert found, log.read_text()
    return int(found.group(1))


def _listening(port: int) -> set[str]:
    """The IPv4 addresses a TCP socket listens on at ``port`` (from /proc/net/tcp)."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, port_hex = local.split(":")
        if state == "0A" and int(port_hex, 16) == port:
            found.add(socket.inet_ntoa(struct.pack("<I", int(address, 16))))
    return found


def _subscribe_live(run: Run, topics: set[str], frames: int) -> None:
    """Connect to the live view, subscribe to ``topics``, keep ``frames`` messages."""
    with connect(
        f"ws://127.0.0.1:{run.port}", subprotocols=[FOXGLOVE_SUBPROTOCOL], open_timeout=10
    ) as ws:
        run.server_info = json.loads(ws.recv(timeout=5))
        advertise = json.loads(ws.recv(timeout=5))
        assert advertise["op"] == "advertise", advertise
        run.advertised = advertise["channels"]
        wanted = [c for c in run.advertised if c["topic"] in topics]
        topic_of = {i: c["topic"] for i, c in enumerate(wanted, start=1)}
        ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [
                        {"id": i, "channelId": c["id"]} for i, c in enumerate(wanted, 1)
                    ],
                }
            )
        )
        deadline = time.monotonic() + 10.0
        while len(run.live) < frames and time.monotonic() < deadline:
            data = ws.recv(timeout=5)
            if isinstance(data, bytes) and data[0] == 0x01:  # opcode 1: message data
                subscription, _log_time = struct.unpack_from("<IQ", data, 1)
                run.live.append((topic_of[subscription], data[13:]))


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    tmp = tmp_path_factory.mktemp("telemetry")
    mcap = tmp / "drive.mcap"
    proc, socket_path, log = _start(tmp, "d", "--record", str(mcap), "--foxglove", "0")
    result = Run(tmp, mcap, log, _live_port(log))
    result.listening = _listening(result.port)
    try:
        with DriveClient(socket_path, timeout_s=2.0, name="pytest") as client:
            client.subscribe(50.0, ["odometry"])
            client.arm()
            client.wait_state("ACTIVE")
            _subscribe_live(result, {"/odom", "/joint_states"}, 20)
            for _ in range(40):  # 2 s of an arc at 20 Hz
                client.set_twist(0.3, 0.1, 0.2)
                result.events += [e["data"] for e in client.poll(0.05) if e["topic"] == "odometry"]
            client.set_twist(0.0, 0.0, 0.0)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                result.events += [e["data"] for e in client.poll(0.05) if e["topic"] == "odometry"]
            result.truth = client.health()["truth"]
            result.health = client.health()
    finally:
        proc.send_signal(signal.SIGTERM)
        result.returncode = proc.wait(15.0)
    return result


def _read(path: Path) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    with AnyReader([path]) as reader:
        for connection, _t, raw in reader.messages():
            out.setdefault(connection.topic, []).append(reader.deserialize(raw, connection.msgtype))
    return out


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def test_the_daemon_records_and_stops_cleanly(run: Run) -> None:
    assert run.returncode == 0, run.log.read_text()
    assert "telemetry:" in run.log.read_text()
    assert " 0 dropped, 0 write errors" in run.log.read_text()
    loop = run.health["loop"]
    # The recorder's writer shares the GIL with the control loop: at most 1 % missed cycles.
    assert loop["missed_cycles"] <= 0.01 * loop["cycles"], loop


def test_every_odometry_event_is_in_the_recording(run: Run) -> None:
    recorded = _read(run.mcap)
    assert set(recorded) == {c.topic for c in CHANNELS}
    # Keyed by values that change with every estimate (at a standstill the pose does not).
    by_pose = {
        (o.pose.pose.position.x, o.pose.pose.position.y, o.pose.covariance[0]): o
        for o in recorded["/odom"]
    }
    offsets = []
    published = [e for e in run.events if e["initialized"]]
    assert len(published) > 50
    for event in published:
        key = (event["pose"]["x"], event["pose"]["y"], event["pose_covariance"][0])
        odom = by_pose.get(key)
        assert odom is not None, event
        assert odom.header.frame_id == event["frame_id"]
        assert odom.child_frame_id == event["child_frame_id"]
        assert 2.0 * math.atan2(odom.pose.pose.orientation.z, odom.pose.pose.orientation.w) == (
            pytest.approx(event["pose"]["theta"], abs=1e-12)
        )
        assert list(odom.pose.covariance) == event["pose_covariance"]
        assert list(odom.twist.covariance) == event["twist_covariance"]
        assert odom.twist.twist.angular.z == event["twist"]["wz"]
        offsets.append(_stamp_ns(odom) - round(event["stamp_s"] * 1e9))
    # One clock offset (epoch - monotonic) for all: the stamps are the drive's, moved.
    assert max(offsets) - min(offsets) < 2_000_000


def test_the_recording_holds_frames_joints_commands_truth_and_diagnostics(run: Run) -> None:
    recorded = _read(run.mcap)
    codec = default_codec()
    commands = Counter(
        type(codec.decode(f.id, bytes(f.data[: f.dlc]))).__name__ for f in recorded["/to_can_bus"]
    )
    # 4 per cycle at 100 Hz for over 3 s; a loaded machine runs fewer cycles: at least 1 s.
    assert commands["WheelCommand"] > 4 * 100, commands
    assert len(recorded["/from_can_bus"]) > 4 * 100
    assert {f.header.frame_id for f in recorded["/from_can_bus"]} == {"can0"} or all(
        f.header.frame_id.startswith("mecanum-sim-") for f in recorded["/from_can_bus"]
    )
    joints = recorded["/joint_states"]
    assert joints[-1].name[0] == "front_left_wheel_joint"
    assert all(b > a for a, b in zip(joints[0].position, joints[-1].position, strict=True))
    assert any(
        (c.twist.linear.x, c.twist.linear.y, c.twist.angular.z) == (0.3, 0.1, 0.2)
        for c in recorded["/cmd_vel"]
    )
    assert max(c.twist.linear.x for c in recorded["/cmd_vel_out"]) == pytest.approx(0.3)
    truth = recorded["/sim/ground_truth"][-1]
    assert truth.pose.pose.position.x == pytest.approx(run.truth["pose"]["x"], abs=1e-3)
    boards = [
        s
        for array in recorded["/diagnostics"]
        for s in array.status
        if s.name == "mecanum_drive: board rear_right"
    ]
    values = {kv.key: kv.value for kv in boards[-1].values}
    assert float(values["bus_voltage_v"]) > 10.0, values
    assert values["temperature_c"] != "n/a"


def test_replay_reads_the_mcap_recording(run: Run, tmp_path: Path) -> None:
    track = tmp_path / "track.json"
    assert main(["replay", str(run.mcap), "--output", str(track)]) == EXIT_OK
    final = json.loads(track.read_text())["final"]
    last = run.events[-1]
    # The same frames through the same receive path and odometry: the same pose.
    assert final["x_m"] == pytest.approx(last["pose"]["x"], abs=0.01)
    assert final["y_m"] == pytest.approx(last["pose"]["y"], abs=0.01)
    assert final["theta_rad"] == pytest.approx(last["pose"]["theta"], abs=0.01)


def test_the_live_view_serves_the_recordings_channels_and_odometry(run: Run) -> None:
    assert run.server_info["capabilities"] == []  # no client publishing, services, parameters
    advertised = {c["topic"]: c for c in run.advertised}
    assert set(advertised) == {c.topic for c in CHANNELS}
    for channel in CHANNELS:
        entry = advertised[channel.topic]
        assert (entry["schemaName"], entry["schemaEncoding"], entry["encoding"]) == (
            channel.type_name,
            "ros2msg",
            "cdr",
        )
        assert entry["schema"] == schema_text(channel.type_name)
    store = get_typestore(Stores.ROS2_JAZZY)  # an independent decoder, with its own types
    odoms = [
        store.deserialize_cdr(data, "nav_msgs/msg/Odometry")
        for t, d in run.live
        if t == "/odom"
        for data in (d,)
    ]
    assert len(odoms) >= 5
    assert {o.header.frame_id for o in odoms} == {"odom"}
    # The very bytes of the recording: one encoder, two sinks.
    with AnyReader([run.mcap]) as reader:
        odom = [c for c in reader.connections if c.topic == "/odom"]
        recorded = {bytes(raw) for _c, _t, raw in reader.messages(connections=odom)}
    assert all(data in recorded for topic, data in run.live if topic == "/odom")


def test_the_live_view_listens_on_loopback_unless_told(run: Run, tmp_path: Path) -> None:
    # The module's daemon: "--foxglove 0", no host: loopback only, on no other address.
    assert run.listening == {"127.0.0.1"}
    # Given a host, there and only there (127.0.0.2 is loopback too: nothing leaves the host).
    proc, _socket, log = _start(tmp_path, "other", "--foxglove", "127.0.0.2:0")
    try:
        port = _live_port(log)
        assert _listening(port) == {"127.0.0.2"}
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection(("127.0.0.1", port), timeout=2.0)
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(15.0) == 0


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("70000", "a port 0..65535"),
        ("host:", "a port 0..65535"),
        (":8765", "the host before ':' is empty"),
        ("::1:8765", "in brackets"),
    ],
)
def test_a_bad_foxglove_address_is_a_usage_error(
    value: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exited:
        main(["run", "--simulate", "--foxglove", value])
    assert exited.value.code == 2
    assert message in capsys.readouterr().err


def test_sim_control_without_simulate_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", "--sim-control", str(tmp_path / "s.sock")]) == 2
    assert "--sim-control: only with --simulate" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []
