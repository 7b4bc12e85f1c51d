"""Seeded frame fuzzing of the drive's receive path and control loop (a tool, not a test).

Hostile frames are fed to the drive while it runs against the simulated boards, a client keeps
arming it and sending twists, and :mod:`tools.fuzz_checks` checks every command it sends and,
at the end, its counters against what was injected.  The seed is printed; the same seed and
arguments give the same run in the ``direct`` harness, bit for bit.

Sources of hostile frames (``--source``):

* ``random``: any 11-bit id (half of them the protocol's), any length, random bytes; some
  resealed with a correct CRC to reach the range checks and the counters; a few extended,
  remote and SocketCAN error frames;
* ``mutate``: one mutation of one of the last 64 frames the simulated boards sent (a bit
  flipped, a byte changed, cut or extended, another id, a byte changed and the CRC resealed,
  the counter changed and resealed);
* ``replay``: a recorded session (``--log FILE``, any python-can log; default: a clean
  session recorded from the simulated boards first) played back at its own times as the only
  input, each frame mutated with probability ``--mutate-p`` (0: a plain replay; how a finding
  is reproduced from its log).

Harnesses (``--harness``):

* ``direct`` (fast, deterministic): no bus, no threads.  The simulated boards step in 1 ms
  steps; their frames and the hostile ones go straight into the one receive path
  (:class:`~mecanum_drive.bus.receiver.FrameReceiver`), the real control loop runs its cycles
  (``DriveLoop.run_cycle``, wired with the odometry as the daemon wires it) on the same explicit
  clock, and what it sends goes to the boards.  Not exercised: python-can, the reader thread,
  the kernel's id filters (every hostile frame reaches the receive path, more than a SocketCAN
  host would see).
* ``bus`` (real time, threads): python-can's ``virtual`` bus with the boards' thread, the CAN
  port's reader thread with its id filters (applied by python-can in software on this bus,
  as the kernel does on SocketCAN) and the control loop's thread; the hostile frames are sent
  on the bus, reach the boards too, and only those that pass the filters are counted; the
  client clears the boards' faults before every arm (a hostile EStop latches them).

The hostile frames come in bursts (``--burst-ms`` of them, then ``--quiet-ms`` without), so the
drive faults, is re-armed by the client, drives, and faults again: commands in every state are
checked.  Every violation's recent frames (received by the host) are written as a candump log
(``--found DIR``), replayable with ``--source replay --log FILE --mutate-p 0``.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import cantools

from firmware_proto import crc
from firmware_proto.codec import default_codec
from firmware_proto.messages import Message
from mecanum_drive.bus.can_port import CanDriveHardware
from mecanum_drive.bus.port import RxSnapshot
from mecanum_drive.bus.receiver import (
    CAN_ERR_RESTARTED,
    RECEIVED_MESSAGES,
    FrameKind,
    FrameReceiver,
    TxCounters,
)
from mecanum_drive.command.drive_state import DriveState, Request
from mecanum_drive.config import CanConfig, RobotConfig, load_config
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WHEEL_ORDER
from mecanum_drive.errors import SetpointError
from mecanum_drive.runtime.drive import Drive, wire_drive
from mecanum_drive.runtime.loop import DriveLoop
from mecanum_drive.sim.firmware import Frame
from mecanum_drive.sim.robot import SimulatedRobot
from mecanum_drive.sim.runner import SimRunner
from tools.fuzz_checks import Checker, ThreadWatch, finish, print_table, resolve_seed

NODES_DBC = Path(__file__).resolve().parent.parent / "firmware_proto" / "mecanum_nodes.dbc"
STEP_S = 0.001
#: Frames received by the host kept for a finding's log.
LOG_TAIL = 5000
#: How long the client waits in FAULT before clear_faults and arm, s.
REARM_S = 0.1

#: What the oracle says a frame must come to: a decode error class, or one of these.
ERROR_FRAME = "error_frame"
IGNORED = "ignored"  # extended or remote
USED = "used"  # feedback, status of a configured board; the IMU
UNKNOWN_NODE = "unknown_node"  # a board frame of a node no wheel has
HOST_TRAFFIC = "host_traffic"  # host-to-board frames (decoded, not used)
_KIND_OF = {
    ERROR_FRAME: FrameKind.ERROR_FRAME,
    IGNORED: FrameKind.IGNORED,
    UNKNOWN_NODE: FrameKind.UNKNOWN_NODE,
    HOST_TRAFFIC: FrameKind.IGNORED,
}


class Oracle:
    """What the receive path must make of a frame, worked out independently of the codec:
    the id and length from the per-node DBC read by cantools, the CRC by
    :func:`firmware_proto.crc.frame_crc` (the catalogue's CRC-8/SAE-J1850), the ranges and
    enumerations from the DBC's signal minima, maxima and value tables.

    BoardControl's target rule (no node with AllBoards) is not in the DBC: the fuzzer never
    reseals a BoardControl frame, so an unsealed one is always a CRC error.
    """

    def __init__(self, cfg: RobotConfig) -> None:
        # cantools is typed loosely (a database may be a diagnostics one): Any, as the codec.
        db: Any = cantools.database.load_file(str(NODES_DBC))
        self._by_id: dict[int, Any] = {m.frame_id: m for m in db.messages}
        self.ids = sorted(self._by_id)
        self._configured = {cfg.wheels[w].node_id for w in WHEEL_ORDER}

    def known(self, arbitration_id: int) -> bool:
        """Whether the id is one of the protocol's."""
        return arbitration_id in self._by_id

    def dlc(self, arbitration_id: int) -> int:
        """The DBC's length of a known id."""
        return int(self._by_id[arbitration_id].length)

    def sealable(self, arbitration_id: int) -> bool:
        """A known id whose every decode rule is in the DBC (see the class docstring)."""
        msg = self._by_id.get(arbitration_id)
        return msg is not None and not msg.name.startswith("BoardControl")

    def outcome(self, msg: can.Message) -> str:
        """A decode error class name, or :data:`USED`, :data:`IGNORED`, ..."""
        if msg.is_error_frame:
            return ERROR_FRAME
        if msg.is_extended_id or msg.is_remote_frame:
            return IGNORED
        db_msg = self._by_id.get(msg.arbitration_id)
        if db_msg is None:
            return "UnknownFrameError"
        data = bytes(msg.data)
        if len(data) != db_msg.length:
            return "FrameLengthError"
        if data[0] != crc.frame_crc(msg.arbitration_id, data, 0):
            return "CrcError"
        raw: dict[str, Any] = db_msg.decode(data, decode_choices=False, scaling=False)
        for sig in db_msg.signals:
            value = raw[sig.name]
            if sig.choices and int(value) not in sig.choices:
                return "ValueRangeError"
            phys = value * sig.scale + sig.offset
            if sig.minimum is not None and phys < sig.minimum - 1e-9:
                return "ValueRangeError"
            if sig.maximum is not None and phys > sig.maximum + 1e-9:
                return "ValueRangeError"
        base = db_msg.name.split("_")[0]
        if base in ("WheelFeedback", "WheelStatus"):
            node = int(db_msg.name.rsplit("_", 1)[1])
            return USED if node in self._configured else UNKNOWN_NODE
        if base == "ImuYawRate":
            return USED
        return HOST_TRAFFIC


def reseal(arbitration_id: int, data: bytearray) -> None:
    """Write the frame's correct CRC into byte 0 (the protocol's CRC byte)."""
    data[0] = crc.frame_crc(arbitration_id, bytes(data), 0)


@dataclass(slots=True)
class Generator:
    """The hostile frames of one source (see the module docstring), from one seeded RNG."""

    rng: random.Random
    oracle: Oracle
    injected: Counter[str] = field(default_factory=Counter)

    def random_frame(self) -> can.Message:
        """A random frame (a few extended, remote or error frames)."""
        rng = self.rng
        roll = rng.random()
        if roll < 0.01:
            bits = rng.choice(
                (0x4, 0x20, 0x40, 0x100, 0x200, 0x44, 0x4 | 0x200, rng.randrange(1, 0x400))
            )
            data = bytes(rng.randrange(256) for _ in range(8))
            return can.Message(arbitration_id=bits, data=data, is_error_frame=True)
        if roll < 0.02:
            return can.Message(
                arbitration_id=rng.randrange(1 << 29),
                data=bytes(rng.randrange(256) for _ in range(rng.randrange(9))),
                is_extended_id=True,
            )
        if roll < 0.03:
            return can.Message(
                arbitration_id=rng.randrange(0x800), is_remote_frame=True, dlc=rng.randrange(9)
            )
        oracle = self.oracle
        arbitration_id = rng.choice(oracle.ids) if rng.random() < 0.5 else rng.randrange(0x800)
        known = oracle.known(arbitration_id)
        length = oracle.dlc(arbitration_id) if known and rng.random() < 0.7 else rng.randrange(9)
        payload = bytearray(rng.randrange(256) for _ in range(length))
        sealable = (
            known and length == oracle.dlc(arbitration_id) and oracle.sealable(arbitration_id)
        )
        if sealable and rng.random() < 0.4:
            reseal(arbitration_id, payload)
        return can.Message(arbitration_id=arbitration_id, data=bytes(payload), is_extended_id=False)

    def mutate(self, arbitration_id: int, payload: bytes) -> can.Message:
        """One mutation of a valid frame."""
        rng = self.rng
        data = bytearray(payload)
        op = rng.randrange(7)
        if op == 0 and data:  # one bit flipped: a CRC-8 detects every single-bit error
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        elif op == 1 and data:
            data[rng.randrange(len(data))] = rng.randrange(256)
        elif op == 2:
            del data[rng.randrange(len(data) + 1) :]
        elif op == 3:
            data.extend(
                rng.randrange(256) for _ in range(rng.randrange(1, 9 - min(8, len(data)) + 1))
            )
            del data[8:]
        elif op == 4:
            arbitration_id = rng.choice(self.oracle.ids)
        elif op == 5 and data and self.oracle.sealable(arbitration_id):
            data[rng.randrange(1, len(data)) if len(data) > 1 else 0] = rng.randrange(256)
            reseal(arbitration_id, data)
        elif len(data) > 1 and self.oracle.sealable(arbitration_id):  # the alive counter
            data[1] = (data[1] & 0xF0) | rng.randrange(16)
            reseal(arbitration_id, data)
        return can.Message(arbitration_id=arbitration_id, data=bytes(data), is_extended_id=False)


class Client:
    """The drive's user: arms it, re-arms after a fault, sends random twists (some invalid),
    now and then an e-stop; explicit time."""

    def __init__(
        self, loop: DriveLoop, rng: random.Random, *, clear_before_arm: bool = False
    ) -> None:
        self.loop = loop
        self.rng = rng
        self.clear_before_arm = clear_before_arm
        self._since: float | None = None
        self.active_cycles = 0
        self.cycles = 0
        self.states: Counter[str] = Counter()
        self.rejected = 0

    def tick(self, now_s: float) -> None:
        """Act once (every control cycle)."""
        loop, rng = self.loop, self.rng
        state = loop.state
        self.cycles += 1
        self.states[state.value] += 1
        if state is DriveState.ACTIVE:
            self.active_cycles += 1
            self._since = None
            if rng.random() < 0.2:
                try:
                    loop.set_twist(self._twist())
                except SetpointError:
                    self.rejected += 1
            if rng.random() < 0.0005:
                loop.request(Request.ESTOP)
            return
        if state is DriveState.ARMING:
            return
        if self._since is None:
            self._since = now_s
        if now_s - self._since >= REARM_S:
            if self.clear_before_arm or state in (DriveState.FAULT, DriveState.ESTOP):
                loop.request(Request.CLEAR_FAULTS)
            loop.request(Request.ARM)
            self._since = now_s

    def _twist(self) -> Twist:
        rng = self.rng
        roll = rng.random()
        if roll < 0.02:
            return Twist(math.nan, 0.0, 0.0)
        if roll < 0.04:
            return Twist(rng.uniform(-1e3, 1e3), rng.uniform(-1e3, 1e3), math.inf)
        return Twist(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-2.0, 2.0))


