"""A real ROS 2 graph on loopback: the daemon (``run --simulate``), the node (``mecanum-drive
ros2``) and this test's own node, each its own process, on a random ``ROS_DOMAIN_ID`` with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a namespace of their own (another run on the
same domain cannot cross-talk).  One graph for the whole module; the tests run in file order
(driving first, from the origin; the destructive ones last).

Tolerances: the default simulation is clean (the demo reports odometry errors below a
millimetre), so odometry must follow the simulator's ground truth within 2 cm + 2 % of the path
and 2 degrees; the node's stamps are the recording's (the drive's own, on ROS time) within 2 ms.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.helpers import wait_for
from tests.ros2.conftest import require

require("rclpy", "nav_msgs", "sensor_msgs", "diagnostic_msgs", "std_srvs", "geometry_msgs")

import rclpy  # noqa: E402  (after the check: a missing extra is one clear failure)
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from mecanum_drive.api.client import DriveClient  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.slow]

REPO_ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 30.0
#: The test node's cmd_vel rate (Nav2's controller runs at 20 Hz).
CMD_HZ = 20.0


def _command(*args: str) -> list[str]:
    return [sys.executable, "-m", "mecanum_drive", "--log-level", "info", *args]


@dataclass
class Graph:
    """The three processes and the test's node."""

    tmp: Path
    config: Path
    socket_path: Path
    sim_control: Path
    namespace: str
    robot_name: str
    env: dict[str, str]
    daemon: subprocess.Popen[bytes]
    node_proc: subprocess.Popen[bytes] | None = None
    node_log: Path | None = None
    context: Any = None
    node: Any = None
    executor: Any = None
    cmd_pub: Any = None
    pose_pub: Any = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    received: dict[str, list[Any]] = field(default_factory=dict)
    clients: dict[str, Any] = field(default_factory=dict)

    # -- processes --------------------------------------------------------------------------------

    def logs(self) -> str:
        text = (self.tmp / "daemon.log").read_text(errors="replace")
        if self.node_log is not None and self.node_log.exists():
            text += "\n--- node ---\n" + self.node_log.read_text(errors="replace")
        return text[-6000:]

    def start_node(self) -> None:
        self.node_log = self.tmp / f"node-{time.monotonic_ns()}.log"
        with self.node_log.open("wb") as log_file:
            self.node_proc = subprocess.Popen(
                _command(
                    "ros2",
                    "--config",
                    str(self.config),
                    "--socket",
                    str(self.socket_path),
                    "--ros-args",
                    "-r",
                    f"__ns:={self.namespace}",
                    "-p",
                    "publish_rate:=50.0",
                    "-p",
                    "diagnostic_updater.period:=0.2",
                ),
                stdout=subprocess.DEVNULL,
                stderr=log_file,
                cwd=REPO_ROOT,
                env=self.env,
            )
        self.clear("odom")
        wait_for(
            lambda: self.take("odom"),
            START_TIMEOUT_S,
            what="odom from the node",
            alive=self.check_alive,
            detail=self.logs,
            poll_s=0.05,
        )
        # A node killed a moment ago still offers its services until its DDS lease runs out,
        # so "service ready" may mean the dead one: call until the new one answers.
        for _ in range(10):
            if self.call("disarm", timeout_s=2.0, required=False) is not None:
                return
        pytest.fail(f"the node's services never answered:\n{self.logs()}")

    def check_alive(self) -> None:
        for name, proc in (("daemon", self.daemon), ("node", self.node_proc)):
            if proc is not None and proc.poll() is not None:
                pytest.fail(f"the {name} exited with {proc.returncode}:\n{self.logs()}")

    def stop_node(self, sig: signal.Signals = signal.SIGTERM) -> int:
        proc = self.node_proc
        assert proc is not None
        self.node_proc = None
        if proc.poll() is None:
            proc.send_signal(sig)
            try:
                proc.wait(15.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                pytest.fail(f"the node ignored {sig.name}:\n{self.logs()}")
        return proc.returncode

    # -- the test node ----------------------------------------------------------------------------

    def topic(self, name: str) -> str:
        return f"{self.namespace}/{name}"

    def take(self, key: str) -> list[Any]:
        with self.lock:
            return list(self.received.get(key, []))

    def clear(self, key: str) -> None:
        with self.lock:
            self.received[key] = []

    def now_ns(self) -> int:
        return int(self.node.get_clock().now().nanoseconds)

    def publish(self, vx: float, vy: float, wz: float, *, stamp_ns: int | None = None) -> None:
        msg = TwistStamped()
        stamp = self.now_ns() if stamp_ns is None else stamp_ns
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.header.frame_id = "base_link"
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z = vx, vy, wz
        self.cmd_pub.publish(msg)

    def drive(self, vx: float, vy: float, wz: float, duration_s: float) -> None:
        """Publish the twist at CMD_HZ for ``duration_s`` (absolute deadlines)."""
        period = 1.0 / CMD_HZ
        start = next_send = time.monotonic()
        while next_send < start + duration_s:
            self.publish(vx, vy, wz)
            next_send += period
            time.sleep(max(0.0, next_send - time.monotonic()))

    def drive_until(
        self, vx: float, vy: float, wz: float, done: Callable[[], bool], timeout_s: float = 15.0
    ) -> None:
        """Publish the twist at CMD_HZ until ``done()`` (bounded: a loaded machine may starve
        the processes for seconds; the daemon's log says so)."""
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                with self.drive_client() as client:
                    health = client.health()
                pytest.fail(f"driving: state {health['state']} ({health['reason']})\n{self.logs()}")
            self.drive(vx, vy, wz, 0.2)

    def call(self, service: str, timeout_s: float = 10.0, *, required: bool = True) -> Any:
        """``(success, message)`` of a Trigger call; None if it did not answer in time and
        not ``required``."""
        client = self.clients[service]
        client.wait_for_service(timeout_sec=timeout_s)
        future = client.call_async(Trigger.Request())
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout_s):
            client.remove_pending_request(future)
            assert not required, f"~/{service} did not answer within {timeout_s:g} s"
            return None
        result = future.result()
        return bool(result.success), str(result.message)

    def drive_client(self) -> DriveClient:
        return DriveClient(self.socket_path, timeout_s=2.0, name="pytest-ros2")

    def truth(self) -> dict[str, Any]:
        with self.drive_client() as client:
            truth: dict[str, Any] = client.health()["truth"]
            return truth

    def our_diagnostics(self) -> list[Any]:
        return [
            array
            for array in self.take("diagnostics")
            if any(s.hardware_id.startswith(self.robot_name) for s in array.status)
        ]


