"""``mecanum-drive sim``: four simulated wheel boards on a CAN bus, with ground truth.

Runs until ``--duration`` has passed or SIGINT/SIGTERM/SIGHUP arrives, then stops the boards'
thread and closes the bus.  ``--truth-log FILE`` writes the ground truth as JSON lines
(docs/sim.md), one per ``1 / --truth-rate`` seconds; ``--scenario FILE`` injects the faults of a
scenario timeline; ``--control SOCKET`` takes faults while it runs
(:mod:`mecanum_drive.sim.control`, and ``mecanum-drive sim-inject``); ``--tick-hz`` sets the
boards' thread's tick (default 1 kHz).
Exit status: 0 after ``--duration``, SIGTERM or SIGHUP, 130 after SIGINT, 1 on a bus or runtime
fault, 78 on a configuration or scenario error, 2 on a bad argument.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import time
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from mecanum_drive.cli.common import (
    LONG_RUNNING_LOG_LEVEL,
    add_bus_options,
    add_config_option,
    finite_float,
    load_with_overrides,
    open_bus,
    positive_float,
)
from mecanum_drive.cli.shell import EXIT_INTERRUPTED, EXIT_OK
from mecanum_drive.config import MAX_SOCKET_PATH_BYTES
from mecanum_drive.errors import ConfigError, ConfigIssue

if TYPE_CHECKING:
    from mecanum_drive.runtime.signals import ExitRequest
    from mecanum_drive.sim.runner import SimRunner

log = logging.getLogger("mecanum_drive.sim")

#: Seconds between two progress lines on stderr (at log level info).
_PROGRESS_EVERY_S = 5.0


def _tick_hz(text: str) -> float:
    value = finite_float(text)
    if not 10.0 <= value <= 10000.0:
        raise argparse.ArgumentTypeError(f"expected a rate from 10 to 10000 Hz, got {text!r}")
    return value


def _socket_path(text: str) -> str:
    path = os.path.abspath(text)
    if len(os.fsencode(path)) > MAX_SOCKET_PATH_BYTES:
        raise argparse.ArgumentTypeError(
            f"{text!r}: {len(os.fsencode(path))} bytes as an absolute path, at most "
            f"{MAX_SOCKET_PATH_BYTES} (the AF_UNIX limit)"
        )
    return path


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "sim",
        help="run four simulated wheel boards on a CAN bus (virtual, vcan0, ...)",
        description="Run the simulated firmware of the four wheel boards on a CAN bus, "
        "as firmware_proto/README.md specifies it, with motor dynamics, ground truth and "
        "fault injection (docs/sim.md).",
    )
    add_config_option(parser)
    add_bus_options(parser)
    parser.add_argument(
        "--truth-log",
        type=Path,
        metavar="FILE",
        help="write the ground truth as JSON lines to FILE",
    )
    parser.add_argument(
        "--truth-rate",
        type=positive_float,
        default=100.0,
        metavar="HZ",
        help="ground-truth lines per second (default: 100)",
    )
    parser.add_argument(
        "--scenario", type=Path, metavar="FILE", help="fault timeline to inject (YAML)"
    )
    parser.add_argument(
        "--control",
        type=_socket_path,
        metavar="SOCKET",
        help="serve the control socket at SOCKET: inject faults, read the truth while running "
        "(docs/sim.md, 'Control socket'; client: mecanum-drive sim-inject)",
    )
    parser.add_argument(
        "--tick-hz",
        type=_tick_hz,
        default=1000.0,
        metavar="HZ",
        help="rate of the boards' thread's fixed tick, 10-10000 (default: 1000); frames still "
        "leave at their own times; a slow machine (an emulated VM) keeps up better with less",
    )
    parser.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="stop after S seconds (default: run until SIGINT/SIGTERM/SIGHUP)",
    )
    parser.add_argument("--seed", type=int, help="random seed (overrides sim.seed)")
    parser.set_defaults(handler=_run, default_log_level=LONG_RUNNING_LOG_LEVEL)


def _open_log(path: Path | None) -> contextlib.AbstractContextManager[IO[str] | None]:
    if path is None:
        return contextlib.nullcontext()
    try:
        return path.open("w", encoding="utf-8")
    except OSError as exc:
        raise ConfigError(
            [ConfigIssue("--truth-log", f"cannot write {str(path)!r}: {exc.strerror or exc}")],
            "command line",
        ) from exc


def _run(args: argparse.Namespace) -> int:
    from mecanum_drive.runtime.log_format import startup_message
    from mecanum_drive.runtime.signals import ExitRequest
    from mecanum_drive.sim.control import SimControlServer
    from mecanum_drive.sim.robot import SimulatedRobot
    from mecanum_drive.sim.runner import SimRunner
    from mecanum_drive.sim.scenario import load_scenario

    cfg = load_with_overrides(args)
    scenario = load_scenario(args.scenario) if args.scenario is not None else None
    robot = SimulatedRobot(cfg, seed=args.seed)
    if scenario is not None:
        robot.load_scenario(scenario)
        log.info("scenario %r: %d events", scenario.name, len(scenario.events))
    with (
        _open_log(args.truth_log) as truth_file,
        ExitRequest().capture() as stop,
        SimRunner(robot, open_bus(cfg, args), owns_bus=True, tick_hz=args.tick_hz) as runner,
        (
            SimControlServer(args.control, runner)
            if args.control is not None
            else contextlib.nullcontext()
        ),
    ):
        where = [
            f"simulating {len(cfg.wheels.items())} boards on {cfg.can.interface}:"
            f"{cfg.can.channel} (feedback every {cfg.firmware.feedback_period_s:g} s, status "
            f"every {cfg.firmware.status_period_s:g} s, tick {args.tick_hz:g} Hz)"
        ]
        if args.control is not None:
            where.append(f"control socket {args.control} (mecanum-drive sim-inject)")
        log.info(startup_message("sim", cfg.robot_name, where))
        _supervise(runner, stop, truth_file, args.truth_rate, args.duration)
    stats = runner.stats
    log.info(
        "stopped: %d frames sent, %d received, %d send errors, %d overruns, %d faults injected",
        stats.frames_sent,
        stats.frames_received,
        stats.send_errors,
        stats.overruns,
        sum(1 for r in robot.fault_log if r.event == "start"),
    )
    runner.check()
    if stop.first_signal == signal.SIGINT:
        return EXIT_INTERRUPTED
    return EXIT_OK


def _supervise(
    runner: SimRunner,
    stop: ExitRequest,
    truth_file: IO[str] | None,
    truth_rate_hz: float,
    duration_s: float | None,
) -> None:
    """The main thread: truth log at its rate (absolute deadlines), progress, thread health."""
    period = 1.0 / truth_rate_hz
    start = time.monotonic()
    end = start + duration_s if duration_s is not None else float("inf")
    next_sample = start
    next_progress = start + _PROGRESS_EVERY_S
    while not stop.is_set():  # a signal arrived (or the duration passed, below)
        now = time.monotonic()
        if now >= end:
            break
        runner.check()
        if truth_file is not None and now >= next_sample:
            sample = runner.truth()
            record = sample.as_dict()
            record["elapsed_s"] = sample.time_s - start
            # One whole line per write, flushed: readers follow the file while it grows.
            truth_file.write(json.dumps(record, separators=(",", ":")) + "\n")
            truth_file.flush()
            next_sample += period
            if next_sample <= now:  # fell behind: skip samples, keep the phase
                next_sample += period * (int((now - next_sample) / period) + 1)
        if now >= next_progress:
            next_progress += _PROGRESS_EVERY_S
            stats = runner.stats
            pose = runner.truth().pose
            log.info(
                "t=%.1f s: %d frames sent, %d received, %d overruns; pose x=%.3f y=%.3f th=%.3f",
                now - start,
                stats.frames_sent,
                stats.frames_received,
                stats.overruns,
                pose.x,
                pose.y,
                pose.theta,
            )
        wake = min(next_sample if truth_file is not None else now + 0.1, end, next_progress)
        stop.wait(wake - time.monotonic())