class DirectPort:
    """The hardware port of the ``direct`` harness: the receive path fed by hand, what the
    loop sends checked, then given to the simulated boards."""

    def __init__(self, cfg: RobotConfig, checker: Checker, robot: SimulatedRobot | None) -> None:
        self.codec = default_codec()
        self.receiver = FrameReceiver(cfg)
        self.tx = TxCounters()
        self.checker = checker
        self.robot = robot
        self.now = 0.0
        self.state: Callable[[], DriveState] = lambda: DriveState.DISABLED
        self.frame_no = 0

    def send(self, messages: Sequence[Message]) -> int:
        state = self.state()
        sent = 0
        for message in messages:
            self.checker.command(message, state, at=self.frame_no)
            try:  # as the CAN port: a message that cannot be encoded is dropped and counted
                arbitration_id, data = self.codec.encode(message)
            except ValueError as exc:
                self.tx.send_errors += 1
                self.tx.last_error = f"send: {exc}"
                continue
            if self.robot is not None:
                self.robot.receive(self.now, arbitration_id, data)
            sent += 1
        self.tx.frames_sent += sent
        return sent

    def snapshot(self) -> RxSnapshot:
        return self.receiver.snapshot(self.now, self.tx)

    def close(self) -> None:
        pass


@dataclass(slots=True)
class Run:
    """What a run counted."""

    frames: int = 0
    board_frames: int = 0
    outcomes: Counter[str] = field(default_factory=Counter)
    found: list[str] = field(default_factory=list)
    client: Client | None = None


