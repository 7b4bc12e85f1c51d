"""The ROS 2 node: ``cmd_vel`` and ``pose`` (absolute poses to fuse) in; ``odom``, ``/tf``,
``joint_states``, ``/diagnostics`` out;
arm, disarm, e-stop, clear faults and odometry reset as services.  docs/ros2.md has the tables.

It is a client of the daemon's socket API with two connections: one for commands (``cmd_vel``
and the services, in rclpy's executor threads), one subscribed to the ``odometry`` and
``health`` topics at ``publish_rate`` (a thread of its own publishes what arrives).  Stamps are
the drive's (the time of the wheel measurement), moved to ROS time by the offset between the
two clocks (:class:`~mecanum_drive.telemetry.stamps.StampMap`), never the time of publishing.

Lifecycle as the daemon's: :meth:`Ros2Bridge.startup`, :meth:`Ros2Bridge.main_loop`,
:meth:`Ros2Bridge.shutdown`; SIGINT, SIGTERM and SIGHUP stop it (rclpy's own signal handlers
are not installed).  The daemon going away is a runtime fault (exit 1); at shutdown the node
commands zero and, with ``disarm_on_exit``, disarms.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from mecanum_drive.api.client import DriveClient, DriveClientError
from mecanum_drive.config import RobotConfig
from mecanum_drive.errors import ConfigError, ConfigIssue, DriveError
from mecanum_drive.ros2.convert import pose_fields, to_ros
from mecanum_drive.ros2.gate import Admission, CommandGate
from mecanum_drive.ros2.wheels import WheelStates, check_joint_names
from mecanum_drive.runtime.log_format import startup_message
from mecanum_drive.runtime.signals import STOP_SIGNALS, ExitRequest, signal_name
from mecanum_drive.telemetry import messages as m
from mecanum_drive.telemetry.stamps import StampMap

try:  # not among the registry's ROS 2 wheels; present where a ROS 2 install is sourced
    from tf2_msgs.msg import TFMessage
except ImportError:
    TFMessage = None

log = logging.getLogger(__name__)

#: Publishers of state (odom, joint_states, diagnostics): what rclcpp's default is and what
#: robot_localization, Nav2 and robot_state_publisher subscribe with (a reliable publisher
#: also serves a best-effort, SensorDataQoS, subscriber).
STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: /tf as tf2_ros' TransformBroadcaster publishes it.
TF_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: cmd_vel: the newest command only; best effort matches reliable and best-effort publishers
#: alike (Nav2's controller and velocity smoother, teleop_twist_keyboard, joystick teleop).
CMD_VEL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
#: Absolute poses (a camera tag, a lidar matcher, motion capture): every one counts, so a few
#: are queued; reliable and best-effort publishers alike are matched.
POSE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
#: How often a service call re-reads the health while it waits for the drive, s.
SERVICE_POLL_S = 0.02
#: The main thread's longest sleep between checks of the node's threads, s.
SUPERVISE_PERIOD_S = 0.1


@dataclass(frozen=True, slots=True)
class BridgeSettings:
    """What the node is started with.

    :param cfg: the robot configuration (the daemon's: health limits for the diagnostics).
    :param socket_path: the daemon's socket.
    :param ros_args: arguments for rclpy after ``--ros-args`` (``-p name:=value``, ``-r``).
    :param node_name: the node's name (``--ros-args -r __node:=...`` overrides it).
    """

    cfg: RobotConfig
    socket_path: str
    ros_args: tuple[str, ...] = ()
    node_name: str = "mecanum_drive"


@dataclass(frozen=True, slots=True)
class NodeParameters:
    """The node's parameters, read once at start (names as ros2_controllers' drive
    controllers'; docs/ros2.md)."""

    use_stamped_vel: bool
    reference_timeout: float
    publish_rate: float
    odom_frame_id: str
    base_frame_id: str
    enable_odom_tf: bool
    joint_names: tuple[str, ...]
    diagnostic_period: float
    disarm_on_exit: bool


class DriveNode(Node):
    """The rclpy node (see the module docstring).

    :param commands: the command connection (shared by ``cmd_vel`` and the services).
    :param info: the daemon's ``hello`` reply (frame ids, ``cmd_timeout_s``, ``robot_name``).
    """

    def __init__(
        self,
        settings: BridgeSettings,
        commands: DriveClient,
        info: Mapping[str, Any],
        *,
        context: Any,
    ) -> None:
        super().__init__(settings.node_name, context=context)
        self._cfg = settings.cfg
        self._commands = commands
        self._period_s = 1.0 / float(info.get("loop_hz", settings.cfg.control.loop_hz))
        self.robot_name = str(info.get("robot_name", settings.cfg.robot_name))
        self.params = self._declare_parameters(info)
        p = self.params
        self.gate = CommandGate(p.reference_timeout)
        self._unstamped_warned = False
        self._refusal_logged: dict[str, float] = {}
        self._limits = m.DiagnosticLimits(
            settings.cfg.health.status_timeout_s, settings.cfg.health.feedback_timeout_s
        )
        self._wheels = WheelStates()
        #: Poses handed to the daemon: accepted, and refused by reason (the daemon's or
        #: ``frame_id`` when the message's frame is not the odometry's).
        self.poses_accepted = 0
        self.pose_refusals: dict[str, int] = {}
        self._pose_frame_warned = False
        self._next_diagnostics_s = -math.inf
        self.events_dropped = 0
        self.odom_pub = self.create_publisher(Odometry, "odom", STATE_QOS)
        self.joint_pub = self.create_publisher(JointState, "joint_states", STATE_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STATE_QOS)
        self.tf_pub = None
        if p.enable_odom_tf:
            if TFMessage is None:
                log.warning(
                    "enable_odom_tf: tf2_msgs is not installed (the package registry has no "
                    "wheel of it), so /tf is not published; let robot_localization publish "
                    "odom -> base_link, or run with a sourced ROS 2 install (docs/ros2.md)"
                )
            else:
                self.tf_pub = self.create_publisher(TFMessage, "/tf", TF_QOS)
        command_group = MutuallyExclusiveCallbackGroup()
        service_group = MutuallyExclusiveCallbackGroup()
        self.create_subscription(
            TwistStamped if p.use_stamped_vel else Twist,
            "cmd_vel",
            self._on_cmd_vel,
            CMD_VEL_QOS,
            callback_group=command_group,
        )
        self.create_subscription(
            PoseWithCovarianceStamped,
            "pose",
            self._on_pose,
            POSE_QOS,
            callback_group=command_group,
        )
        services: dict[str, Callable[[], tuple[bool, str]]] = {
            "arm": self._arm,
            "disarm": self._disarm,
            "estop": self._estop,
            "clear_faults": self._clear_faults,
            "reset_odometry": self._reset_odometry,
        }
        for name, handler in services.items():
            self.create_service(
                Trigger, f"~/{name}", _trigger(handler), callback_group=service_group
            )

    # -- parameters ------------------------------------------------------------------------------

    def _declare_parameters(self, info: Mapping[str, Any]) -> NodeParameters:
        def declare(name: str, default: Any, description: str) -> Any:
            descriptor = ParameterDescriptor(description=description, read_only=True)
            return self.declare_parameter(name, default, descriptor).value

        cmd_timeout_s = float(info.get("cmd_timeout_s", self._cfg.control.cmd_timeout_s))
        params = NodeParameters(
            use_stamped_vel=bool(
                declare("use_stamped_vel", True, "cmd_vel is TwistStamped (true) or Twist (false)")
            ),
            reference_timeout=float(
                declare(
                    "reference_timeout",
                    cmd_timeout_s,
                    "s: a TwistStamped older than this is dropped (default: the daemon's "
                    "control.cmd_timeout_s, which stops the wheels by itself)",
                )
            ),
            publish_rate=float(
                declare("publish_rate", 50.0, "Hz: odom and joint_states (<= daemon.telemetry_hz)")
            ),
            odom_frame_id=str(
                declare("odom_frame_id", str(info.get("frame_id", "odom")), "odometry frame")
            ),
            base_frame_id=str(
                declare(
                    "base_frame_id", str(info.get("child_frame_id", "base_link")), "robot frame"
                )
            ),
            enable_odom_tf=bool(
                declare("enable_odom_tf", True, "publish odom -> base_link on /tf")
            ),
            joint_names=tuple(
                declare(
                    "joint_names",
                    list(m.WHEEL_JOINT_NAMES),
                    "wheel joints: front_left, front_right, rear_left, rear_right",
                )
            ),
            diagnostic_period=float(
                declare("diagnostic_updater.period", 1.0, "s between /diagnostics messages")
            ),
            disarm_on_exit=bool(
                declare("disarm_on_exit", True, "disarm the drive when the node stops")
            ),
        )
        issues = []
        for name, value in (
            ("reference_timeout", params.reference_timeout),
            ("publish_rate", params.publish_rate),
            ("diagnostic_updater.period", params.diagnostic_period),
        ):
            if not (math.isfinite(value) and value > 0.0):
                issues.append(ConfigIssue(name, f"got {value!r}, expected a number > 0"))
        problem = check_joint_names(params.joint_names)
        if problem is not None:
            issues.append(ConfigIssue("joint_names", problem))
        for name, frame in (
            ("odom_frame_id", params.odom_frame_id),
            ("base_frame_id", params.base_frame_id),
        ):
            if not frame:
                issues.append(ConfigIssue(name, "got '', expected a frame id"))
        if issues:
            raise ConfigError(issues, "ROS parameters")
        return params

    # -- cmd_vel ---------------------------------------------------------------------------------

    def _on_cmd_vel(self, msg: Any) -> None:
        gate = self.gate
        if self.params.use_stamped_vel:
            stamp = msg.header.stamp
            admission = gate.admit(
                int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec),
                self.get_clock().now().nanoseconds,
            )
            twist = msg.twist
        else:
            admission = gate.admit(None, 0)
            twist = msg
        if admission is Admission.UNSTAMPED and not self._unstamped_warned:
            self._unstamped_warned = True
            log.warning("cmd_vel with a zero stamp: taken as now (shown once; counted)")
        if admission in (Admission.STALE, Admission.FUTURE):
            self._log_refusal(admission.value, "cmd_vel dropped: stamped beyond reference_timeout")
            return
        try:
            reply = self._commands.set_twist(twist.linear.x, twist.linear.y, twist.angular.z)
        except DriveClientError as exc:
            gate.count_refusal(exc.code)
            self._log_refusal(exc.code, f"cmd_vel refused: {exc}")
            return
        gate.count_reply(clamped=bool(reply.get("clamped")))

    # -- pose ------------------------------------------------------------------------------------

    def _on_pose(self, msg: Any) -> None:
        """An absolute pose: the daemon fuses it at its header stamp (docs/ros2.md, "pose")."""
        frame = str(msg.header.frame_id)
        if frame != self.params.odom_frame_id:
            self._count_pose_refusal("frame_id")
            if not self._pose_frame_warned:
                self._pose_frame_warned = True
                log.warning(
                    "pose in frame %r refused: only the odometry's frame %r is fused (shown "
                    "once; counted in /diagnostics)",
                    frame,
                    self.params.odom_frame_id,
                )
            return
        clock = StampMap.read(lambda: int(self.get_clock().now().nanoseconds))
        fields = pose_fields(msg, clock)
        try:
            reply = self._commands.add_pose(
                fields.x,
                fields.y,
                fields.theta,
                fields.covariance,
                stamp_s=fields.stamp_s,
            )
        except DriveClientError as exc:
            self._count_pose_refusal(exc.code)
            self._log_refusal(f"pose:{exc.code}", f"pose refused: {exc}")
            return
        if reply.get("accepted"):
            self.poses_accepted += 1
            return
        reason = str(reply.get("reason"))
        self._count_pose_refusal(reason)
        self._log_refusal(f"pose:{reason}", f"pose not fused: {reason}")

    def _count_pose_refusal(self, reason: str) -> None:
        self.pose_refusals[reason] = self.pose_refusals.get(reason, 0) + 1

    def _log_refusal(self, code: str, message: str) -> None:
        """One warning per kind of refusal per 5 s (they are counted in the diagnostics)."""
        now = time.monotonic()
        if now - self._refusal_logged.get(code, -math.inf) >= 5.0:
            self._refusal_logged[code] = now
            log.warning("%s (further ones counted in /diagnostics for 5 s)", message)

    # -- services ------------------------------------------------------------------------------

    def _arm(self) -> tuple[bool, str]:
        h = self._cfg.health
        return self._request(
            self._commands.arm,
            done=lambda s, r: s in ("ACTIVE", "FAULT", "ESTOP") or r.startswith("arm refused"),
            success=lambda s: s == "ACTIVE",
            wait_s=2.0 * h.arming_timeout_s + 0.5,  # pending, then ARMING, each up to it
        )

    def _disarm(self) -> tuple[bool, str]:
        return self._request(
            self._commands.disarm,
            done=lambda s, r: s not in ("ARMING", "ACTIVE"),
            success=lambda s: s not in ("ARMING", "ACTIVE"),
        )

    def _estop(self) -> tuple[bool, str]:
        return self._request(
            self._commands.estop, done=lambda s, r: s == "ESTOP", success=lambda s: s == "ESTOP"
        )

    def _clear_faults(self) -> tuple[bool, str]:
        return self._request(
            self._commands.clear_faults,
            done=lambda s, r: s not in ("FAULT", "ESTOP"),
            success=lambda s: s not in ("FAULT", "ESTOP"),
        )

    def _reset_odometry(self) -> tuple[bool, str]:
        pose = self._commands.reset_odometry().get("pose", {})
        return True, (
            f"odometry reset to x={pose.get('x', 0.0):g} m y={pose.get('y', 0.0):g} m "
            f"theta={pose.get('theta', 0.0):g} rad at the next control cycle"
        )

    def _request(
        self,
        send: Callable[[], Any],
        *,
        done: Callable[[str, str], bool],
        success: Callable[[str], bool],
        wait_s: float = 1.0,
    ) -> tuple[bool, str]:
        """Send a state request, then wait (up to ``wait_s``, and at least two control periods,
        since requests apply at the next cycle) for the state it leads to."""
        client = self._commands
        send()
        sent_s = time.monotonic()
        deadline = sent_s + wait_s
        # The daemon reuses a health snapshot for up to HEALTH_CACHE_S (20 ms): a snapshot read
        # that long after two cycles has seen the request applied.
        settle_s = 2.0 * self._period_s + 0.025
        while True:
            health = client.health()
            state, reason = str(health.get("state")), str(health.get("reason", ""))
            settled = time.monotonic() - sent_s >= settle_s
            if settled and (done(state, reason) or time.monotonic() > deadline):
                return success(state), f"{state}: {reason}"
            time.sleep(SERVICE_POLL_S)

    # -- telemetry (the events thread) ---------------------------------------------------------

    def publish_events(self, events: Sequence[Mapping[str, Any]]) -> None:
        """Publish what one poll of the telemetry connection brought."""
        clock = StampMap.read(lambda: int(self.get_clock().now().nanoseconds))
        for event in events:
            data = event.get("data")
            if not isinstance(data, Mapping):
                continue
            topic = event.get("topic")
            if topic == "odometry":
                self._publish_odometry(clock, data)
            elif topic == "health":
                self._publish_health(clock, data)

    def _publish_odometry(self, clock: StampMap, data: Mapping[str, Any]) -> None:
        stamp = data.get("stamp_s")
        if not data.get("initialized") or not isinstance(stamp, int | float):
            return
        odom = m.odometry_message(
            data,
            clock.to_ns(stamp),
            frame_id=self.params.odom_frame_id,
            child_frame_id=self.params.base_frame_id,
        )
        if odom is None:
            return
        self.odom_pub.publish(to_ros(Odometry, odom))
        if self.tf_pub is not None and TFMessage is not None:
            self.tf_pub.publish(to_ros(TFMessage, m.transform_message(odom)))

    def _publish_health(self, clock: StampMap, health: Mapping[str, Any]) -> None:
        sample = self._wheels.update(health)
        if sample is not None:
            stamp_ns = clock.to_ns(sample.stamp_s)
            joints = m.joint_state_message(
                stamp_ns, self.params.joint_names, sample.positions_rad, sample.velocities_radps
            )
            self.joint_pub.publish(to_ros(JointState, joints))
        stamp = health.get("stamp_s")
        if not isinstance(stamp, int | float) or stamp < self._next_diagnostics_s:
            return
        self._next_diagnostics_s = stamp + self.params.diagnostic_period
        statuses = m.drive_statuses(health, self.robot_name, self._limits)
        statuses.append(self._bridge_status())
        array = m.diagnostic_array_message(clock.to_ns(stamp), statuses)
        self.diag_pub.publish(to_ros(DiagnosticArray, array))

    def _bridge_status(self) -> dict[str, Any]:
        values: dict[str, Any] = {
            **self.gate.counters.as_dict(),
            "events_dropped": self.events_dropped,
            "publish_rate_hz": self.params.publish_rate,
            "tf": "published" if self.tf_pub is not None else "off",
            "poses_accepted": self.poses_accepted,
            **{f"poses_refused_{k}": v for k, v in sorted(self.pose_refusals.items())},
        }
        level = m.Level.WARN if self.events_dropped else m.Level.OK
        message = "connected" if not self.events_dropped else "telemetry events dropped"
        return m.diagnostic_status(
            level, f"{m.DIAGNOSTIC_PREFIX}: ros2 bridge", message, self.robot_name, values
        )


