"""The C board and the Python reference model give the same frames, byte for byte, at the same
ticks (firmware_proto/c/board/board.c against mecanum_drive/sim/firmware.py).

One script of input frames and sensor readings, on the 1 ms grid of the boards' main loop, is
run by both: by ``tests/protocol/c/board_trace.c`` (the C board on a scripted HAL) and by
:func:`run_python` (``WheelFirmware`` on a scripted :class:`BoardHardware`, stepped as
``WheelBoard`` steps it: at each tick the stop ramp, then the timers, then the frames received
at that instant).  The environment is deterministic: no jitter, no noise, the same readings on
both sides.  Compared: every frame sent (time, id, bytes) and, after every event, the state,
the latched faults and the motor target (the bits of the double).
"""

from __future__ import annotations

import random
import struct
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass, field

from firmware_proto.codec import default_codec
from firmware_proto.crc import frame_crc
from firmware_proto.messages import (
    BoardAction,
    BoardControl,
    CommandMode,
    EStop,
    FaultFlags,
    WheelCommand,
)
from mecanum_drive.config import FirmwareConfig
from mecanum_drive.sim.firmware import WheelFirmware
from tests.protocol.cbuild import BOARD_SOURCES, TEST_C_DIR, CBuild

NODE = 2
FEEDBACK_US = 10_000
STATUS_US = 50_000
TIMEOUT_US = 100_000
DECEL_RADPS2 = 100.0
MAX_SPEED_RADPS = 25.0
MINOR = 3
TICK_US = 1000


@dataclass
class ScriptedHardware:
    """The readings the script sets (BoardHardware of the reference model)."""

    velocity: float = 0.0
    current: float = 0.0
    voltage: float = 24.0
    temperature: float = 35.0
    counts: int = 0
    causes: FaultFlags = field(default_factory=lambda: FaultFlags(0))

    def encoder_counts(self) -> int:
        return self.counts

    def measured_velocity_radps(self) -> float:
        return self.velocity

    def motor_current_a(self) -> float:
        return self.current

    def bus_voltage_v(self) -> float:
        return self.voltage

    def temperature_c(self) -> float:
        return self.temperature

    def fault_causes(self) -> FaultFlags:
        return self.causes

    def reset_encoder(self) -> None:
        self.counts = 0

    def feedback_delay_s(self) -> float:
        return 0.0


@dataclass
class Script:
    """Builds the script: events by time (microseconds, on the 1 ms grid)."""

    events: dict[int, list[str]] = field(default_factory=dict)
    end_us: int = 0
    command_counter: int = 0
    control_counter: int = 0
    estop_counter: int = 0

    def at(self, t_us: int, line: str) -> None:
        assert t_us % TICK_US == 0
        self.events.setdefault(t_us, []).append(line)
        self.end_us = max(self.end_us, t_us)

    def frame(self, t_us: int, frame_id: int, data: bytes) -> None:
        self.at(t_us, f"frame {t_us} {frame_id:x} {data.hex() or '-'}")

    def command(
        self,
        t_us: int,
        velocity: float,
        mode: CommandMode = CommandMode.VELOCITY,
        *,
        counter_step: int = 1,
    ) -> None:
        self.command_counter = (self.command_counter + counter_step) % 16
        frame_id, data = default_codec().encode(
            WheelCommand(NODE, velocity, mode, self.command_counter)
        )
        self.frame(t_us, frame_id, data)

    def control(self, t_us: int, action: BoardAction, node: int | None = NODE) -> None:
        self.control_counter = (self.control_counter + 1) % 16
        frame_id, data = default_codec().encode(BoardControl(node, action, self.control_counter))
        self.frame(t_us, frame_id, data)

    def estop(self, t_us: int, *, bad_crc: bool = False) -> None:
        self.estop_counter = (self.estop_counter + 1) % 16
        frame_id, data = default_codec().encode(EStop(self.estop_counter))
        self.frame(t_us, frame_id, bytes([data[0] ^ (0x5A if bad_crc else 0)]) + data[1:])

    def raw(self, t_us: int, frame_id: int, payload: bytes) -> None:
        """A frame with the right CRC over any payload (undefined values)."""
        data = b"\x00" + payload
        self.frame(t_us, frame_id, bytes([frame_crc(frame_id, data)]) + payload)

    def read(self, t_us: int, velocity: float, current: float, voltage: float, temp: float) -> None:
        self.at(t_us, f"read {t_us} {velocity!r} {current!r} {voltage!r} {temp!r}")

    def lines(self) -> Iterator[str]:
        yield (
            f"config {NODE} {FEEDBACK_US} {STATUS_US} {TIMEOUT_US} {DECEL_RADPS2!r} "
            f"{MAX_SPEED_RADPS!r} {MINOR}"
        )
        for t_us in range(0, self.end_us + 20 * TICK_US, TICK_US):
            yield from self.events.get(t_us, [])
            if t_us > 0 or "boot" in " ".join(self.events.get(0, [])):
                yield f"step {t_us}"


