"""Runs a :class:`~mecanum_drive.sim.robot.SimulatedRobot` on a python-can bus in real time.

The thin shell around the pure robot: one thread owns it, receives with ``bus.recv(timeout)``
until the next deadline (each frame reaches the boards at its bus timestamp, see
:mod:`mecanum_drive.bus.timestamps`), steps the robot at ``time.monotonic()`` and sends what it
produced.
Deadlines are absolute: the thread ticks at ``tick_hz`` (1 kHz) on a fixed grid
(``next += period``, overruns counted, never drifting), and wakes earlier when a board has a
frame due sooner (so feedback leaves at its slot time and its configured jitter, not rounded to
the tick).  Other threads reach the robot through :meth:`SimRunner.locked`.

Works with any python-can interface: ``virtual`` in-process, ``socketcan`` on ``vcan0`` across
processes.  The runner never closes a bus it was given; :meth:`SimRunner.open` opens one that it
then owns and closes on :meth:`SimRunner.stop`.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import can

from mecanum_drive.bus.timestamps import bus_stamp_on_monotonic
from mecanum_drive.errors import DriveError
from mecanum_drive.sim.firmware import Frame
from mecanum_drive.sim.robot import SimulatedRobot, TruthSample

log = logging.getLogger(__name__)

#: Seconds between two log lines about the same kind of bus error.
_LOG_EVERY_S = 5.0
#: A thread this far behind its own deadline logs a warning (throttled), s.
_STALL_WARN_S = 0.1
#: Frames taken from the bus per iteration once the loop is past its deadline.
_MAX_LATE_READS = 32


@dataclass(frozen=True, slots=True)
class RunnerStats:
    """Counters of a running simulator.

    :param ticks: loop iterations.
    :param overruns: ticks of the fixed grid missed entirely (the loop was late by a period).
    :param max_lateness_s: worst wake-up lateness past a deadline, s.
    :param frames_received: frames taken from the bus.
    :param frames_sent: frames handed to the bus.
    :param send_errors: frames the bus refused (dropped, as a board does with a full mailbox).
    :param receive_errors: errors raised by ``bus.recv``.
    :param frames_timed_on_receipt: received frames without a plausible bus timestamp, given
        to the boards at the time the thread read them (the others: at their time on the bus).
    :param superseded_frames: stale frames dropped because the loop fell more than
        ``max_backlog_s`` behind.
    """

    ticks: int = 0
    overruns: int = 0
    max_lateness_s: float = 0.0
    frames_received: int = 0
    frames_sent: int = 0
    send_errors: int = 0
    receive_errors: int = 0
    frames_timed_on_receipt: int = 0
    superseded_frames: int = 0


class SimRunner:
    """Runs the simulated boards on ``bus`` in a thread: :meth:`start` / :meth:`stop`, or use it
    as a context manager.

    :param robot: the simulated robot (the runner's thread owns it while running).
    :param bus: an open python-can bus.
    :param tick_hz: rate of the fixed deadline grid, Hz.
    :param owns_bus: shut the bus down on :meth:`stop` (set by :meth:`open`).
    :param max_backlog_s: when the thread wakes later than this past a deadline, only the newest
        frame of each id is sent (the others are counted in ``superseded_frames``), s.
    """

    def __init__(
        self,
        robot: SimulatedRobot,
        bus: can.BusABC,
        *,
        tick_hz: float = 1000.0,
        owns_bus: bool = False,
        max_backlog_s: float = 0.02,
    ) -> None:
        if not tick_hz > 0.0:
            raise ValueError(f"tick_hz must be > 0, got {tick_hz!r}")
        self.robot = robot
        self.bus = bus
        self._period_s = 1.0 / tick_hz
        self._max_backlog_s = max_backlog_s
        self._owns_bus = owns_bus
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._stats = RunnerStats()
        self._last_log: dict[str, float] = {}
        self._closed = False

    @classmethod
    def open(
        cls,
        robot: SimulatedRobot,
        *,
        interface: str,
        channel: str,
        tick_hz: float = 1000.0,
        **bus_kwargs: Any,
    ) -> SimRunner:
        """A runner on a bus it opens itself (and closes on :meth:`stop`).

        :raises DriveError: the bus cannot be opened.
        """
        try:
            bus = can.Bus(interface=interface, channel=channel, **bus_kwargs)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise DriveError(f"cannot open CAN bus {interface}:{channel}: {exc}") from exc
        return cls(robot, bus, owns_bus=True, tick_hz=tick_hz)

    # ----------------------------------------------------------------------------------------
    # Lifecycle
    # ----------------------------------------------------------------------------------------

    def start(self) -> None:
        """Start the thread (the boards power up now, if the robot has not started yet)."""
        if self._thread is not None:
            raise RuntimeError("SimRunner already started")
        if self._closed:
            raise RuntimeError("SimRunner was stopped; create a new one")
        self._thread = threading.Thread(target=self._run, name="sim-runner", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread and close the bus if this runner opened it.  Idempotent.

        :raises DriveError: the thread did not stop within ``timeout_s``.
        """
        self._stop.set()
        thread, self._thread = self._thread, None
        try:
            if thread is not None:
                thread.join(timeout_s)
                if thread.is_alive():
                    raise DriveError(f"simulator thread did not stop within {timeout_s:g} s")
        finally:
            if self._owns_bus and not self._closed:
                self.bus.shutdown()
            self._closed = True

    def __enter__(self) -> SimRunner:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        """True while the thread runs."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def error(self) -> BaseException | None:
        """What killed the thread, if anything did."""
        return self._error

    def check(self) -> None:
        """Raise if the thread died (call it from a supervising loop).

        :raises DriveError: the simulator thread ended with an exception.
        """
        if self._error is not None:
            raise DriveError(f"simulator thread died: {self._error!r}") from self._error

    # ----------------------------------------------------------------------------------------
    # Access from other threads
    # ----------------------------------------------------------------------------------------

    @contextlib.contextmanager
    def locked(self) -> Iterator[SimulatedRobot]:
        """The robot, brought up to now and held still for the ``with`` block (the runner's
        thread waits): inject faults (they apply now), read boards.  Keep the block short."""
        with self._lock:
            if self.robot.started:
                self.robot.advance(time.monotonic())
            yield self.robot

    def truth(self) -> TruthSample:
        """The robot's ground truth now (``time_s`` is monotonic seconds, read now)."""
        with self._lock:
            if self.robot.started:
                self.robot.advance(time.monotonic())
            return self.robot.truth()

    @property
    def stats(self) -> RunnerStats:
        with self._lock:
            return RunnerStats(
                ticks=self._stats.ticks,
                overruns=self._stats.overruns,
                max_lateness_s=self._stats.max_lateness_s,
                frames_received=self._stats.frames_received,
                frames_sent=self._stats.frames_sent,
                send_errors=self._stats.send_errors,
                receive_errors=self._stats.receive_errors,
                frames_timed_on_receipt=self._stats.frames_timed_on_receipt,
                superseded_frames=self.robot.superseded_frames,
            )

    # ----------------------------------------------------------------------------------------
    # The thread
    # ----------------------------------------------------------------------------------------

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # the supervisor sees it through check()
            self._error = exc
            log.exception("simulator thread died")

    def _loop(self) -> None:
        period = self._period_s
        monotonic = time.monotonic
        robot = self.robot
        wall_clock = time.time
        ticks = overruns = received = sent = send_errors = receive_errors = timed_on_receipt = 0
        max_late = 0.0
        with self._lock:
            t0 = monotonic()
            if not robot.started:
                robot.start(t0)
            tick_index = 1
            next_tick = t0 + period
        while not self._stop.is_set():
            with self._lock:
                wake = min(next_tick, robot.next_event_s())
            # Receive until the deadline; every frame reaches the robot at its arrival time.  Past
            # the deadline (a loop that cannot keep up) still take what is waiting, a bounded
            # number of frames, so that commands are never starved by a late loop.  A frame that
            # brought the robot past a board's event (its feedback or status fell due meanwhile)
            # ends the wait: those frames leave now, not at the next wake-up, which a busy bus
            # could put off indefinitely.
            late_reads = 0
            # Up to when every frame on the bus has reached the robot (None: only up to the last
            # one received): the robot is stepped no further, so that a thread held up after
            # its receive wait never jumps the boards past commands still queued.
            drained_s: float | None = None
            while True:
                timeout = wake - monotonic()
                if timeout <= 0.0:
                    if late_reads >= _MAX_LATE_READS:
                        break
                    late_reads += 1
                    timeout = 0.0
                try:
                    msg = self.bus.recv(timeout)
                except can.CanError as exc:
                    receive_errors += 1
                    self._log_throttled("recv", "CAN receive error: %s", exc)
                    time.sleep(min(timeout, period))
                    continue
                if msg is None:
                    drained_s = monotonic()
                    break
                if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                    continue
                received += 1
                with self._lock:
                    # At its time on the bus, as a board's receive interrupt would see it, not
                    # when this thread got to it: a late thread must not make a board's command
                    # watchdog see a gap the bus never had.
                    now = monotonic()
                    on_bus = bus_stamp_on_monotonic(msg.timestamp, now, wall_clock())
                    if on_bus is None:
                        timed_on_receipt += 1
                        arrival = now
                    else:
                        arrival = max(on_bus, robot.now_s)
                    robot.receive(arrival, msg.arbitration_id, bytes(msg.data))
                    due_s = robot.next_event_s()
                    wake = min(wake, due_s)
                # Behind the bus (this frame waited longer than max_backlog_s), keep reading
                # up to the late-read limit: such a thread always finds an event due, and
                # stopping at each one took one frame per turn of this loop, which a loaded
                # machine's bus outran (in the HIL VM the socket overflowed and the boards lost
                # most commands).
                if due_s <= arrival and now - arrival <= self._max_backlog_s:
                    break
            with self._lock:  # (the clock is read under the lock: truth() advances the robot too)
                now = monotonic()
                late = now - wake
                max_late = max(max_late, late)
                step_to = robot.now_s if drained_s is None else max(drained_s, robot.now_s)
                frames: list[Frame] = []
                if robot.next_event_s() <= step_to:  # nothing due: the robot integrates lazily
                    # A short stall: send what fell due (a few frames back to back, counters
                    # without gaps); a long one (process stopped): the newest frame of each id.
                    frames = robot.step(step_to, coalesce=late > self._max_backlog_s)
            if late > _STALL_WARN_S:
                # A real board never stops for this long: say so, since the host will see
                # its frames go stale (and cannot tell a stalled simulator from a dead board).
                self._log_throttled(
                    "stall",
                    "simulator thread %.0f ms behind its schedule (the process or machine did "
                    "not run it, or it cannot keep up): frames due meanwhile leave late",
                    late * 1000.0,
                )
            for arbitration_id, data in frames:
                try:
                    self.bus.send(
                        can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
                    )
                    sent += 1
                except can.CanError as exc:
                    send_errors += 1
                    self._log_throttled("send", "CAN send failed, frame dropped: %s", exc)
            ticks += 1
            if now >= next_tick:
                tick_index += 1
                next_tick = t0 + tick_index * period
                if next_tick <= now:  # fell a whole period behind: skip, keep the phase
                    missed = int((now - next_tick) / period) + 1
                    overruns += missed
                    tick_index += missed
                    next_tick = t0 + tick_index * period
            with self._lock:
                self._stats = RunnerStats(
                    ticks=ticks,
                    overruns=overruns,
                    max_lateness_s=max_late,
                    frames_received=received,
                    frames_sent=sent,
                    send_errors=send_errors,
                    receive_errors=receive_errors,
                    frames_timed_on_receipt=timed_on_receipt,
                )

    def _log_throttled(self, key: str, fmt: str, *args: object) -> None:
        now = time.monotonic()
        if now - self._last_log.get(key, -_LOG_EVERY_S) >= _LOG_EVERY_S:
            self._last_log[key] = now
            log.warning(fmt, *args)