def _listen(graph: Graph, key: str) -> Callable[[Any], None]:
    def callback(msg: Any) -> None:
        with graph.lock:
            graph.received.setdefault(key, []).append(msg)
            graph.received.setdefault(f"{key}/all", []).append(msg)  # never cleared

    return callback


@pytest.fixture(scope="module")
def graph(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Graph]:
    tmp = tmp_path_factory.mktemp("ros2")
    token = uuid.uuid4().hex[:8]
    cfg = yaml.safe_load((REPO_ROOT / "config" / "robot.yaml").read_text())
    cfg["robot_name"] = f"mdtest-{token}"
    cfg["daemon"]["telemetry_hz"] = 50.0  # the node's publish_rate
    config = tmp / "robot.yaml"
    config.write_text(yaml.safe_dump(cfg))
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(random.randint(1, 101)),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_LOG_DIR": str(tmp / "ros_log"),
    }
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update({k: env[k] for k in saved})  # this process's node joins the same graph
    socket_path, sim_control = tmp / "d.sock", tmp / "sim.sock"
    with (tmp / "daemon.log").open("wb") as log_file:
        daemon = subprocess.Popen(
            _command(
                "run",
                "--simulate",
                "--config",
                str(config),
                "--socket",
                str(socket_path),
                "--sim-control",
                str(sim_control),
                "--record",
                str(tmp / "graph.mcap"),
            ),
            stdout=subprocess.DEVNULL,
            stderr=log_file,
            cwd=REPO_ROOT,
            env=env,
        )
    g = Graph(
        tmp, config, socket_path, sim_control, f"/mdtest_{token}", cfg["robot_name"], env, daemon
    )
    try:
        wait_for(
            sim_control.exists, START_TIMEOUT_S, what="the daemon", alive=g.check_alive, poll_s=0.05
        )
        wait_for(socket_path.exists, START_TIMEOUT_S, what="the daemon's socket", poll_s=0.05)
        g.context = rclpy.Context()
        rclpy.init(context=g.context)
        node = Node(f"mdtest_{token}", context=g.context)
        g.node = node
        node.create_subscription(Odometry, g.topic("odom"), _listen(g, "odom"), 50)
        node.create_subscription(JointState, g.topic("joint_states"), _listen(g, "joints"), 50)
        node.create_subscription(DiagnosticArray, "/diagnostics", _listen(g, "diagnostics"), 50)
        g.cmd_pub = node.create_publisher(TwistStamped, g.topic("cmd_vel"), 10)
        g.pose_pub = node.create_publisher(PoseWithCovarianceStamped, g.topic("pose"), 10)
        for name in ("arm", "disarm", "estop", "clear_faults", "reset_odometry"):
            g.clients[name] = node.create_client(Trigger, g.topic(f"mecanum_drive/{name}"))
        g.executor = SingleThreadedExecutor(context=g.context)
        g.executor.add_node(node)
        threading.Thread(target=g.executor.spin, daemon=True).start()
        g.start_node()
        yield g
    finally:
        if g.node_proc is not None:
            g.stop_node()
        if g.executor is not None:
            g.executor.shutdown(timeout_sec=2.0)
        if g.node is not None:
            g.node.destroy_node()
        if g.context is not None:
            rclpy.shutdown(context=g.context)
        if daemon.poll() is None:
            daemon.send_signal(signal.SIGTERM)
            daemon.wait(15.0)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _arm(graph: Graph) -> None:
    """Arm from whatever state the previous test left (a loaded machine can stall the daemon
    past a board's 100 ms command watchdog between tests: the board faults, as it must)."""
    with graph.drive_client() as client:
        state = client.health()["state"]
    if state in ("FAULT", "ESTOP"):
        ok, message = graph.call("clear_faults")
        assert ok, message
    ok, message = graph.call("arm")
    assert ok, f"{message}\n{graph.logs()}"