def fuzz_config(channel: str = "fuzz") -> RobotConfig:
    """The embedded default configuration on a virtual channel (the ``bus`` harness gives each
    run a channel of its own)."""
    cfg = load_config()
    return cfg.replace(can=CanConfig("virtual", channel, cfg.can.bitrate))


def expected_counters(run: Run) -> tuple[dict[str, int], dict[str, int]]:
    """The decode errors by class, and the other counters, the injected frames must give."""
    errors = {k: v for k, v in run.outcomes.items() if k.endswith("Error")}
    other = {
        "error_frames": run.outcomes[ERROR_FRAME],
        "frames_ignored": run.outcomes[IGNORED]
        + run.outcomes[UNKNOWN_NODE]
        + run.outcomes[HOST_TRAFFIC],
    }
    return errors, other


def seen_counters(snap: RxSnapshot) -> tuple[dict[str, int], dict[str, int]]:
    """The receive path's counters, as :func:`expected_counters` lays them out."""
    stats = snap.stats
    return dict(stats.decode_errors), {
        "error_frames": stats.error_frames,
        "frames_ignored": stats.frames_ignored,
    }


def write_found(path: Path, frames: Sequence[can.Message]) -> None:
    """The frames as a candump log (``(stamp) fuzz0 ID#DATA``), replayable with
    ``--source replay --log``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with can.CanutilsLogWriter(str(path), channel="fuzz0") as writer:
        for msg in frames:
            writer.on_message_received(msg)


def clean_session(cfg: RobotConfig, seed: int, duration_s: float = 5.0) -> list[can.Message]:
    """A recorded session for ``replay``: what the simulated boards send over ``duration_s``
    while a client arms and drives them (the direct harness without hostile frames)."""
    frames: list[can.Message] = []
    args = argparse.Namespace(
        frames=0,
        seed=seed,
        source="none",
        burst_ms=1,
        quiet_ms=1,
        per_ms=0,
        mutate_p=0.0,
        found=None,
        log=None,
        duration_s=duration_s,
    )
    direct(args, cfg, Checker(cfg.control.max_wheel_speed_radps), record=frames)
    return frames


def replay_frames(args: argparse.Namespace, cfg: RobotConfig) -> list[can.Message]:
    """The session ``replay`` plays: ``--log`` or a clean recorded one."""
    if args.log is None:
        return clean_session(cfg, args.seed)
    return [m for m in can.LogReader(str(args.log)) if m is not None]


def direct(
    args: argparse.Namespace,
    cfg: RobotConfig,
    checker: Checker,
    *,
    record: list[can.Message] | None = None,
) -> tuple[Run, Drive[DirectPort]]:
    """The ``direct`` harness (see the module docstring); returns what it counted and the
    drive, stopped."""
    rng = random.Random(args.seed)
    oracle = Oracle(cfg)
    gen = Generator(rng, oracle)
    session = replay_frames(args, cfg) if args.source == "replay" else []
    robot = None if args.source == "replay" else SimulatedRobot(cfg, seed=args.seed)
    port = DirectPort(cfg, checker, robot)
    clock_s = [0.0]
    drive = wire_drive(cfg, port, clock=lambda: clock_s[0], realtime=False)
    port.state = lambda: drive.loop.state
    client = Client(drive.loop, random.Random(args.seed + 1))
    run = Run()
    tail: deque[can.Message] = deque(maxlen=LOG_TAIL)
    recent: deque[Frame] = deque(maxlen=64)  # the boards' latest frames, for ``mutate``
    period_s = drive.loop.period_s
    next_cycle_s = 0.0
    cycle_ms = args.burst_ms + args.quiet_ms
    limit_s = getattr(args, "duration_s", None)
    replay_it = _replay_iter(session, rng, gen, args.mutate_p)
    step = 0

    def feed(msg: can.Message, hostile: bool) -> None:
        msg.timestamp = clock_s[0]
        tail.append(msg)
        if record is not None:
            record.append(msg)
        expected = oracle.outcome(msg) if hostile else None
        try:
            kind = port.receiver.receive(msg, clock_s[0], clock_s[0])
        except Exception as exc:
            checker.exception("FrameReceiver.receive", exc, run.frames)
            return
        if expected is None:
            run.board_frames += 1
            if kind is FrameKind.REFUSED:  # the boards' own frames must never be refused
                checker.violate("board_frame_refused", f"{msg}", run.frames)
            return
        run.frames += 1
        run.outcomes[expected] += 1
        want = FrameKind.REFUSED if expected.endswith("Error") else _KIND_OF.get(expected)
        if want is None:
            ok = kind in (FrameKind.FEEDBACK, FrameKind.STATUS, FrameKind.IMU)
        else:
            ok = kind is want
        if not ok:
            checker.violate(
                "oracle_mismatch", f"{msg}: expected {expected}, got {kind.value}", run.frames
            )

    logged: set[str] = set()

    def found() -> None:
        """The first violation of each kind: the frames the host received before it, as a
        log (the last :data:`LOG_TAIL`)."""
        new = set(checker.counts) - logged
        if args.found is None or not new:
            return
        logged.update(new)
        kinds = "+".join(sorted(new))
        path = Path(args.found) / f"found-seed{args.seed}-frame{run.frames}-{kinds}.log"
        write_found(path, list(tail))
        run.found.append(str(path))

    while True:
        now = step * STEP_S
        clock_s[0] = now
        port.now = now
        if robot is not None:
            for frame in robot.step(now):
                msg = can.Message(
                    arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False
                )
                feed(msg, hostile=False)
                recent.append(frame)
        if args.source == "mutate" and recent and _in_burst(step, args.burst_ms, cycle_ms):
            for _ in range(args.per_ms):
                orig = rng.choice(recent)
                feed(gen.mutate(orig.arbitration_id, orig.data), hostile=True)
        if args.source == "random" and _in_burst(step, args.burst_ms, cycle_ms):
            for _ in range(args.per_ms):
                feed(gen.random_frame(), hostile=True)
        elif args.source == "random" and step % cycle_ms == args.burst_ms:
            # The controller restarts after the burst (restart-ms): a bus-off among the random
            # error frames must not keep the drive out for the rest of the run.
            feed(can.Message(arbitration_id=CAN_ERR_RESTARTED, is_error_frame=True), hostile=True)
        elif args.source == "replay":
            for msg, hostile in next(replay_it):
                feed(msg, hostile)
        if now + 1e-9 >= next_cycle_s:
            client.tick(now)
            before = checker.total
            try:
                drive.loop.run_cycle(now)
            except Exception as exc:
                checker.exception("DriveLoop.run_cycle", exc, run.frames)
            if checker.total > before:
                found()
            next_cycle_s += period_s
        step += 1
        if limit_s is not None:
            if now >= limit_s:
                break
        elif run.frames >= args.frames:
            break
    drive.stop()
    snap = port.snapshot()
    if snap_errors := drive.loop.health().loop.cycle_errors:
        checker.violate("cycle_error", f"{snap_errors} control cycles failed")
    want_errors, want_other = expected_counters(run)
    got_errors, got_other = seen_counters(snap)
    checker.counters("decode_errors", want_errors, got_errors)
    checker.counters("link", want_other, got_other)
    found()
    run.client = client
    return run, drive


def _in_burst(step: int, burst_ms: int, cycle_ms: int) -> bool:
    return step % cycle_ms < burst_ms


def _replay_iter(
    session: list[can.Message], rng: random.Random, gen: Generator, mutate_p: float
) -> Iterator[list[tuple[can.Message, bool]]]:
    """The session, 1 ms per step, repeated; each frame mutated with ``mutate_p``."""
    if not session:
        while True:
            yield []
    t0 = session[0].timestamp
    length_s = session[-1].timestamp - t0 + STEP_S
    offset_s = 0.0
    i = 0
    step = 0
    while True:
        until = (step + 1) * STEP_S
        out: list[tuple[can.Message, bool]] = []
        while session[i].timestamp - t0 + offset_s < until:
            orig = session[i]
            if orig.is_error_frame or orig.is_extended_id or orig.is_remote_frame:
                msg = orig
                out.append(
                    (
                        can.Message(
                            arbitration_id=msg.arbitration_id,
                            data=bytes(msg.data),
                            is_extended_id=msg.is_extended_id,
                            is_remote_frame=msg.is_remote_frame,
                            is_error_frame=msg.is_error_frame,
                            dlc=msg.dlc,
                        ),
                        True,
                    )
                )
            elif mutate_p > 0.0 and rng.random() < mutate_p:
                out.append((gen.mutate(orig.arbitration_id, bytes(orig.data)), True))
            else:
                # Played as it was: judged by the oracle like any other frame.
                out.append(
                    (
                        can.Message(
                            arbitration_id=orig.arbitration_id,
                            data=bytes(orig.data),
                            is_extended_id=False,
                        ),
                        True,
                    )
                )
            i += 1
            if i == len(session):
                i = 0
                offset_s += length_s
        step += 1
        yield out


class CheckedPort:
    """The ``bus`` harness's port: the real CAN port, every message it is given checked first
    (in the loop's thread, right after the cycle that decided it: the state is that cycle's)."""

    def __init__(self, inner: CanDriveHardware, checker: Checker) -> None:
        self.inner = inner
        self.checker = checker
        self.state: Callable[[], DriveState] = lambda: DriveState.DISABLED
        self.lock = threading.Lock()

    def send(self, messages: Sequence[Message]) -> int:
        state = self.state()
        with self.lock:
            for message in messages:
                self.checker.command(message, state)
        return self.inner.send(messages)

    def snapshot(self) -> RxSnapshot:
        return self.inner.snapshot()

    def close(self) -> None:
        self.inner.close()


def passes_filters(msg: can.Message, filters: Sequence[dict[str, Any]]) -> bool:
    """python-can's software filter rule (``BusABC._matches_filters``), as the virtual bus
    applies the port's ``can_filters``."""
    for flt in filters:
        if "extended" in flt and flt["extended"] != msg.is_extended_id:
            continue
        if (flt["can_id"] ^ msg.arbitration_id) & flt["can_mask"] == 0:
            return True
    return False


