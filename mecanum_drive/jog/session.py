"""The drive as the jog tool sees it: a small Protocol, over the daemon or direct on the bus.

:class:`DaemonSession` (the default) talks to ``mecanum-drive run`` through its socket;
:class:`DirectSession` runs its own control loop and odometry on the bus, for bring-up without a
daemon.  Only one program may own the bus: ``--direct`` next to a running daemon would put two
hosts' commands on the same wheels, so the jog refuses it when a daemon answers
(:func:`daemon_answers`).

Threading: the jog calls :meth:`DriveSession.status` from its status thread only and every other
method from its sender thread only (or from the main thread after that thread has stopped), so
an implementation needs no lock of its own for that split.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from mecanum_drive.command.drive_state import Request
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Pose2D, Twist
from mecanum_drive.errors import DriveError

if TYPE_CHECKING:
    from mecanum_drive.bus.can_port import CanDriveHardware
    from mecanum_drive.runtime.drive import Drive
    from mecanum_drive.sim.runner import SimRunner


class SessionError(DriveError):
    """The drive could not be reached or refused a request."""


class DriveSession(Protocol):
    """What the jog needs from the drive."""

    @property
    def description(self) -> str:
        """Where the drive is, for the title line."""
        ...

    def set_twist(self, twist: Twist) -> None:
        """Hand over a setpoint (m/s, m/s, rad/s).  :raises SessionError:"""
        ...

    def arm(self) -> None:
        """Request ARM.  :raises SessionError:"""
        ...

    def disarm(self) -> None:
        """Request DISARM.  :raises SessionError:"""
        ...

    def estop(self) -> None:
        """Request the latched e-stop.  :raises SessionError:"""
        ...

    def clear_faults(self) -> None:
        """Request CLEAR_FAULTS (also clears a latched e-stop).  :raises SessionError:"""
        ...

    def reset_odometry(self) -> None:
        """Re-anchor the odometry pose at the origin.  :raises SessionError:"""
        ...

    def status(self) -> dict[str, Any]:
        """The latest health (``HealthSnapshot.to_dict()`` plus ``odometry``).

        :raises SessionError:
        """
        ...

    def close(self) -> None:
        """Release the drive (the jog has already sent zero)."""
        ...


# --------------------------------------------------------------------------------------------
# Direct: our own control loop on the bus
# --------------------------------------------------------------------------------------------


class DirectSession:
    """The jog's own control loop and odometry on the configured bus (``--direct``), wired as
    the daemon wires them (:func:`~mecanum_drive.runtime.drive.build_drive`); its status is the
    daemon's: ``HealthSnapshot.to_dict()`` plus ``odometry`` as the socket API publishes it
    (:func:`~mecanum_drive.odometry.feed.odometry_to_dict`).

    With ``simulate`` the bus is a private python-can ``virtual`` channel with the simulated
    firmware in this process (``--direct --simulate``: the jog without any hardware).

    :raises DriveError: the bus cannot be opened.
    """

    def __init__(self, cfg: RobotConfig, *, simulate: bool = False) -> None:
        import dataclasses
        import os

        from mecanum_drive.bus.can_port import open_drive_bus
        from mecanum_drive.runtime.drive import build_drive

        self._runner: SimRunner | None = None
        if simulate:
            from mecanum_drive.sim.robot import SimulatedRobot
            from mecanum_drive.sim.runner import SimRunner

            channel = f"mecanum-jog-{os.getpid()}"
            cfg = cfg.replace(
                can=dataclasses.replace(cfg.can, interface="virtual", channel=channel)
            )
            self._runner = SimRunner.open(SimulatedRobot(cfg), interface="virtual", channel=channel)
            self._runner.start()
        self._description = (
            f"direct, {'simulated firmware on ' if simulate else ''}"
            f"{cfg.can.interface}:{cfg.can.channel}"
        )
        try:
            self._drive: Drive[CanDriveHardware] = build_drive(
                cfg, open_drive_bus(cfg), realtime=False
            )
            self._drive.start()
        except BaseException:
            self._stop_runner()
            raise
        self._loop = self._drive.loop

    def _stop_runner(self) -> None:
        if self._runner is not None:
            self._runner.stop()
            self._runner = None

    @property
    def description(self) -> str:
        return self._description

    def set_twist(self, twist: Twist) -> None:
        from mecanum_drive.errors import SetpointError

        try:
            self._loop.set_twist(twist)
        except SetpointError as exc:
            raise SessionError(str(exc)) from exc

    def arm(self) -> None:
        self._loop.request(Request.ARM)

    def disarm(self) -> None:
        self._loop.request(Request.DISARM)

    def estop(self) -> None:
        self._loop.request(Request.ESTOP)

    def clear_faults(self) -> None:
        self._loop.request(Request.CLEAR_FAULTS)

    def reset_odometry(self) -> None:
        """Re-anchor the pose at the origin at the next control cycle (as the daemon does)."""
        self._drive.odometry.request_reset(Pose2D.origin())

    def status(self) -> dict[str, Any]:
        from mecanum_drive.odometry.feed import odometry_to_dict

        status = self._loop.health().to_dict()
        status["odometry"] = odometry_to_dict(self._drive.odometry.snapshot())
        return status

    def close(self) -> None:
        """The drive's safe stop (zero, DISARM, close the bus), then the simulator."""
        try:
            self._drive.stop()
        finally:
            self._stop_runner()