def _moving(graph: Graph, vx: float) -> Callable[[], bool]:
    return lambda: abs(graph.truth()["twist"]["vx"] - vx) < 0.02


def test_cmd_vel_moves_the_truth_and_odom_follows(graph: Graph) -> None:
    _arm(graph)
    # A forward-left arc (within limits.*: 1 m/s, 1 m/s, 2 rad/s) until 0.5 m from the origin.
    graph.drive_until(
        0.3,
        0.1,
        0.2,
        lambda: math.hypot(graph.truth()["pose"]["x"], graph.truth()["pose"]["y"]) > 0.5,
    )
    truth = graph.truth()
    assert truth["twist"]["vx"] == pytest.approx(0.3, abs=0.02)
    # odom follows the truth (compared once stopped: both still).
    wait_for(lambda: abs(graph.truth()["twist"]["vx"]) < 1e-3, 3.0, what="the robot to stop")
    time.sleep(0.1)
    truth = graph.truth()
    odom = graph.take("odom")[-1]
    pose = odom.pose.pose
    error_m = math.hypot(pose.position.x - truth["pose"]["x"], pose.position.y - truth["pose"]["y"])
    assert error_m < 0.02 + 0.02 * truth["distance_m"], (error_m, truth)
    theta = 2.0 * math.atan2(pose.orientation.z, pose.orientation.w)
    heading_error = math.remainder(theta - truth["pose"]["theta"], math.tau)
    assert abs(heading_error) < math.radians(2.0), (theta, truth)
    assert odom.header.frame_id == "odom"
    assert odom.child_frame_id == "base_link"
    assert odom.pose.covariance[0] > 0.0  # the EKF's, not zeros


