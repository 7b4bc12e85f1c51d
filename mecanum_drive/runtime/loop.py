"""The fixed-rate control loop: the thin shell around :class:`DriveController` that owns the
clock, the thread and the hardware port.

* Absolute-deadline scheduling at ``control.loop_hz`` (``next += period``); the measured ``dt``
  is passed on; a cycle that starts more than one period late counts as missed, and the schedule
  re-aligns instead of bursting to catch up.  Lateness is recorded before the re-alignment.
* Each cycle drives the supervision (:mod:`mecanum_drive.command.supervision`: the frames the
  receive path handed over since the last cycle) and the host's checks
  (:mod:`mecanum_drive.command.host_monitor`: the cycle's own gap, the receive thread's
  heartbeat, the send failures, the bus-off state) before the controller decides.
* One thread owns the controller.  Other threads (the daemon's socket, the jog tool) hand over
  setpoints and requests through :meth:`DriveLoop.set_twist` and :meth:`DriveLoop.request`.
* Nothing inside the loop raises: an exception in a cycle is counted, logged (throttled), zero
  commands are sent and the drive goes to FAULT.
* :meth:`DriveLoop.stop` is the safe shutdown: zero commands for ``control.shutdown_zero_cycles``
  cycles, then DISARM, then the hardware is closed.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from types import TracebackType

from firmware_proto.messages import Message, WheelStatus
from mecanum_drive.bus.port import DriveHardware, LinkStats, RxSnapshot, board_views
from mecanum_drive.command import reasons
from mecanum_drive.command.controller import CycleResult, DriveController
from mecanum_drive.command.drive_state import DriveState, Request, StateOutput
from mecanum_drive.command.host_monitor import HostMonitor, HostSample
from mecanum_drive.command.reasons import Reason
from mecanum_drive.command.supervision import StreamKind, StreamState, Supervisor
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel, WheelSpeeds
from mecanum_drive.runtime.health import (
    BoardHealth,
    HealthSnapshot,
    LoopStats,
    SetpointStats,
    StreamHealth,
    TimingWindow,
)
from mecanum_drive.runtime.realtime import RealtimeReport, apply_realtime
from mecanum_drive.throttle import ThrottledLogger

log = logging.getLogger(__name__)

CycleObserver = Callable[[float, CycleResult, RxSnapshot], None]


class DriveLoop:
    """Runs :class:`DriveController` against :class:`DriveHardware` at a fixed rate.

    :param clock: monotonic seconds; :param sleep: seconds -> None.  Both injectable for tests.
    :param observers: called in the loop thread after each cycle (the odometry plugs in here);
        an exception in one is counted and logged, never propagated.
    """

    def __init__(
        self,
        cfg: RobotConfig,
        hardware: DriveHardware,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        observers: tuple[CycleObserver, ...] = (),
        realtime: bool = True,
    ) -> None:
        self._cfg = cfg
        self._hw = hardware
        self._clock = clock
        self._sleep = sleep
        self._observers = observers
        self._realtime = realtime
        self._ctl = DriveController(cfg)
        self._supervisor = Supervisor.from_config(cfg)
        self._host = HostMonitor.from_config(cfg)
        self._warnings: tuple[str, ...] = ()
        self._lock = threading.Lock()
        self._period_s = 1.0 / cfg.control.loop_hz
        self._lateness = TimingWindow()
        self._cpu = TimingWindow()
        self._cycles = 0
        self._missed = 0
        #: The deadline the running cycle was asked for (before a late cycle re-aligns the
        #: schedule), monotonic s: what its lateness is measured against (tools/bench_loop.py).
        self.cycle_deadline_s = math.nan
        self._cycle_errors = 0
        self._last: CycleResult | None = None
        self._last_now_s: float | None = None
        self._receiver_alive = True
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._stopped = False
        self._error_log = ThrottledLogger(log, interval_s=5.0)
        self._rt_report: RealtimeReport | None = None
        self._started_event = threading.Event()

    # -- thread-safe API -------------------------------------------------------------------------

    @property
    def config(self) -> RobotConfig:
        """The robot configuration."""
        return self._cfg

    @property
    def period_s(self) -> float:
        """The loop period."""
        return self._period_s

    def set_twist(self, twist: Twist) -> Twist:
        """Hand over a setpoint (any thread); return the twist used.

        :raises SetpointError: NaN/inf or beyond limits (reject policy); counted, never sent.
        """
        with self._lock:
            return self._ctl.set_twist(twist, self._clock())

    def request(self, req: Request) -> None:
        """Queue arm / disarm / clear_faults / estop for the next cycle (any thread)."""
        with self._lock:
            self._ctl.request(req)

    @property
    def state(self) -> DriveState:
        """The drive state."""
        return self._ctl.state

    @property
    def cause(self) -> Reason | None:
        """The FAULT's reason as a value (None unless in FAULT); its text is the health's
        ``reason``."""
        return self._ctl.cause

    def add_warning(self, text: str) -> None:
        """Show ``text`` in the health's ``link.warnings`` from now on (any thread; e.g. the
        interface's ``restart-ms`` is 0)."""
        with self._lock:
            if text not in self._warnings:
                self._warnings = (*self._warnings, text)

    @property
    def cycles(self) -> int:
        """Control cycles run so far (any thread): what a supervisor watching for a stalled
        loop needs, without building a :meth:`health` snapshot (about 1 ms of CPU)."""
        return self._cycles

    def health(self) -> HealthSnapshot:
        """The current health snapshot (any thread)."""
        now = self._clock()
        snap = self._hw.snapshot()
        with self._lock:
            # The supervision's verdicts of the last cycle (the loop thread owns the judging).
            views = board_views(snap, now, self._supervisor)
            last = self._last
            ctl = self._ctl
            setpoints = SetpointStats(
                rejected=ctl.rejected_setpoints,
                clamped=ctl.clamped_setpoints,
                timeouts=ctl.timeouts,
                last_rejection=ctl.last_rejection,
                age_s=ctl.setpoint_age_s(now),
            )
            state, reason = ctl.state, ctl.reason
            problems = [ctl.board_problem(view) for view in views]
            streams = {
                (kind, wheel): self._stream_health(kind, wheel)
                for kind in (StreamKind.FEEDBACK, StreamKind.STATUS)
                for wheel in WHEEL_ORDER
            }
            imu = self._supervisor.verdict(StreamKind.IMU, None)
            host = self._host.counters()
            warnings = list(self._warnings)
        late50, late99, late999 = self._lateness.percentiles_s(50, 99, 99.9)
        cpu50, cpu99 = self._cpu.percentiles_s(50, 99)
        boards = []
        for view, wheel, problem in zip(views, WHEEL_ORDER, problems, strict=True):
            st = snap.status.get(wheel)
            fb = snap.feedback.get(wheel)
            direction = self._cfg.wheels[wheel].direction
            boards.append(
                BoardHealth.from_view(
                    view,
                    self._cfg.wheels[wheel].node_id,
                    _rejected(st.status) if st is not None else None,
                    direction * fb.velocity_radps if fb is not None else None,
                    feedback=streams[(StreamKind.FEEDBACK, wheel)],
                    status=streams[(StreamKind.STATUS, wheel)],
                    problem=problem,
                )
            )
        if imu is not None and imu.state is StreamState.INVALID and imu.problem is not None:
            warnings.append(f"{imu.problem.text}: the odometry runs on the wheels alone")
        warnings.extend(_link_warnings(snap.stats))
        return HealthSnapshot(
            stamp_s=now,
            state=state,
            reason=reason,
            boards=tuple(boards),
            target=last.target if last else Twist.zero(),
            commanded=last.commanded if last else Twist.zero(),
            wheel_speeds=last.wheel_speeds if last else WheelSpeeds.zero(),
            link=dataclasses.replace(
                snap.stats,
                warnings=tuple(warnings),
                transmit_failures_in_window=host.transmit_failures_in_window,
            ),
            setpoints=setpoints,
            loop=LoopStats(
                loop_hz=self._cfg.control.loop_hz,
                cycles=self._cycles,
                missed_cycles=self._missed,
                cycle_errors=self._cycle_errors,
                lateness_p50_s=late50,
                lateness_p99_s=late99,
                lateness_p999_s=late999,
                lateness_max_s=self._lateness.max_s,
                cpu_p50_s=cpu50,
                cpu_p99_s=cpu99,
                stalls=host.stalls,
                max_gap_s=host.max_gap_s,
            ),
            receiver_alive=self._receiver_alive,
            realtime=tuple(self._rt_report.lines()) if self._rt_report else (),
        )

    def _stream_health(self, kind: StreamKind, wheel: Wheel) -> StreamHealth | None:
        verdict = self._supervisor.verdict(kind, wheel)
        if verdict is None:
            return None
        return StreamHealth.from_verdict(verdict, self._supervisor.rule((kind, wheel)))

    # -- one cycle -------------------------------------------------------------------------------

    def run_cycle(self, now_s: float) -> CycleResult | None:
        """Run one cycle at ``now_s`` (the loop thread calls this; tests may call it directly)."""
        dt = self._period_s if self._last_now_s is None else now_s - self._last_now_s
        self._last_now_s = now_s
        try:
            # Inside the guard: an exception from the port must fault the drive, not end the
            # loop thread (which left the health ACTIVE and the wheels to the boards' watchdog).
            snap = self._hw.snapshot()
            with self._lock:
                self._supervisor.observe(snap.arrivals)
                stats = snap.stats
                host_problems = self._host.check(
                    HostSample(
                        now_s,
                        dt,
                        snap.receiver_heartbeat_s,
                        stats.bus_off,
                        stats.bus_off_count,
                        stats.last_error,
                    )
                )
                alive = not any(p.rule == reasons.RECEIVE_PATH_DEAD for p in host_problems)
                self._receiver_alive = alive
                views = board_views(snap, now_s, self._supervisor)
                result = self._ctl.step(now_s, dt, views, alive, host_problems)
                self._last = result
        except Exception as exc:
            self._cycle_errors += 1
            self._error_log.exception("control cycle failed; commanding zero")
            with self._lock:
                self._ctl.fault(
                    Reason(
                        reasons.HOST,
                        reasons.CYCLE_FAILED,
                        "control cycle",
                        f"{type(exc).__name__}: {exc} (traceback in the log)",
                    ),
                    now_s,
                )
                zero = self._ctl.zero_commands()
            self._send(now_s, zero)
            return None
        self._send(now_s, result.messages)
        if result.state.entered:
            _log_transition(result.state)
        for observer in self._observers:
            try:
                observer(now_s, result, snap)
            except Exception:
                self._cycle_errors += 1
                self._error_log.exception("cycle observer %r failed", observer)
        return result

    def _send(self, now_s: float, messages: Sequence[Message]) -> None:
        """Send one cycle's frames; the failures go to the host's transmit check."""
        sent = self._hw.send(messages)
        with self._lock:
            self._host.record_send(now_s, len(messages) - sent)

    # -- thread ----------------------------------------------------------------------------------

    def start(self) -> None:
        """Start the loop thread (returns once it runs its first cycle)."""
        if self._thread is not None:
            raise RuntimeError("DriveLoop already started")
        self._running.set()
        self._thread = threading.Thread(target=self._main, name="mecanum-control", daemon=True)
        self._thread.start()
        self._started_event.wait(timeout=5.0)

    def _main(self) -> None:
        if self._realtime:
            self._rt_report = apply_realtime(self._cfg.control)
            for line in self._rt_report.lines():
                log.info("real-time set-up: %s", line)
        period = self._period_s
        deadline = self._clock()
        self._started_event.set()
        while self._running.is_set():
            now = self._clock()
            if now < deadline:
                self._sleep(deadline - now)
                now = self._clock()
            lateness = now - deadline
            self.cycle_deadline_s = deadline
            # Recorded before the re-alignment: a 1 s stall is 1 s late, not one period.
            self._lateness.add(lateness)
            if lateness > period:
                missed = int(lateness / period)
                self._missed += missed
                deadline += missed * period  # re-align; never burst to catch up
            cpu0 = time.thread_time()
            self.run_cycle(now)
            self._cpu.add(time.thread_time() - cpu0)
            self._cycles += 1
            deadline += period

    def stop(self) -> None:
        """Safe shutdown: zero for a few cycles, then DISARM, then close the hardware."""
        if self._stopped:
            return
        self._stopped = True
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            if self._thread.is_alive():
                log.error("control thread did not stop within 2 s; shutting down anyway")
        try:
            for _ in range(self._cfg.control.shutdown_zero_cycles):
                with self._lock:
                    zero = self._ctl.zero_commands()
                self._hw.send(zero)
                self._sleep(self._period_s)
            with self._lock:
                disarm = self._ctl.disarm_message()
            self._hw.send([disarm])
            log.info("shutdown: sent zero commands and DISARM")
        finally:
            self._hw.close()

    def __enter__(self) -> DriveLoop:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


def _link_warnings(stats: LinkStats) -> list[str]:
    """The controller's error state, when it is worse than error-active but not bus-off (that
    one is a FAULT)."""
    if stats.error_state in ("warning", "passive"):
        counters = ""
        if stats.tx_error_counter is not None:
            counters = f", tx/rx error counters {stats.tx_error_counter}/{stats.rx_error_counter}"
        return [
            f"bus: controller error-{stats.error_state} ({stats.last_error_frame}{counters}): "
            "frames still go out, the bus has errors"
        ]
    return []


def _rejected(status: WheelStatus) -> int | None:
    value = getattr(status, "rejected_frames", None)
    return int(value) if value is not None else None


def _log_transition(out: StateOutput) -> None:
    """One log line per drive state change, with its reason: the journal then says when and
    why the drive faulted, without a client watching the health.  Only on a change, so at most
    a few lines per fault, never one per cycle."""
    level = logging.WARNING if out.state in (DriveState.FAULT, DriveState.ESTOP) else logging.INFO
    log.log(level, "drive %s: %s", out.state.value, out.reason)