def build_script(seed: int = 16) -> Script:
    """Every rule in turn, then a seeded stream of random frames and readings."""
    s = Script()
    ms = TICK_US
    command_id = 0x020 + NODE
    s.at(0, "boot 0")
    # Half-LSB readings: the rounding rule decides the status bytes (97, 61, -13).
    s.read(0, 0.0, -3.125, 24.125, 20.5)
    s.command(20 * ms, 1.0)  # IDLE: counted, nothing moves
    s.control(60 * ms, BoardAction.ARM)
    s.command(70 * ms, 1.0)
    s.read(75 * ms, 0.0025, 0.5, 24.0, 35.0)  # a feedback velocity tie: 3 mrad/s
    s.command(80 * ms, -3.3335)  # a setpoint tie (the host's encoder: -3334)
    s.command(90 * ms, 30.0)  # above the board's maximum: clamped, Limited
    s.command(100 * ms, 25.0)  # exactly the maximum: not limited
    s.read(105 * ms, 40.0, 40.0, 70.0, 300.0)  # every reading past its signal's range
    s.command(110 * ms, 5.0, CommandMode.HOLD)
    s.command(120 * ms, 2.0, counter_step=0)  # repeated counter: rejected
    s.command(130 * ms, 2.0, counter_step=3)  # skipped two: accepted
    s.read(135 * ms, -40.0, -40.0, -1.0, -60.0)
    cmd = default_codec().encode(WheelCommand(NODE, 2.5, CommandMode.VELOCITY, 0))[1]
    s.frame(140 * ms, command_id, bytes([cmd[0] ^ 1]) + cmd[1:])  # bad CRC
    s.command(150 * ms, 2.5)  # resets the streak
    s.frame(160 * ms, command_id, cmd[:3])  # too short
    s.raw(170 * ms, command_id, bytes([0x21, 0xE8, 0x03]))  # Mode 2
    s.raw(180 * ms, command_id, bytes([0x12, 0x00, 0x80]))  # raw -32768: BAD_COMMAND_FRAMES
    s.control(200 * ms, BoardAction.CLEAR_FAULTS, node=1)  # another board's
    s.control(210 * ms, BoardAction.CLEAR_FAULTS, node=None)  # all boards: IDLE
    s.control(230 * ms, BoardAction.ARM, node=None)
    s.control(231 * ms, BoardAction.ARM)  # idempotent
    s.command(240 * ms, 12.3)
    # No more commands: the watchdog latches COMMAND_TIMEOUT at 340 ms, the ramp runs 123 ms.
    s.control(600 * ms, BoardAction.DISARM)  # in FAULT: no change
    s.control(610 * ms, BoardAction.CLEAR_FAULTS)
    s.control(620 * ms, BoardAction.ARM)
    s.command(630 * ms, -7.0)
    s.command(640 * ms, -7.0)
    s.control(650 * ms, BoardAction.DISARM)  # IDLE, the ramp
    s.control(700 * ms, BoardAction.ARM)
    s.command(710 * ms, 4.0)
    s.estop(720 * ms, bad_crc=True)  # acted on anyway: ESTOP, target 0 at once
    s.control(730 * ms, BoardAction.ARM)  # refused: latched
    s.estop(740 * ms)
    s.estop(741 * ms)  # repeated counter? no: +1; then a repeated one:
    s.estop_counter -= 1
    s.estop(742 * ms)
    s.control(760 * ms, BoardAction.CLEAR_FAULTS)
    s.raw(770 * ms, 0x010, bytes([0x01, 0x00]))  # Action 0
    s.raw(771 * ms, 0x010, bytes([0x11, 0x13]))  # AllBoards with TargetNode 3
    s.frame(772 * ms, 0x010, b"\x00\x00")  # wrong length
    s.control(780 * ms, BoardAction.ARM)
    s.command(790 * ms, 3.0)
    s.at(800 * ms, f"cause {800 * ms} {int(FaultFlags.OVER_CURRENT)}")
    s.at(800 * ms, f"latch {800 * ms} {int(FaultFlags.OVER_CURRENT)}")  # stops at once
    s.control(820 * ms, BoardAction.CLEAR_FAULTS)  # the cause persists: latched again
    s.at(840 * ms, f"cause {840 * ms} 0")
    s.control(850 * ms, BoardAction.CLEAR_FAULTS)
    s.control(860 * ms, BoardAction.ARM)
    s.command(870 * ms, 9.0)
    s.at(880 * ms, f"latch {880 * ms} {int(FaultFlags.OVER_TEMPERATURE)}")  # by the ramp
    s.at(900 * ms, f"enc {900 * ms} {2**31 - 1}")
    s.at(910 * ms, f"enc {910 * ms} {-(2**31)}")  # the wire wraps
    for k in range(270):  # RejectedFrames wraps modulo 256
        s.raw((920 + k) * ms, 0x010, bytes([0x40 | (k % 16), 0x00]))
    s.control(1200 * ms, BoardAction.CLEAR_FAULTS)
    s.control(1210 * ms, BoardAction.ARM)
    s.command(1220 * ms, 6.0)
    s.at(1230 * ms, "boot 1230000")  # a reset while ARMED: IDLE, counters at 0
    s.command_counter = s.control_counter = s.estop_counter = 0
    _random_section(s, random.Random(seed), 1300 * ms, 4300 * ms)
    return s