def bus(args: argparse.Namespace, cfg: RobotConfig, checker: Checker) -> Run:
    """The ``bus`` harness (see the module docstring)."""
    rng = random.Random(args.seed)
    oracle = Oracle(cfg)
    gen = Generator(rng, oracle)
    channel = f"fuzz-bus-{args.seed}-{time.monotonic_ns()}"
    cfg = cfg.replace(can=CanConfig("virtual", channel, cfg.can.bitrate))
    sim = SimRunner.open(
        SimulatedRobot(cfg, seed=args.seed),
        interface="virtual",
        channel=channel,
        receive_own_messages=False,
    )
    sender = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    sniffer = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    codec = default_codec()
    filters = codec.receive_filters([cfg.wheels[w].node_id for w in WHEEL_ORDER], RECEIVED_MESSAGES)
    sim.start()
    port = CheckedPort(CanDriveHardware.open(cfg), checker)
    drive = wire_drive(cfg, port, realtime=False)
    port.state = lambda: drive.loop.state
    drive.start()
    run = Run()
    stop = threading.Event()
    session = replay_frames(args, cfg) if args.source != "random" else []
    # The boards get the hostile frames too (a sealed EStop latches them, a BoardControl may
    # disarm them): clear their faults before every arm, whatever the drive's state says.
    client = Client(drive.loop, random.Random(args.seed + 1), clear_before_arm=True)
    # The hostile frames on their way: the sniffer checks the drive's frames, not these.
    hostile_pending: Counter[tuple[int, bytes]] = Counter()

    def drive_client() -> None:
        while not stop.wait(drive.loop.period_s):
            client.tick(time.monotonic())

    def sniff() -> None:  # the commands as they are on the bus, decoded
        while not stop.is_set():
            msg = sniffer.recv(timeout=0.05)
            if msg is None or msg.is_error_frame:
                continue
            key = (msg.arbitration_id, bytes(msg.data))
            with port.lock:
                if hostile_pending[key]:  # one of ours, not the drive's
                    hostile_pending[key] -= 1
                    continue
            try:
                decoded = codec.decode(msg.arbitration_id, bytes(msg.data))
            except Exception:
                checker.violate("drive_frame_undecodable", f"{msg}")
                continue
            with port.lock:
                checker.command(decoded, DriveState.ACTIVE, on_wire=True)

    threads = [threading.Thread(target=f, daemon=True) for f in (drive_client, sniff)]
    for thread in threads:
        thread.start()
    interval_s = 1.0 / args.rate
    next_s = time.monotonic()
    i = 0
    try:
        while run.frames < args.frames:
            now = time.monotonic()
            phase_ms = int(now * 1000.0) % (args.burst_ms + args.quiet_ms)
            if phase_ms >= args.burst_ms:
                time.sleep(0.001)
                next_s = time.monotonic()
                continue
            if args.source == "random":
                msg = gen.random_frame()
            else:  # a frame of the clean session, mutated (replay: with --mutate-p)
                orig = session[i % len(session)]
                i += 1
                if args.source == "mutate" or rng.random() < args.mutate_p:
                    msg = gen.mutate(orig.arbitration_id, bytes(orig.data))
                else:
                    msg = can.Message(
                        arbitration_id=orig.arbitration_id,
                        data=bytes(orig.data),
                        is_extended_id=False,
                    )
            run.frames += 1
            if passes_filters(msg, filters):
                run.outcomes[oracle.outcome(msg)] += 1
            else:
                run.outcomes["filtered"] += 1
            if not msg.is_error_frame:
                with port.lock:
                    hostile_pending[(msg.arbitration_id, bytes(msg.data))] += 1
            try:
                sender.send(msg)
            except can.CanError as exc:
                checker.exception("virtual bus send", exc)
            next_s += interval_s
            delay = next_s - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
        time.sleep(0.5)  # the reader takes what is still queued
        snap = port.snapshot()
    finally:
        stop.set()
        for thread in threads:
            thread.join(timeout=2.0)
        drive.stop()
        sim.stop()
        sender.shutdown()
        sniffer.shutdown()
    if cycle_errors := drive.loop.health().loop.cycle_errors:
        checker.violate("cycle_error", f"{cycle_errors} control cycles failed")
    try:
        sim.check()
    except Exception as exc:
        checker.exception("simulated boards", exc)
    want_errors, want_other = expected_counters(run)
    got_errors, got_other = seen_counters(snap)
    checker.counters("decode_errors", want_errors, got_errors)
    checker.counters("link", want_other, got_other)
    run.client = client
    return run