def test_joint_states_are_the_wheels(graph: Graph) -> None:
    graph.clear("joints")
    graph.drive_until(0.3, 0.0, 0.0, _moving(graph, 0.3))
    graph.clear("joints")
    graph.drive(0.3, 0.0, 0.0, 0.5)
    joints = graph.take("joints")
    assert joints, graph.logs()
    last = joints[-1]
    assert list(last.name) == [
        "front_left_wheel_joint",
        "front_right_wheel_joint",
        "rear_left_wheel_joint",
        "rear_right_wheel_joint",
    ]
    # Straight ahead at 0.3 m/s: every wheel rolls forward at v / r = 0.3 / 0.0762 rad/s.
    assert list(last.velocity) == pytest.approx([0.3 / 0.0762] * 4, rel=0.05)
    assert all(b > a for a, b in zip(joints[0].position, last.position, strict=True))


def test_wheels_stop_when_cmd_vel_stops(graph: Graph) -> None:
    graph.drive_until(0.3, 0.0, 0.0, _moving(graph, 0.3))
    graph.publish(0.3, 0.0, 0.0)
    last_command = time.monotonic()
    wait_for(lambda: abs(graph.truth()["twist"]["vx"]) < 1e-3, 3.0, what="the wheels to stop")
    stopped_after_s = time.monotonic() - last_command
    # Stopped by the daemon's control.cmd_timeout_s (0.5 s) and the ramp (0.3 m/s at 2 m/s^2),
    # not earlier: nothing else told it to stop.
    assert stopped_after_s > 0.45, stopped_after_s
    with graph.drive_client() as client:
        assert client.health()["state"] == "ACTIVE"


def test_stale_non_finite_and_out_of_range_cmd_vel_never_move_the_robot(graph: Graph) -> None:
    def bridge() -> dict[str, str]:
        for array in reversed(graph.our_diagnostics()):
            for status in array.status:
                if status.name == "mecanum_drive: ros2 bridge":
                    return {kv.key: kv.value for kv in status.values}
        return {}

    wait_for(bridge, 5.0, what="the bridge's diagnostics")
    forwarded = bridge()["cmd_vel_forwarded"]
    bad: list[tuple[str, Callable[[], None], Callable[[dict[str, str]], bool]]] = [
        # 2 s old: beyond reference_timeout (0.5 s)
        (
            "stale",
            lambda: graph.publish(0.5, 0.0, 0.0, stamp_ns=graph.now_ns() - 2_000_000_000),
            lambda v: v["cmd_vel_stale"] != "0",
        ),
        (
            "not finite",
            lambda: graph.publish(math.nan, 0.0, 0.0),
            lambda v: "not_finite=" in v["cmd_vel_refused"],
        ),
        # beyond limits.vx.velocity_mps (1.0): rejected
        (
            "out of range",
            lambda: graph.publish(5.0, 0.0, 0.0),
            lambda v: "out_of_range=" in v["cmd_vel_refused"],
        ),
    ]
    for what, send, counted in bad:
        # Re-sent until counted: the node keeps the newest cmd_vel only (depth 1).
        deadline = time.monotonic() + 10.0
        while not counted(bridge()):
            assert time.monotonic() < deadline, f"{what} cmd_vel never counted: {bridge()}"
            send()
            time.sleep(0.1)
        truth = graph.truth()
        assert abs(truth["twist"]["vx"]) < 1e-3, (what, truth)
    assert bridge()["cmd_vel_forwarded"] == forwarded  # none of them reached the daemon's loop