def _random_section(s: Script, rng: random.Random, start_us: int, end_us: int) -> None:
    """Random frames (valid and broken), readings and faults, one event in three ticks."""
    command_id = 0x020 + NODE
    for t_us in range(start_us, end_us, TICK_US):
        roll = rng.random()
        if roll > 0.35:
            continue
        kind = rng.choices(
            ["command", "control", "broken", "read", "estop", "latch"],
            weights=[60, 8, 12, 15, 1, 1],
        )[0]
        if kind == "command":
            mode = CommandMode.VELOCITY if rng.random() < 0.85 else CommandMode.HOLD
            velocity = round(rng.uniform(-32.767, 32.767), rng.choice([1, 3, 4]))
            step = rng.choices([1, 0, 2, 5], weights=[85, 5, 7, 3])[0]
            s.command(t_us, velocity, mode, counter_step=step)
        elif kind == "control":
            action = rng.choices(list(BoardAction), weights=[6, 1, 3])[0]
            node = rng.choice([NODE, NODE, None, 1])
            s.control(t_us, action, node=node)
        elif kind == "broken":
            _, data = default_codec().encode(WheelCommand(NODE, 1.0, CommandMode.VELOCITY, 0))
            data = bytearray(data)
            if rng.random() < 0.5:
                data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
                s.frame(t_us, command_id, bytes(data))
            else:
                s.frame(t_us, command_id, bytes(data[: rng.randrange(len(data))]))
        elif kind == "read":
            s.read(
                t_us,
                rng.choice([rng.uniform(-40, 40), round(rng.uniform(-30, 30), 4)]),
                rng.choice([rng.uniform(-35, 35), rng.randrange(-130, 130) / 4 + 0.125]),
                rng.choice([rng.uniform(0, 70), rng.randrange(0, 256) / 4 + 0.125]),
                rng.choice([rng.uniform(-50, 220), rng.randrange(-40, 215) + 0.5]),
            )
        elif kind == "estop":
            s.estop(t_us, bad_crc=rng.random() < 0.5)
        else:
            flag = rng.choice(list(FaultFlags))
            s.at(t_us, f"latch {t_us} {int(flag)}")


