"""The daemon's lifecycle, uvicorn-style: :meth:`Daemon.startup`, :meth:`Daemon.main_loop`,
:meth:`Daemon.shutdown`, and signal handling that sets a flag and restores the old handlers.

Start-up order (each step needs the one before; each is undone in reverse by ``shutdown``):

1. the socket is bound (a bad ``daemon:`` section fails here, before the bus is touched);
2. with ``simulate``, the simulated firmware on python-can's ``virtual`` bus (a channel name
   unique to this process), in this process, and its control socket with ``--sim-control``
   (``mecanum-drive sim-inject``);
3. the recorders: the traffic recorder (``--record FILE.log|.asc|.blf``), or the telemetry
   recorder (:mod:`mecanum_drive.telemetry.recorder`) for ``--record FILE.mcap`` and the
   Foxglove live view (``--foxglove``), one recorder for both;
4. the bus (kernel id filters) and the drive wired on it
   (:func:`~mecanum_drive.runtime.drive.build_drive`: the hardware port
   :class:`~mecanum_drive.bus.can_port.CanDriveHardware`, the odometry
   :class:`~mecanum_drive.odometry.feed.OdometryFeed` as the control loop's cycle observer);
5. the control loop, until it runs cycles;
6. the socket server's thread; then ``READY=1`` to systemd.

The main thread then supervises: it pets the systemd watchdog at half ``WATCHDOG_USEC`` only
while control cycles advance, sends ``STATUS=`` periodically, and turns a dead server or
simulator thread, or a control loop that stopped cycling, into a runtime fault.  A stop of the
whole process (SIGSTOP, a machine that did not run it) is not the loop's fault: the main thread
did not run either, and the loop reports it itself (``host: stalled``, a FAULT).  On SocketCAN,
an interface whose ``restart-ms`` is 0 is warned about at start (log and health).  SIGTERM, SIGINT
and SIGHUP (:mod:`mecanum_drive.runtime.signals`) end the main loop; shutdown always runs:
``STOPPING=1``, the server closes, the loop's safe shutdown (zero commands, DISARM, bus
closed), the recorders flush (the shutdown's frames included), the simulator stops.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mecanum_drive import __version__
from mecanum_drive.api.protocol import Command, Topic
from mecanum_drive.command.drive_state import Request
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Pose2D, Twist, wrap_angle
from mecanum_drive.daemon.notify import SystemdNotifier, watchdog_interval_s
from mecanum_drive.daemon.server import DriveServer, bind_socket
from mecanum_drive.errors import DriveError
from mecanum_drive.ipc.packet_server import BoundSocket
from mecanum_drive.odometry.estimator import PoseOutcome
from mecanum_drive.odometry.feed import OdometryFeed, odometry_to_dict
from mecanum_drive.plain_data import to_plain
from mecanum_drive.runtime.log_format import startup_message
from mecanum_drive.runtime.signals import STOP_SIGNALS, ExitRequest, signal_name

if TYPE_CHECKING:
    import can

    from mecanum_drive.bus.can_port import CanDriveHardware
    from mecanum_drive.bus.recording import TrafficRecorder
    from mecanum_drive.runtime.drive import Drive
    from mecanum_drive.runtime.loop import DriveLoop
    from mecanum_drive.sim.control import SimControlServer
    from mecanum_drive.sim.runner import SimRunner
    from mecanum_drive.telemetry.foxglove_sink import ListenAddress
    from mecanum_drive.telemetry.recorder import TelemetryRecorder

log = logging.getLogger(__name__)

#: The GIL switch interval while the daemon runs, s: a busy thread (the socket server under a
#: flood, a JSON encode) hands the GIL to the control thread within this (Python's default, 5
#: ms, is half a control period at 100 Hz).
SWITCH_INTERVAL_S = 0.0005
#: A health snapshot is reused for this long, s: it costs about 0.5 ms of CPU (and the GIL),
#: so a client asking for it thousands of times a second must not recompute it each time.
HEALTH_CACHE_S = 0.02
#: The control loop must have run a cycle within this after start, s.
LOOP_START_TIMEOUT_S = 5.0
#: A loop whose cycle counter has not moved for this long is a runtime fault, s.
LOOP_STALL_S = 2.0
#: Longest sleep of the supervising main loop, s.
SUPERVISE_PERIOD_S = 0.1
#: SIGHUP too: the terminal that ran ``run`` closed; its default action would skip the shutdown.
HANDLED_SIGNALS = STOP_SIGNALS


@dataclass(frozen=True, slots=True)
class DaemonSettings:
    """Everything the daemon is started with.

    :param cfg: the validated configuration (command-line overrides applied).
    :param simulate: run the simulated firmware in this process.
    :param record: write every CAN frame to this file (``.log``, ``.asc``, ``.blf``), or, to an
        ``.mcap`` file, the frames and the drive's data as ROS 2 messages.
    :param socket_path: overrides ``daemon.socket_path``.
    :param simulate_on_configured_bus: simulate on ``cfg.can`` (e.g. vcan0) instead of a
        ``virtual`` channel of this process.
    :param foxglove: serve the Foxglove live view there.
    :param sim_control: serve the simulator's control socket there (with ``simulate``).
    """

    cfg: RobotConfig
    simulate: bool = False
    record: Path | None = None
    socket_path: str | None = None
    simulate_on_configured_bus: bool = False
    foxglove: ListenAddress | None = None
    sim_control: str | None = None


def simulation_channel() -> str:
    """A python-can ``virtual`` channel name unique to this process."""
    return f"mecanum-sim-{os.getpid()}-{uuid.uuid4().hex[:8]}"


class DaemonBackend:
    """What the socket server may do to the drive (:class:`~mecanum_drive.daemon.server.
    DriveBackend`), over the running loop, odometry and simulator."""

    def __init__(
        self,
        cfg: RobotConfig,
        loop: DriveLoop,
        odometry: OdometryFeed,
        sim: SimRunner | None,
    ) -> None:
        self._cfg = cfg
        self._loop = loop
        self._odometry = odometry
        self._sim = sim
        topics = {Topic.HEALTH, Topic.ODOMETRY}
        if sim is not None:
            topics.add(Topic.TRUTH)
        self._topics = frozenset(topics)
        self._health_cache: tuple[float, dict[str, Any]] | None = None

    def info(self) -> dict[str, Any]:
        return {
            "server": f"mecanum-drive {__version__}",
            "robot_name": self._cfg.robot_name,
            "simulate": self._sim is not None,
            "loop_hz": self._cfg.control.loop_hz,
            "cmd_timeout_s": self._cfg.control.cmd_timeout_s,
            "frame_id": self._cfg.odometry.frame_id,
            "child_frame_id": self._cfg.odometry.child_frame_id,
        }

    def set_twist(self, vx: float, vy: float, wz: float) -> dict[str, Any]:
        used = self._loop.set_twist(Twist(vx, vy, wz))
        return {
            "vx": used.vx,
            "vy": used.vy,
            "wz": used.wz,
            "clamped": (used.vx, used.vy, used.wz) != (vx, vy, wz),
        }

    def command(self, command: Command) -> dict[str, Any]:
        self._loop.request(Request(command.value))
        return {"queued": command.value, "state": self._loop.state.value}

    def reset_odometry(self, x: float, y: float, theta: float) -> dict[str, Any]:
        pose = Pose2D(x, y, wrap_angle(theta))
        self._odometry.request_reset(pose)
        return {"pose": {"x": pose.x, "y": pose.y, "theta": pose.theta}}

    def add_pose(
        self,
        age_s: float | None,
        stamp_s: float | None,
        pose: tuple[float, float, float],
        covariance: tuple[tuple[float, float, float], ...],
    ) -> dict[str, Any]:
        # The loop's clock is time.monotonic(): an age is taken back from the moment the request
        # was read (docs/api.md, "add_pose").
        stamp = stamp_s if stamp_s is not None else time.monotonic() - (age_s or 0.0)
        x, y, theta = pose
        outcome = self._odometry.add_pose(stamp, Pose2D(x, y, wrap_angle(theta)), covariance)
        return {
            "accepted": outcome is PoseOutcome.ACCEPTED,
            "reason": outcome.value,
            "stamp_s": stamp,
        }

    def topics(self) -> frozenset[Topic]:
        return self._topics

    def topic(self, topic: Topic) -> dict[str, Any]:
        if topic is Topic.ODOMETRY:
            return odometry_to_dict(self._odometry.snapshot())
        if topic is Topic.TRUTH:
            return self._truth(full=True)
        now = time.monotonic()
        cached = self._health_cache
        if cached is not None and now - cached[0] < HEALTH_CACHE_S:
            return dict(cached[1])
        data = self._loop.health().to_dict()
        data["simulate"] = self._sim is not None
        if self._sim is not None:
            data["truth"] = self._truth(full=False)
            data["sim"] = to_plain(self._sim.stats)
        self._health_cache = (now, data)
        return dict(data)

    def _truth(self, *, full: bool) -> dict[str, Any]:
        if self._sim is None:  # not offered: the server refuses the topic before this
            return {}
        sample = self._sim.truth()
        data: dict[str, Any] = {
            "stamp_s": sample.time_s,
            "pose": sample.pose,
            "twist": sample.twist,
            "distance_m": sample.distance_m,
        }
        if full:
            data["wheels"] = {w.wheel: w.as_dict() for w in sample.wheels}
        plain: dict[str, Any] = to_plain(data)
        return plain


class Daemon:
    """``mecanum-drive run`` (see the module docstring).

    :param notifier: systemd notifications (default: from ``$NOTIFY_SOCKET``).
    """

    def __init__(
        self, settings: DaemonSettings, *, notifier: SystemdNotifier | None = None
    ) -> None:
        cfg = settings.cfg
        self.simulate = settings.simulate
        if settings.simulate and not settings.simulate_on_configured_bus:
            # The embedded default: no hardware, python-can's in-process bus.
            cfg = cfg.replace(
                can=dataclasses.replace(cfg.can, interface="virtual", channel=simulation_channel())
            )
        self.cfg = cfg
        self.settings = settings
        self.notifier = notifier if notifier is not None else SystemdNotifier()
        # A plain flag and a self-pipe, never a lock (see runtime/signals.py).
        self._exit = ExitRequest(HANDLED_SIGNALS)
        self.sim: SimRunner | None = None
        self.sim_control: SimControlServer | None = None
        self.recorder: TrafficRecorder | None = None
        self.telemetry: TelemetryRecorder | None = None
        self.drive: Drive[CanDriveHardware] | None = None
        self.hardware: CanDriveHardware | None = None
        self.odometry: OdometryFeed | None = None
        self.loop: DriveLoop | None = None
        self.server: DriveServer | None = None
        self._bound: BoundSocket | None = None
        self._switch_interval: float | None = None

    # -- uvicorn-style lifecycle -----------------------------------------------------------------

    def run(self) -> int:
        """Start, serve until a signal, shut down safely; return the exit status (0).

        :raises ConfigError: a bad configuration found at start (exit 78).
        :raises DriveError: a runtime fault (exit 1), after the safe shutdown.
        """
        with self.capture_signals():
            try:
                self.startup()
                if not self.should_exit:
                    self.main_loop()
                # Here, not at the end of main_loop: a signal during start-up skips the loop.
                self._log_exit_request()
            finally:
                self.shutdown()
        return 0

    @property
    def should_exit(self) -> bool:
        """True once a signal (or :meth:`request_exit`) asked the daemon to stop."""
        return self._exit.is_set()

    @property
    def signals_received(self) -> list[int]:
        """The signals received so far, in order."""
        return self._exit.received

    def _wait_for_exit(self, timeout_s: float) -> bool:
        """Sleep up to ``timeout_s``, woken early by :meth:`request_exit`; True: exit now."""
        return self._exit.wait(timeout_s)

    def request_exit(self) -> None:
        """Ask the main loop to stop (async-signal-safe: no lock, one ``write``; any thread)."""
        self._exit.set()

    def capture_signals(self) -> contextlib.AbstractContextManager[ExitRequest]:
        """SIGINT/SIGTERM/SIGHUP set :attr:`should_exit` inside the ``with`` block (main thread
        only); the previous handlers come back afterwards."""
        return self._exit.capture()

    def _log_exit_request(self) -> None:
        received = self.signals_received
        log.info(
            "%s: shutting down",
            f"signal {', '.join(signal_name(s) for s in received)} received"
            if received
            else "exit requested",
        )

    def startup(self) -> None:
        """Bring everything up, in the order of the module docstring."""
        from mecanum_drive.bus.can_port import open_drive_bus, restart_ms_warning
        from mecanum_drive.runtime.drive import build_drive

        cfg = self.cfg
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        # The startup line: what runs and where, at the default level (info).
        log.info(
            startup_message(
                "run",
                cfg.robot_name,
                [
                    f"bus {cfg.can.interface}:{cfg.can.channel}",
                    f"socket {self.settings.socket_path or cfg.daemon.socket_path}",
                    "simulated firmware" if self.simulate else "hardware",
                ],
            )
        )
        # 1. The socket first: a bad daemon section must not touch the bus.  A --socket path
        # that cannot be used is a usage error, a configured one a configuration error.
        if self.settings.socket_path is not None:
            bound = bind_socket(self.settings.socket_path, cfg.daemon, option="--socket")
        else:
            bound = bind_socket(cfg.daemon.socket_path, cfg.daemon)
        self._bound = bound
        # 2. The simulated firmware.
        if self.simulate:
            self.sim = self._start_simulator()
        # 3. The recorders.
        self._start_recorders()
        telemetry = self.telemetry
        # 4. The bus and the drive on it: hardware port, odometry feed, control loop.
        drive = build_drive(
            cfg,
            open_drive_bus(cfg),
            on_frame=self._frame_hook(),
            observers=(telemetry.observe,) if telemetry is not None else (),
        )
        self.drive = drive
        self.hardware, self.odometry, self.loop = drive.hardware, drive.odometry, drive.loop
        if telemetry is not None:
            telemetry.attach(drive.odometry, drive.loop.health)
        restart = restart_ms_warning(cfg.can)
        if restart is not None:
            log.warning("%s", restart)
            drive.loop.add_warning(restart)
        # 5. The control loop runs.
        drive.start()
        self._wait_for_cycles()
        # 6. Clients.
        backend = DaemonBackend(cfg, self.loop, self.odometry, self.sim)
        self.server = DriveServer(
            backend, cfg.daemon, bound=bound, ownership_timeout_s=cfg.control.cmd_timeout_s
        )
        self._bound = None
        self.server.start()
        self.notifier.ready(self._status_text())
        log.info(
            "ready: socket %s, control loop at %g Hz%s",
            self.server.path,
            cfg.control.loop_hz,
            ", systemd notified" if self.notifier.enabled else "",
        )

    def _start_simulator(self) -> SimRunner:
        from mecanum_drive.sim.robot import SimulatedRobot
        from mecanum_drive.sim.runner import SimRunner

        can_cfg = self.cfg.can
        kwargs: dict[str, Any] = {}
        if can_cfg.interface not in ("socketcan", "virtual"):
            kwargs["bitrate"] = can_cfg.bitrate
        runner = SimRunner.open(
            SimulatedRobot(self.cfg), interface=can_cfg.interface, channel=can_cfg.channel, **kwargs
        )
        runner.start()
        log.info("simulated firmware on %s:%s", can_cfg.interface, can_cfg.channel)
        if self.settings.sim_control is not None:
            from mecanum_drive.sim.control import SimControlServer

            try:
                self.sim_control = SimControlServer(self.settings.sim_control, runner)
            except BaseException:
                runner.stop()
                raise
            self.sim_control.start()
            log.info(
                "simulator control socket %s (mecanum-drive sim-inject)", self.sim_control.path
            )
        return runner

    def _start_recorders(self) -> None:
        """The traffic recorder for a python-can log, the telemetry recorder for an MCAP file
        and for the Foxglove live view."""
        from mecanum_drive.bus.recording import MCAP_SUFFIX

        cfg, record, foxglove = self.cfg, self.settings.record, self.settings.foxglove
        mcap = record is not None and record.suffix.lower() == MCAP_SUFFIX
        if record is not None and not mcap:
            from mecanum_drive.bus.recording import TrafficRecorder

            self.recorder = TrafficRecorder(record, channel=cfg.can.channel)
            log.info("recording CAN traffic to %s", record)
        if not mcap and foxglove is None:
            return
        from mecanum_drive.telemetry.messages import CHANNELS, GROUND_TRUTH
        from mecanum_drive.telemetry.recorder import Sink, TelemetryRecorder

        channels = [c for c in CHANNELS if self.sim is not None or c is not GROUND_TRUTH]
        sinks: list[Sink] = []
        try:
            if mcap:
                from mecanum_drive.telemetry.mcap_sink import McapSink

                assert record is not None
                sinks.append(McapSink(record, channels))
                log.info("recording ROS 2 messages to %s", record)
            if foxglove is not None:
                from mecanum_drive.telemetry.foxglove_sink import FoxgloveSink

                server = FoxgloveSink(foxglove, channels, cfg.robot_name)
                sinks.append(server)
                log.info("Foxglove live view on ws://%s", server.address)
            self.telemetry = TelemetryRecorder(
                cfg,
                sinks,
                truth=self.sim.truth if self.sim is not None else None,
                channel_name=cfg.can.channel,
            )
        except BaseException:
            for sink in sinks:
                sink.close()
            raise

    def _frame_hook(self) -> Callable[[can.Message], None] | None:
        """What the hardware port calls with every frame: the recorders there are."""
        hooks = [h for h in (self.recorder, self.telemetry) if h is not None]
        if len(hooks) < 2:
            return hooks[0] if hooks else None

        def both(msg: can.Message) -> None:
            for hook in hooks:
                hook(msg)

        return both

    def _wait_for_cycles(self) -> None:
        assert self.loop is not None
        deadline = time.monotonic() + LOOP_START_TIMEOUT_S
        while self.loop.cycles == 0:
            if time.monotonic() > deadline:
                raise DriveError(f"the control loop ran no cycle within {LOOP_START_TIMEOUT_S:g} s")
            time.sleep(0.005)

    def main_loop(self) -> None:
        """Supervise until :attr:`should_exit` (see the module docstring).

        :raises DriveError: a thread died or the control loop stalled.
        """
        assert self.loop is not None
        assert self.server is not None
        loop, server, notifier = self.loop, self.server, self.notifier
        watchdog_s = watchdog_interval_s()
        pet_every_s = watchdog_s / 2.0 if watchdog_s else None
        status_every_s = self.cfg.daemon.notify_status_period_s
        if watchdog_s:
            log.info(
                "systemd watchdog %.3g s: petting every %.3g s while cycles advance",
                watchdog_s,
                pet_every_s,
            )
        now = time.monotonic()
        next_pet = now
        next_status = now + status_every_s
        last_cycles = loop.cycles
        last_progress = now
        pet_cycles = -1
        waits = [SUPERVISE_PERIOD_S, status_every_s] + ([pet_every_s] if pet_every_s else [])
        period = min(waits)
        woke = now
        while not self._wait_for_exit(period):
            now = time.monotonic()
            if now - woke > LOOP_STALL_S / 2.0:
                # This thread did not run either: the whole process was stopped, and the loop
                # (which says so itself) gets its time to run a cycle again.
                log.warning(
                    "the daemon did not run for %.1f s (stopped, or the machine did not run it)",
                    now - woke,
                )
                last_progress = now
            woke = now
            if self.sim is not None:
                self.sim.check()
            if not server.alive:
                raise DriveError(f"the socket server thread died: {server.error!r}")
            # The count alone: a whole health snapshot 10 times a second cost the daemon
            # about 1 % of a core on a host doing nothing else (a tenth of its idle load).
            cycles = loop.cycles
            if cycles != last_cycles:
                last_cycles, last_progress = cycles, now
            elif now - last_progress > LOOP_STALL_S:
                raise DriveError(f"the control loop ran no cycle for {now - last_progress:.1f} s")
            if pet_every_s is not None and now >= next_pet:
                if cycles != pet_cycles:  # only a loop that runs keeps systemd's watchdog fed
                    notifier.watchdog()
                    pet_cycles = cycles
                next_pet = now + pet_every_s
            if now >= next_status:
                # (Only for a socket: the text needs a health snapshot, numpy percentiles.)
                if notifier.enabled:
                    notifier.status(self._status_text())
                next_status = now + status_every_s

    def shutdown(self) -> None:
        """Undo the start-up in reverse; safe after a partial start-up.  Never raises."""
        self.notifier.stopping("stopping: zero commands, then DISARM")
        steps: list[tuple[str, Any]] = [
            ("socket server", self.server.stop if self.server else None),
            ("socket", self._close_unserved_socket if self._bound else None),
            # The drive's safe stop: zero, DISARM, the port and bus closed (build_drive
            # closes them itself when it fails, so there is nothing half-built to close).
            ("control loop", self.drive.stop if self.drive else None),
            ("recorder", self.recorder.close if self.recorder else None),
            ("telemetry", self.telemetry.close if self.telemetry else None),
            ("simulator control", self.sim_control.stop if self.sim_control else None),
            ("simulator", self.sim.stop if self.sim else None),
        ]
        for name, step in steps:
            if step is None:
                continue
            try:
                step()
            except Exception:
                log.exception("shutdown: stopping the %s failed", name)
        self.notifier.close()
        self._exit.close()
        if self._switch_interval is not None:
            sys.setswitchinterval(self._switch_interval)
            self._switch_interval = None
        log.info("shutdown complete")

    def _close_unserved_socket(self) -> None:
        """Start-up failed between binding the socket and starting the server."""
        bound, self._bound = self._bound, None
        if bound is not None:
            bound.close()

    # -- status ------------------------------------------------------------------------------------

    def _status_text(self) -> str:
        if self.loop is None:
            return "starting"
        health = self.loop.health()
        clients = len(self.server.counters()["clients"]) if self.server else 0
        return (
            f"{health.state.value}: {health.reason}; {health.loop.cycles} cycles, "
            f"{health.loop.missed_cycles} missed; {clients} client{'s' if clients != 1 else ''}"
        )