def _bridge_values(graph: Graph) -> dict[str, str]:
    for array in reversed(graph.our_diagnostics()):
        for status in array.status:
            if status.name == "mecanum_drive: ros2 bridge":
                return {kv.key: kv.value for kv in status.values}
    return {}


def test_a_pose_on_the_pose_topic_is_fused_at_its_stamp(graph: Graph) -> None:
    # The latest odom, sent back as an absolute pose with its own stamp (the measurement's time
    # on ROS time) and a 1 cm / 1 deg covariance: the daemon fuses it at that time (docs/ros2.md).
    wait_for(lambda: graph.take("odom"), 5.0, what="odom")
    odom = graph.take("odom")[-1]
    msg = PoseWithCovarianceStamped()
    msg.header.stamp = odom.header.stamp
    msg.header.frame_id = "odom"
    msg.pose.pose = odom.pose.pose
    cov = [0.0] * 36
    cov[0], cov[7], cov[35] = 1e-4, 1e-4, 3e-4
    for i in (14, 21, 28):
        cov[i] = 1e6
    msg.pose.covariance = cov
    graph.pose_pub.publish(msg)
    # A pose in another frame is refused by the node, counted and logged once.
    wrong = PoseWithCovarianceStamped()
    wrong.header = msg.header
    wrong.header.frame_id = "map"
    wrong.pose = msg.pose
    graph.pose_pub.publish(wrong)
    wait_for(
        lambda: (
            int(_bridge_values(graph).get("poses_accepted", "0")) >= 1
            and int(_bridge_values(graph).get("poses_refused_frame_id", "0")) >= 1
        ),
        10.0,
        what=f"the pose counted in the bridge's diagnostics: {_bridge_values(graph)}",
    )


def test_services_answer_with_the_drives_reason(graph: Graph) -> None:
    ok, message = graph.call("estop")
    assert ok
    assert message.startswith("ESTOP: e-stop requested")
    # A bad request: arming a latched e-stop is refused, and says what to do.
    ok, message = graph.call("arm")
    assert not ok
    assert "arm refused in ESTOP: clear faults first" in message
    ok, message = graph.call("clear_faults")
    assert ok
    assert message == "DISABLED: faults cleared (was ESTOP)"
    ok, message = graph.call("arm")
    assert (ok, message) == (True, "ACTIVE: all boards armed")
    ok, message = graph.call("disarm")
    assert (ok, message) == (True, "DISABLED: disarmed on request")
    ok, message = graph.call("reset_odometry")
    assert ok
    assert message.startswith("odometry reset to x=0 m y=0 m theta=0 rad")
    wait_for(
        lambda: abs(graph.take("odom")[-1].pose.pose.position.x) < 1e-6,
        2.0,
        what="odom back at the origin",
    )


def test_a_killed_node_leaves_the_wheels_stopping(graph: Graph) -> None:
    _arm(graph)
    stop = threading.Event()
    driver = threading.Thread(
        target=lambda: [
            graph.publish(0.3, 0.0, 0.0) or time.sleep(0.05) for _ in iter(stop.is_set, True)
        ]
    )
    driver.start()
    try:
        wait_for(lambda: graph.truth()["twist"]["vx"] > 0.25, 3.0, what="driving")
        assert graph.stop_node(signal.SIGKILL) == -signal.SIGKILL
        killed = time.monotonic()
        wait_for(lambda: abs(graph.truth()["twist"]["vx"]) < 1e-3, 3.0, what="the wheels to stop")
        # The daemon zeroed the twist of the vanished client at once (docs/api.md,
        # "Disconnect"): well before the command timeout.
        assert time.monotonic() - killed < 1.0
    finally:
        stop.set()
        driver.join()
    with graph.drive_client() as client:
        assert client.health()["server"]["zeroed_on_disconnect"] >= 1
    graph.start_node()