def _trigger(handler: Callable[[], tuple[bool, str]]) -> Callable[[Any, Any], Any]:
    """A std_srvs/Trigger callback around ``handler``; a client error is the response's
    message, never an exception in the executor."""

    def callback(request: Any, response: Any) -> Any:
        del request
        try:
            response.success, response.message = handler()
        except DriveClientError as exc:
            response.success, response.message = False, f"{exc.code}: {exc.message}"
        return response

    return callback


class Ros2Bridge:
    """``mecanum-drive ros2`` (see the module docstring)."""

    def __init__(self, settings: BridgeSettings) -> None:
        self.settings = settings
        self._exit = ExitRequest(STOP_SIGNALS)
        self._context: Any = None
        self._commands: DriveClient | None = None
        self._telemetry: DriveClient | None = None
        self.node: DriveNode | None = None
        self._executor: MultiThreadedExecutor | None = None
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._fault: BaseException | None = None

    def run(self) -> int:
        """Start, serve until a signal, shut down; return 0.

        :raises DriveClientError: the daemon cannot be reached at start (exit 1).
        :raises DriveError: the daemon went away, or a thread of the node died (exit 1).
        """
        with self._exit.capture():
            try:
                self.startup()
                if not self._exit.is_set():
                    self.main_loop()
                received = self._exit.received
                if received:
                    log.info(
                        "signal %s received: shutting down",
                        ", ".join(signal_name(s) for s in received),
                    )
            finally:
                self.shutdown()
        return 0

    def startup(self) -> None:
        """Connect to the daemon, start rclpy, the node, its executor and the events thread."""
        settings = self.settings
        self._commands = DriveClient(settings.socket_path, timeout_s=2.0, name="ros2-commands")
        info = self._commands.hello()
        self._telemetry = DriveClient(settings.socket_path, timeout_s=2.0, name="ros2-telemetry")
        self._telemetry.hello()
        self._context = rclpy.Context()
        args = (
            ["mecanum-drive-ros2", "--ros-args", *settings.ros_args] if settings.ros_args else None
        )
        rclpy.init(args=args, context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        node = DriveNode(settings, self._commands, info, context=self._context)
        self.node = node
        rate_hz = node.params.publish_rate
        max_hz = float(info.get("max_rate_hz", rate_hz))
        if rate_hz > max_hz:
            log.warning(
                "publish_rate %g Hz is above the daemon's daemon.telemetry_hz (%g Hz): "
                "publishing at %g Hz",
                rate_hz,
                max_hz,
                max_hz,
            )
            rate_hz = max_hz
        self._telemetry.subscribe(rate_hz, ["odometry", "health"])
        executor = MultiThreadedExecutor(num_threads=2, context=self._context)
        executor.add_node(node)
        self._executor = executor
        self._threads = [
            threading.Thread(target=executor.spin, name="ros2-executor", daemon=True),
            threading.Thread(target=self._events, name="ros2-events", daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        p = node.params
        log.info(
            startup_message(
                "ros2",
                node.robot_name,
                [
                    f"socket {settings.socket_path}",
                    f"node {node.get_fully_qualified_name()}",
                    f"ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}",
                    f"cmd_vel {'TwistStamped' if p.use_stamped_vel else 'Twist'}",
                    f"odom and joint_states at {rate_hz:g} Hz",
                    f"/tf {'on' if node.tf_pub is not None else 'off'}",
                ],
            )
        )

    def _events(self) -> None:
        assert self._telemetry is not None
        assert self.node is not None
        telemetry, node = self._telemetry, self.node
        try:
            while not self._stop.is_set():
                events = telemetry.poll(SUPERVISE_PERIOD_S)
                node.events_dropped = telemetry.events_dropped
                if events:
                    node.publish_events(events)
        except BaseException as exc:  # the daemon went away, or a bug: the main thread reports
            if not self._stop.is_set():
                self._fault = exc
                self._exit.set()

    def main_loop(self) -> None:
        """Wait for a signal; a dead thread or a lost daemon is a runtime fault.

        :raises DriveError: see :meth:`run`.
        """
        while not self._exit.wait(SUPERVISE_PERIOD_S):
            dead = [t.name for t in self._threads if not t.is_alive()]
            if dead:
                raise DriveError(f"the node's thread {', '.join(dead)} stopped")
        if self._fault is not None:
            raise DriveError(f"lost the daemon: {self._fault}") from self._fault

    def shutdown(self) -> None:
        """Zero (and, with ``disarm_on_exit``, disarm), then stop the node.  Never raises."""
        self._stop.set()
        commands, node = self._commands, self.node
        if commands is not None and self._fault is None:
            with contextlib.suppress(DriveClientError):
                commands.set_twist(0.0, 0.0, 0.0)
                if node is not None and node.params.disarm_on_exit:
                    commands.disarm()
        if self._executor is not None:
            self._executor.shutdown(timeout_sec=2.0)
        for thread in self._threads:
            thread.join(timeout=2.0)
        if node is not None:
            node.destroy_node()
        if self._context is not None:
            with contextlib.suppress(Exception):
                rclpy.shutdown(context=self._context)
        for client in (self._telemetry, self._commands):
            if client is not None:
                client.close()
        self._exit.close()
        log.info("ros2 node stopped")
