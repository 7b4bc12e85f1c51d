#!/usr/bin/env python3
"""Codec benchmark: encode + decode cost per frame, firmware_proto against two baselines.

Not a test: it prints a table and writes JSON (``--json FILE``, default
``out/bench_codec.json``).  Measured in the same run, on the same messages:

* ``firmware_proto``: :class:`firmware_proto.codec.Codec` (compiled from the DBC): message object
  in, ``(id, bytes)`` out with range checks and the CRC, and back to a message object.
* ``struct``: a hand-written codec of the same layout, the baseline to stay close to:
  ``struct.Struct`` packing, the CRC by the usual 256-entry table byte by byte (starting from a
  precomputed data-id register), enums and flags by tuple lookup, the same message objects.
* ``cantools``: plain ``Database.encode_message`` / ``decode_message`` with a ready signal
  dict; no CRC, no range checks beyond cantools' own, no message objects, so it is a lower
  bound of what a codec built on cantools would cost.

Rows: every message type (one encode + one decode), and the control loop's per-cycle mix (four
WheelCommand encodes + four WheelFeedback decodes, reported per frame).  Each figure is the
best of ``--repeat`` runs of ``--number`` calls (microseconds per call), with the garbage
collector off while timing.

Usage: ``.venv/bin/python tools/bench_codec.py [--json FILE] [--number N] [--repeat R]``
"""

from __future__ import annotations

import argparse
import gc
import json
import platform
import struct
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import cantools

from firmware_proto import crc
from firmware_proto.codec import default_codec
from firmware_proto.messages import (
    BoardAction,
    BoardControl,
    BoardState,
    CommandMode,
    EStop,
    FaultFlags,
    FeedbackFlags,
    ImuYawRate,
    Message,
    WheelCommand,
    WheelFeedback,
    WheelStatus,
)

REPO = Path(__file__).resolve().parent.parent
DEFAULT_JSON = REPO / "out" / "bench_codec.json"

SAMPLES: dict[str, Message] = {
    "EStop": EStop(7),
    "BoardControl": BoardControl(2, BoardAction.ARM, 3),
    "WheelCommand": WheelCommand(2, -12.345, CommandMode.VELOCITY, 9),
    "WheelStatus": WheelStatus(
        1, BoardState.ARMED, FaultFlags.UNDER_VOLTAGE, 24.25, -3.5, 41.0, 1, 2, 17, 5
    ),
    "WheelFeedback": WheelFeedback(3, -123_456, 12.345, FeedbackFlags.ARMED, 11, 0.2),
    "ImuYawRate": ImuYawRate(0.25, True, 4),
}


# --------------------------------------------------------------------------------------------
# The hand-written struct baseline (same layout as firmware_proto/mecanum.dbc)
# --------------------------------------------------------------------------------------------

_T8 = crc.TABLE
_REG = tuple(crc.data_id_register(i) for i in range(0x800))
_MODES = (CommandMode.HOLD, CommandMode.VELOCITY, *([None] * 14))
_STATES = (BoardState.IDLE, BoardState.ARMED, BoardState.FAULT, None)
_ACTIONS = (None, BoardAction.ARM, BoardAction.DISARM, BoardAction.CLEAR_FAULTS, *([None] * 12))
_FB_FLAGS = tuple(FeedbackFlags(i) for i in range(16))
_FAULTS = tuple(FaultFlags(i) for i in range(128))
_B = struct.Struct("<B")
_BH = struct.Struct("<Bh")
_BB = struct.Struct("<BB")
_BhI = struct.Struct("<BhI")
#: WheelFeedback bits 32-63: Position (signed 19 bits), then SampleTime (13 bits of 50 us).
_POSITION_MASK = (1 << 19) - 1
_POSITION_HALF = 1 << 18
_STATUS = struct.Struct("<BBBBbBB")


def _crc(frame_id: int, body: bytes) -> int:
    c = _REG[frame_id]
    for b in body:
        c = _T8[c ^ b]
    return c ^ 0xFF


def _checked(frame_id: int, data: bytes, dlc: int) -> bytes:
    if len(data) != dlc:
        raise ValueError("length")
    body = data[1:]
    if _crc(frame_id, body) != data[0]:
        raise ValueError("crc")
    return body


def _scaled(value: float, inverse: int, lo: int, hi: int) -> int:
    raw = round(value * inverse)
    if not lo <= raw <= hi:
        raise ValueError("range")
    return raw