def test_a_silenced_board_is_an_error_and_the_drive_faults(graph: Graph) -> None:
    _arm(graph)
    graph.clear("diagnostics")
    subprocess.run(
        _command(
            "sim-inject", "--control", str(graph.sim_control), "{fault: silence, wheel: rear_right}"
        ),
        check=True,
        capture_output=True,
        cwd=REPO_ROOT,
        env=graph.env,
        timeout=30,
    )

    def faulted() -> dict[str, Any] | None:
        for array in reversed(graph.our_diagnostics()):
            statuses = {s.name: s for s in array.status}
            drive = statuses["mecanum_drive: drive"]
            board = statuses["mecanum_drive: board rear_right"]
            if drive.level == b"\x02" and board.level == b"\x02":
                return {"drive": drive.message, "board": board.message}
        return None

    seen = wait_for(
        faulted, 5.0, what="diagnostics: rear_right ERROR, drive ERROR", detail=graph.logs
    )
    assert seen["drive"].startswith("FAULT: rear_right:"), seen
    with graph.drive_client() as client:
        health = client.health()
    assert health["state"] == "FAULT"
    assert health["reason"].startswith("rear_right:"), json.dumps(health["reason"])
    ok, message = graph.call("arm")
    assert not ok
    assert message.startswith("FAULT: arm refused in FAULT"), message


def test_a_bad_parameter_is_a_configuration_error(graph: Graph) -> None:
    result = subprocess.run(
        _command(
            "ros2",
            "--socket",
            str(graph.socket_path),
            "--ros-args",
            "-r",
            f"__ns:={graph.namespace}_bad",
            "-p",
            "joint_names:=[a, b]",
            "-p",
            "publish_rate:=0.0",
        ),
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        env=graph.env,
        timeout=60,
        check=False,
    )
    assert result.returncode == 78, result.stderr
    assert "ROS parameters: 2 problems:" in result.stderr
    assert "publish_rate: got 0.0, expected a number > 0" in result.stderr
    assert "joint_names: got 2 names, expected 4" in result.stderr


def test_no_daemon_is_a_runtime_fault(graph: Graph) -> None:
    result = subprocess.run(
        _command("ros2", "--socket", str(graph.tmp / "nobody.sock")),
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        env=graph.env,
        timeout=60,
        check=False,
    )
    assert result.returncode == 1, result.stderr
    assert "cannot connect to" in result.stderr


def test_the_nodes_odometry_is_the_drives_with_its_stamps(graph: Graph) -> None:
    # The daemon's MCAP recording holds every odometry estimate, stamped with its measurement
    # time on the system clock (ROS time here).  Every odom the node published is one of them,
    # with the same stamp: the time of the measurement, not the time of publishing.
    from rosbags.highlevel import AnyReader

    graph.stop_node()
    graph.daemon.send_signal(signal.SIGTERM)
    assert graph.daemon.wait(15.0) == 0, graph.logs()
    recorded: dict[tuple[float, float], list[int]] = {}
    with AnyReader([graph.tmp / "graph.mcap"]) as reader:
        odom = [c for c in reader.connections if c.topic == "/odom"]
        for connection, _t, raw in reader.messages(connections=odom):
            msg = reader.deserialize(raw, connection.msgtype)
            key = (msg.pose.pose.position.x, msg.pose.pose.position.y)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            recorded.setdefault(key, []).append(stamp)
    published = graph.take("odom/all")
    assert len(published) > 200
    for msg in published:
        stamps = recorded.get((msg.pose.pose.position.x, msg.pose.pose.position.y))
        assert stamps is not None, msg
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert min(abs(stamp - s) for s in stamps) < 2_000_000, (stamp, stamps[:3])