def _bits(value: float) -> str:
    return f"{struct.unpack('<Q', struct.pack('<d', value))[0]:016x}"


def run_python(lines: list[str]) -> list[str]:
    """The script on the reference model, stepped as WheelBoard steps it."""
    hw = ScriptedHardware()
    firmware: WheelFirmware | None = None
    out: list[str] = []
    last: tuple[int, int, str] | None = None
    pending: list[tuple[int, bytes]] = []
    boot_us = 0

    def report(t_us: int) -> None:
        nonlocal last
        assert firmware is not None
        now = (int(firmware.state), int(firmware.faults), _bits(firmware.target_radps))
        if now != last:
            out.append(f"{t_us} out {now[0]} {now[1]} {now[2]}")
            last = now

    for line in lines:
        kind, *args = line.split()
        if kind == "config":
            node, feedback, status, timeout, decel, max_speed, minor = args
            config = FirmwareConfig(
                command_timeout_s=int(timeout) / 1e6,
                feedback_period_s=int(feedback) / 1e6,
                status_period_s=int(status) / 1e6,
                stop_deceleration_radps2=float(decel),
            )
            firmware = WheelFirmware(
                int(node),
                config,
                default_codec(),
                hw,
                max_speed_radps=float(max_speed),
                firmware_version=(default_codec().protocol_version, int(minor)),
            )
            continue
        assert firmware is not None
        t_us = int(args[0])
        t_s = t_us / 1e6
        if kind == "boot":
            firmware.boot(t_s)
            boot_us = t_us
            pending.clear()
            report(t_us)
        elif kind == "read":
            hw.velocity, hw.current, hw.voltage, hw.temperature = map(float, args[1:])
        elif kind == "enc":
            hw.counts = int(args[1])
        elif kind == "cause":
            hw.causes = FaultFlags(int(args[1]))
        elif kind == "latch":
            firmware.latch(FaultFlags(int(args[1])))
            report(t_us)
        elif kind == "frame":
            pending.append((int(args[1], 16), b"" if args[2] == "-" else bytes.fromhex(args[2])))
        elif kind == "step":
            if t_us > boot_us and (t_us - boot_us) % TICK_US == 0 and firmware.ramping:
                firmware.speed_tick()
            for frame in firmware.service(t_s):
                out.append(f"{t_us} tx {frame.arbitration_id:03x} {frame.data.hex()}")
            for frame_id, data in pending:
                firmware.receive(t_s, frame_id, data)
            pending.clear()
            report(t_us)
        else:
            raise AssertionError(line)
    return out


def test_c_board_and_python_model_send_the_same_frames_at_the_same_ticks(
    c_build: CBuild,
) -> None:
    program = c_build.program("board_trace", (*BOARD_SOURCES, TEST_C_DIR / "board_trace.c"))
    lines = list(build_script().lines())
    expected = run_python(lines)
    run = subprocess.run(
        [str(program)],
        input="\n".join(lines) + "\n",
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    actual = run.stdout.splitlines()
    first = next(
        (i for i, (a, b) in enumerate(zip(expected, actual, strict=False)) if a != b),
        min(len(expected), len(actual)),
    )
    assert actual == expected, (
        f"first difference at output line {first}: python "
        f"{expected[max(0, first - 3) : first + 3]} vs C {actual[max(0, first - 3) : first + 3]}"
    )
    sent = [line for line in actual if " tx " in line]
    received = sum(1 for line in lines if line.startswith("frame "))
    kinds = {line.split()[2] for line in sent}
    # Every frame type the board sends, in every state (out lines: 0 IDLE, 1 ARMED, 2 FAULT).
    assert kinds == {f"{0x030 + NODE:03x}", f"{0x040 + NODE:03x}"}
    assert {line.split()[2] for line in actual if " out " in line} == {"0", "1", "2"}
    print(
        f"trace: {received} frames in, {len(sent)} frames out "
        f"({sum(1 for s in sent if s.split()[2] == f'{0x040 + NODE:03x}')} feedback), "
        f"{len(actual) - len(sent)} state changes, identical"
    )