def parser() -> argparse.ArgumentParser:
    """The ``frames`` subcommand's arguments."""
    p = argparse.ArgumentParser(prog="tools/fuzz frames", description=__doc__.split("\n", 1)[0])
    p.add_argument("--frames", type=int, default=100_000, help="hostile frames to inject")
    p.add_argument("--seed", type=int, default=None, help="default: from the clock, printed")
    p.add_argument("--source", choices=("random", "mutate", "replay"), default="random")
    p.add_argument("--harness", choices=("direct", "bus"), default="direct")
    p.add_argument("--per-ms", type=int, default=40, help="random: frames per 1 ms step in a burst")
    p.add_argument("--mutate-p", type=float, default=0.5, help="mutate, replay: per frame")
    p.add_argument("--burst-ms", type=int, default=50)
    p.add_argument("--quiet-ms", type=int, default=450)
    p.add_argument("--rate", type=float, default=20_000.0, help="bus: frames/s in a burst")
    p.add_argument("--log", type=Path, default=None, help="replay: the session (python-can log)")
    p.add_argument("--found", type=Path, default=Path("out/fuzz-found"))
    p.add_argument("--json", type=Path, default=Path("out/fuzz_frames.json"))
    return p


def fuzz(args: argparse.Namespace, cfg: RobotConfig | None = None) -> dict[str, Any]:
    """One run; returns its JSON document (``violations.total`` 0: every invariant held)."""
    if args.seed is None:
        args.seed = time.time_ns() % (1 << 31)
    cfg = cfg or fuzz_config()
    checker = Checker(cfg.control.max_wheel_speed_radps)
    start = time.perf_counter()
    with ThreadWatch(checker):
        if args.harness == "direct":
            run, _ = direct(args, cfg, checker)
        else:
            run = bus(args, cfg, checker)
    wall_s = time.perf_counter() - start
    client = run.client
    assert client is not None
    return {
        "tool": "fuzz frames",
        "seed": args.seed,
        "source": args.source,
        "harness": args.harness,
        "frames": run.frames,
        "board_frames": run.board_frames,
        "wall_s": wall_s,
        "frames_per_s": run.frames / wall_s if wall_s > 0 else None,
        "outcomes": dict(sorted(run.outcomes.items())),
        "commands_checked": checker.commands_checked,
        "cycles": client.cycles,
        "cycles_by_state": dict(client.states),
        "setpoints_rejected": client.rejected,
        "violations": checker.summary(),
        "found_logs": run.found,
    }