# --------------------------------------------------------------------------------------------
# The daemon, over its socket
# --------------------------------------------------------------------------------------------

#: How long the status thread waits for the next telemetry event before it reports none, s.
STATUS_WAIT_S = 1.0


class DaemonSession:
    """The daemon (``mecanum-drive run``) over its socket API (docs/api.md).

    Two connections: one for the twist and the commands (the sender thread), one subscribed to
    ``health`` and ``odometry`` at ``jog.status_hz`` (the status thread), so a burst of
    telemetry never delays a twist.  Light: the client imports neither numpy nor filterpy.

    :raises SessionError: the daemon does not answer on ``socket_path``.
    """

    def __init__(self, socket_path: Path, cfg: RobotConfig, *, timeout_s: float = 1.0) -> None:
        from mecanum_drive.api.client import DriveClient, DriveClientError

        self._error_type = DriveClientError
        self._cmd: DriveClient | None = None
        self._status: DriveClient | None = None
        try:
            self._cmd = DriveClient(socket_path, timeout_s, name="mecanum-jog")
            info = self._cmd.hello()
            self._status = DriveClient(socket_path, timeout_s, name="mecanum-jog status")
            self._status.hello()
            max_hz = info.get("max_rate_hz")
            rate = cfg.jog.status_hz
            if isinstance(max_hz, int | float) and not isinstance(max_hz, bool):
                rate = min(rate, float(max_hz))
            self._status.subscribe(rate, ("health", "odometry"))
        except DriveClientError as exc:
            self.close()
            raise SessionError(f"cannot use the daemon at {socket_path}: {exc}") from exc
        self._cmd_client = self._cmd
        self._status_client = self._status
        simulated = " (simulated firmware)" if info.get("simulate") else ""
        self._description = f"daemon {socket_path}{simulated}"

    @property
    def description(self) -> str:
        return self._description

    def _call(self, what: str, action: Callable[[], object]) -> None:
        try:
            action()
        except self._error_type as exc:
            raise SessionError(f"{what}: {exc}") from exc

    def set_twist(self, twist: Twist) -> None:
        client = self._cmd_client
        self._call("set_twist", lambda: client.set_twist(twist.vx, twist.vy, twist.wz))

    def arm(self) -> None:
        self._call("arm", self._cmd_client.arm)

    def disarm(self) -> None:
        self._call("disarm", self._cmd_client.disarm)

    def estop(self) -> None:
        self._call("estop", self._cmd_client.estop)

    def clear_faults(self) -> None:
        self._call("clear_faults", self._cmd_client.clear_faults)

    def reset_odometry(self) -> None:
        self._call("reset_odometry", self._cmd_client.reset_odometry)

    def status(self) -> dict[str, Any]:
        """The newest health event with the newest odometry under ``odometry``.

        :raises SessionError: no new health event within :data:`STATUS_WAIT_S`, or the link
            failed.
        """
        client = self._status_client
        try:
            events = client.poll(STATUS_WAIT_S)
        except self._error_type as exc:
            raise SessionError(str(exc)) from exc
        if not any(e.get("topic") == "health" for e in events):
            raise SessionError(f"no health event from the daemon within {STATUS_WAIT_S:g} s")
        health = client.latest["health"].get("data")
        status: dict[str, Any] = dict(health) if isinstance(health, dict) else {}
        odometry = client.latest.get("odometry", {}).get("data")
        if isinstance(odometry, dict):
            status["odometry"] = odometry
        return status

    def close(self) -> None:
        """Close both connections (the daemon zeroes a twist a closed client left)."""
        for client in (self._status, self._cmd):
            if client is not None:
                client.close()


# --------------------------------------------------------------------------------------------
# Who owns the bus
# --------------------------------------------------------------------------------------------


def default_socket_path(cfg: RobotConfig) -> Path:
    """The daemon's socket from the configuration (``daemon.socket_path``)."""
    return Path(cfg.daemon.socket_path)


def daemon_answers(socket_path: Path, *, timeout_s: float = 0.5) -> bool:
    """True when a daemon answers ``hello`` on ``socket_path`` (``--direct`` is refused then).

    A socket file that nobody serves (a daemon that crashed) does not count.
    """
    from mecanum_drive.api.client import DriveClient, DriveClientError

    if not socket_path.exists():
        return False
    try:
        with DriveClient(socket_path, timeout_s, name="mecanum-jog probe") as client:
            client.hello()
    except DriveClientError:
        return False
    return True