def _feedback_tail(position_counts: int, sample_time_s: float) -> int:
    if not -_POSITION_HALF <= position_counts < _POSITION_HALF:
        raise ValueError("range")
    return position_counts & _POSITION_MASK | _scaled(sample_time_s, 20000, 0, 8191) << 19


def s_encode(m: Any) -> tuple[int, bytes]:
    """Encode any message with hand-written struct code (dispatch on the class, as a user would)."""
    cls = m.__class__
    if cls is WheelCommand:
        fid = 0x020 + m.node_id
        body = _BH.pack(m.counter | m.mode << 4, _scaled(m.velocity_radps, 1000, -32767, 32767))
    elif cls is WheelFeedback:
        fid = 0x040 + m.node_id
        body = _BhI.pack(
            m.counter | int(m.flags) << 4,
            _scaled(m.velocity_radps, 1000, -32767, 32767),
            _feedback_tail(m.position_counts, m.sample_time_s),
        )
    elif cls is WheelStatus:
        fid = 0x030 + m.node_id
        body = _STATUS.pack(
            m.counter | m.state << 4,
            int(m.faults),
            m.rejected_frames,
            _scaled(m.bus_voltage_v, 4, 0, 255),
            _scaled(m.motor_current_a, 4, -128, 127),
            _scaled(m.temperature_c + 40.0, 1, 0, 255),
            m.firmware_major | m.firmware_minor << 4,
        )
    elif cls is EStop:
        fid, body = 0x000, _B.pack(m.counter)
    elif cls is BoardControl:
        fid = 0x010
        target = 0x10 if m.node_id is None else m.node_id
        body = _BB.pack(m.counter | m.action << 4, target)
    else:
        fid = 0x050
        body = _BH.pack(
            m.counter | (0x10 if m.valid else 0), _scaled(m.yaw_rate_radps, 2000, -32767, 32767)
        )
    return fid, bytes((_crc(fid, body),)) + body


def s_decode(fid: int, data: bytes) -> Message:
    """Decode any frame with hand-written struct code (dispatch on the id block)."""
    kind = fid >> 4
    if kind == 2:
        b1, raw = _BH.unpack(_checked(fid, data, 4))
        mode = _MODES[b1 >> 4]
        if mode is None or raw == -32768:
            raise ValueError("range")
        return WheelCommand(fid & 0xF, raw / 1000, mode, b1 & 0xF)
    if kind == 4:
        b1, raw, tail = _BhI.unpack(_checked(fid, data, 8))
        if raw == -32768:
            raise ValueError("range")
        position = (tail & _POSITION_MASK ^ _POSITION_HALF) - _POSITION_HALF
        return WheelFeedback(
            fid & 0xF, position, raw / 1000, _FB_FLAGS[b1 >> 4], b1 & 0xF, (tail >> 19) * 0.00005
        )
    if kind == 3:
        b1, faults, rejected, volt, amp, temp, fw = _STATUS.unpack(_checked(fid, data, 8))
        state = _STATES[b1 >> 4 & 3]
        if state is None:
            raise ValueError("range")
        return WheelStatus(
            fid & 0xF, state, _FAULTS[faults & 0x7F], volt / 4, amp / 4, temp - 40.0,
            fw & 0xF, fw >> 4, rejected, b1 & 0xF,
        )  # fmt: skip
    if fid == 0x000:
        (b1,) = _B.unpack(_checked(fid, data, 2))
        return EStop(b1 & 0xF)
    if fid == 0x010:
        b1, b2 = _BB.unpack(_checked(fid, data, 3))
        action = _ACTIONS[b1 >> 4]
        if action is None:
            raise ValueError("range")
        return BoardControl(None if b2 & 0x10 else b2 & 0xF, action, b1 & 0xF)
    if fid == 0x050:
        b1, raw = _BH.unpack(_checked(fid, data, 4))
        if raw == -32768:
            raise ValueError("range")
        return ImuYawRate(raw / 2000, bool(b1 & 0x10), b1 & 0xF)
    raise ValueError("unknown id")


# --------------------------------------------------------------------------------------------
# Timing
# --------------------------------------------------------------------------------------------


def best_us(fn: Callable[[], object], number: int, repeat: int) -> float:
    """Best of ``repeat`` runs of ``number`` calls, in microseconds per call."""
    best = float("inf")
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeat):
            start = time.perf_counter_ns()
            for _ in range(number):
                fn()
            best = min(best, (time.perf_counter_ns() - start) / number / 1000.0)
    finally:
        if gc_was_enabled:
            gc.enable()
    return best