def report(doc: dict[str, Any], json_path: Path | None) -> int:
    """Print the table, write the JSON; 1 if any invariant was violated."""
    rows: list[tuple[str, object]] = [
        ("seed", doc["seed"]),
        ("source / harness", f"{doc['source']} / {doc['harness']}"),
        ("hostile frames", doc["frames"]),
        ("board frames", doc["board_frames"]),
        ("wall time s", f"{doc['wall_s']:.1f}"),
        ("frames/s", f"{doc['frames_per_s']:.0f}"),
        ("control cycles", doc["cycles"]),
        ("cycles by state", doc["cycles_by_state"]),
        ("commands checked", doc["commands_checked"]),
    ]
    rows += [(f"injected {k}", v) for k, v in doc["outcomes"].items()]
    rows.append(("violations", doc["violations"]["total"]))
    rows += [(f"  {k}", v) for k, v in doc["violations"]["by_kind"].items()]
    print_table("fuzz frames", rows)
    for v in doc["violations"]["first"][:10]:
        print(f"  violation {v['kind']} at frame {v['at']}: {v['detail']}")
    for path in doc["found_logs"]:
        print(
            f"  found case: {path} (replay: tools/fuzz frames --source replay --log {path} "
            "--mutate-p 0)"
        )
    return finish(doc, json_path)


def main(argv: list[str] | None = None) -> int:
    """``tools/fuzz frames``."""
    args = parser().parse_args(argv)
    args.seed = resolve_seed(args.seed, "fuzz frames")
    return report(fuzz(args), args.json)


if __name__ == "__main__":
    sys.exit(main())
