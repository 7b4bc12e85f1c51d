"""The drive's wiring, once: a hardware port, the odometry feed, and the control loop with the
feed as its cycle observer.

The daemon (``mecanum-drive run``) and ``jog --direct`` wire the drive on a CAN bus with
:func:`build_drive`; the offline replay wires the same on a recording's port with
:func:`wire_drive`.  :meth:`Drive.stop` is the loop's safe stop: zero commands, DISARM, then
the port (and its bus) closed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Generic, TypeVar

import can

from mecanum_drive.bus.can_port import CanDriveHardware
from mecanum_drive.bus.port import DriveHardware
from mecanum_drive.config import RobotConfig
from mecanum_drive.odometry.estimator import Odometry
from mecanum_drive.odometry.feed import OdometryFeed
from mecanum_drive.runtime.loop import CycleObserver, DriveLoop

HardwareT = TypeVar("HardwareT", bound=DriveHardware)


class Drive(Generic[HardwareT]):
    """A wired drive: what its users need of it.

    :param hardware: the port the loop drives.
    :param odometry: the odometry feed (the loop's cycle observer).
    :param loop: the control loop.
    """

    def __init__(self, hardware: HardwareT, odometry: OdometryFeed, loop: DriveLoop) -> None:
        self.hardware = hardware
        self.odometry = odometry
        self.loop = loop

    def start(self) -> None:
        """Start the control loop's thread (returns once it runs)."""
        self.loop.start()

    def stop(self) -> None:
        """The loop's safe stop: zero commands, DISARM, then the port closed.  Idempotent."""
        self.loop.stop()


def wire_drive(
    cfg: RobotConfig,
    hardware: HardwareT,
    *,
    clock: Callable[[], float] = time.monotonic,
    realtime: bool = True,
    observers: tuple[CycleObserver, ...] = (),
) -> Drive[HardwareT]:
    """The odometry feed and the control loop on ``hardware``; not started.

    :param clock: the loop's clock, s (the replay's is the recording's).
    :param realtime: apply ``control.realtime_*`` to the loop thread when it starts.
    :param observers: more cycle observers, called after the odometry feed (the daemon's
        telemetry recorder: it reads the feed's estimate of the same cycle).
    :raises ConfigError: the odometry's configuration is inconsistent (``hardware`` is left to
        the caller).
    """
    odometry = OdometryFeed(Odometry.from_config(cfg))
    loop = DriveLoop(
        cfg, hardware, clock=clock, observers=(odometry, *observers), realtime=realtime
    )
    return Drive(hardware, odometry, loop)


def build_drive(
    cfg: RobotConfig,
    bus: can.BusABC,
    *,
    on_frame: Callable[[can.Message], None] | None = None,
    realtime: bool = True,
    observers: tuple[CycleObserver, ...] = (),
) -> Drive[CanDriveHardware]:
    """The drive on an open CAN bus (the daemon's and ``jog --direct``'s); not started.

    Takes the bus over: :meth:`Drive.stop` closes it, and so does a failure here.

    :param bus: an open bus (:func:`mecanum_drive.bus.can_port.open_drive_bus`).
    :param on_frame: called with every frame received and sent (the recorder).
    :param observers: more cycle observers (see :func:`wire_drive`).
    :raises ConfigError: the odometry's configuration is inconsistent.
    """
    try:
        hardware = CanDriveHardware(bus, cfg, on_frame=on_frame)
    except BaseException:
        bus.shutdown()
        raise
    try:
        return wire_drive(cfg, hardware, realtime=realtime, observers=observers)
    except BaseException:
        hardware.close()
        raise