def measure(number: int, repeat: int) -> dict[str, Any]:
    codec = default_codec()
    db = codec.database
    results: dict[str, dict[str, dict[str, float]]] = {}
    for name, message in SAMPLES.items():
        frame_id, data = codec.encode(message)
        # The baseline must be the same codec, or the comparison means nothing.
        if s_encode(message) != (frame_id, data) or s_decode(frame_id, data) != message:
            raise SystemExit(f"struct baseline disagrees with firmware_proto on {name}")
        signals = {**codec.to_signals(message), "Crc": data[0]}
        db_data = db.encode_message(name, signals)
        n_cantools = max(1, number // 10)
        rows = {
            "firmware_proto": (
                best_us(partial(codec.encode, message), number, repeat),
                best_us(partial(codec.decode, frame_id, data), number, repeat),
            ),
            "struct": (
                best_us(partial(s_encode, message), number, repeat),
                best_us(partial(s_decode, frame_id, data), number, repeat),
            ),
            "cantools": (
                best_us(partial(db.encode_message, name, signals), n_cantools, repeat),
                best_us(partial(db.decode_message, name, db_data), n_cantools, repeat),
            ),
        }
        results[name] = {
            impl: {"encode_us": enc, "decode_us": dec, "encode_decode_us": enc + dec}
            for impl, (enc, dec) in rows.items()
        }

    commands = [WheelCommand(n, 1.5 * n - 2.0, CommandMode.VELOCITY, n) for n in range(4)]
    feedback = [
        codec.encode(WheelFeedback(n, 1000 * n, 0.25 * n, FeedbackFlags.ARMED, n)) for n in range(4)
    ]
    cmd_signals = [{**codec.to_signals(m), "Crc": 0} for m in commands]
    fb_data = [data for _, data in feedback]

    def mix_codec() -> None:
        for m in commands:
            codec.encode(m)
        for i, d in feedback:
            codec.decode(i, d)

    def mix_struct() -> None:
        for m in commands:
            s_encode(m)
        for i, d in feedback:
            s_decode(i, d)

    def mix_cantools() -> None:
        for s in cmd_signals:
            db.encode_message("WheelCommand", s)
        for d in fb_data:
            db.decode_message("WheelFeedback", d)

    mix = {
        "firmware_proto": best_us(mix_codec, max(1, number // 8), repeat),
        "struct": best_us(mix_struct, max(1, number // 8), repeat),
        "cantools": best_us(mix_cantools, max(1, number // 80), repeat),
    }
    return {
        "python": sys.version.split()[0],
        "implementation": platform.python_implementation(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
        "cantools": cantools.__version__,
        "number": number,
        "repeat": repeat,
        "unit": "microseconds per call (best of repeat)",
        "messages": results,
        "loop_mix_4_encodes_4_decodes": {
            impl: {"cycle_us": us, "per_frame_us": us / 8} for impl, us in mix.items()
        },
    }


def table(report: dict[str, Any]) -> str:
    impls = ("firmware_proto", "struct", "cantools")
    lines = [
        "encode + decode per frame, us (encode / decode)",
        f"{'message':<16}" + "".join(f"{impl:>26}" for impl in impls),
    ]
    for name, rows in report["messages"].items():
        cells = "".join(
            f"{rows[i]['encode_decode_us']:>10.2f} ({rows[i]['encode_us']:5.2f} /"
            f"{rows[i]['decode_us']:6.2f})"
            for i in impls
        )
        lines.append(f"{name:<16}{cells}")
    mix = report["loop_mix_4_encodes_4_decodes"]
    lines.append(
        f"{'loop 4+4/frame':<16}"
        + "".join(f"{mix[i]['per_frame_us']:>10.2f} {'':15}" for i in impls)
    )
    lines.append(
        f"{'loop 4+4/cycle':<16}" + "".join(f"{mix[i]['cycle_us']:>10.2f} {'':15}" for i in impls)
    )
    codec_us, struct_us = mix["firmware_proto"]["per_frame_us"], mix["struct"]["per_frame_us"]
    lines.append(
        f"firmware_proto - struct = {codec_us - struct_us:+.2f} us per frame in the loop mix; "
        f"cantools is {mix['cantools']['per_frame_us'] / codec_us:.0f}x firmware_proto"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, default=DEFAULT_JSON, help="JSON output file")
    parser.add_argument("--number", type=int, default=20_000, help="calls per timing run")
    parser.add_argument("--repeat", type=int, default=7, help="timing runs (best is kept)")
    args = parser.parse_args(argv)
    report = measure(args.number, args.repeat)
    print(table(report))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
