"""Compiles one message's encoder and decoder from its DBC layout into fast Python.

The generated functions are straight-line Python with the DBC's numbers as literals (ids,
shifts, masks, ranges, scales): no loop over signals, no dict per frame, enums and flags by
table lookup, and the CRC fed two bytes at a time from the payload integer with a 64 Ki-entry
table, starting from the register the data id leaves (precomputed per frame id).  It is
compiled with :func:`exec`, the technique :mod:`dataclasses` uses for ``__init__``;
:attr:`CompiledMessage.source` keeps the text for inspection (``Codec.source``).  Only numbers
from :mod:`firmware_proto.layout` and names from :mod:`firmware_proto.fields` reach the source.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Any, TypeAlias

from firmware_proto import crc as _crc
from firmware_proto.errors import CrcError, FrameLengthError, ProtocolError, ValueRangeError
from firmware_proto.fields import (
    CRC_SIGNAL,
    FIELD_SIGNALS,
    Binding,
    Bit,
    Choice,
    Flags,
    NodeFromId,
    Raw,
    Scaled,
    Target,
)
from firmware_proto.layout import FrameInfo, SignalLayout
from firmware_proto.messages import Message

Encoder: TypeAlias = Callable[[Any], tuple[int, bytes]]
Decoder: TypeAlias = Callable[[bytes], Message]


@dataclass(frozen=True, slots=True)
class CompiledMessage:
    """One message's compiled functions.

    :param encode: ``message -> (arbitration_id, payload)``.
    :param decoders: ``frame id -> (payload -> message)``, one per id the message uses.
    :param source: the generated Python source.
    """

    encode: Encoder
    decoders: Mapping[int, Decoder]
    source: str


def compile_message(
    frame: FrameInfo, layouts: Mapping[str, SignalLayout], node_id_max: int
) -> CompiledMessage:
    """Generate, compile and instantiate the encoder and the per-id decoders of ``frame``."""
    gen = _Generator(frame, layouts, node_id_max)
    source = gen.source()
    namespace = gen.namespace()
    exec(compile(source, f"<firmware_proto codec: {frame.name}>", "exec"), namespace)
    make_decoder = namespace["make_decoder"]
    nodes: list[int | None] = list(range(node_id_max + 1)) if frame.per_node else [None]
    decoders: dict[int, Decoder] = {}
    for node_id in nodes:
        frame_id = frame.frame_id(node_id)
        decoders[frame_id] = make_decoder(node_id, frame_id, _crc.data_id_register(frame_id))
    return CompiledMessage(encode=namespace["encode"], decoders=decoders, source=source)


# --------------------------------------------------------------------------------------------
# Errors raised by the generated code (off the hot path)
# --------------------------------------------------------------------------------------------


def _length_error(name: str, frame_id: int, expected: int, data: bytes) -> FrameLengthError:
    return FrameLengthError(
        f"{name} (0x{frame_id:03X}): got {len(data)} data bytes, expected {expected}",
        arbitration_id=frame_id,
        expected=expected,
        actual=len(data),
    )


def _crc_error(name: str, frame_id: int, expected: int, actual: int) -> CrcError:
    return CrcError(
        f"{name} (0x{frame_id:03X}): CRC byte 0x{actual:02X}, expected 0x{expected:02X}",
        arbitration_id=frame_id,
        expected=expected,
        actual=actual,
    )


def _decode_range_error(
    name: str, frame_id: int, signal: str, raw: int, allowed: str
) -> ValueRangeError:
    return ValueRangeError(
        f"{name} (0x{frame_id:03X}): signal {signal} raw value {raw} is undefined "
        f"(expected {allowed})",
        arbitration_id=frame_id,
        field=signal,
    )


def _encode_range_error(name: str, field: str, value: object, allowed: str) -> ValueRangeError:
    return ValueRangeError(f"{name}: {field} got {value!r}, expected {allowed}", field=field)


def _encode_type_error(name: str, message: object, exc: Exception) -> ValueRangeError:
    return ValueRangeError(f"{name}: cannot encode {message!r}: {exc}")


def _signed_term(value: float) -> str:
    """``+ 40.0`` or ``- 40.0``: a constant term for generated source."""
    return f"- {-value!r}" if value < 0 else f"+ {value!r}"


# --------------------------------------------------------------------------------------------
# Code generation
# --------------------------------------------------------------------------------------------


class _Generator:
    """Writes one message's encoder and decoder factory as Python source."""

    def __init__(
        self, frame: FrameInfo, layouts: Mapping[str, SignalLayout], node_id_max: int
    ) -> None:
        self.frame = frame
        self.layouts = layouts
        self.node_id_max = node_id_max
        self.bits = frame.dlc * 8
        self.constants: dict[str, object] = {}

    def namespace(self) -> dict[str, Any]:
        return {
            "__builtins__": __builtins__,
            "_T8": _crc.TABLE,
            "_T16": _crc.pair_table(),
            "_cls": self.frame.message_type,
            "_length_error": _length_error,
            "_crc_error": _crc_error,
            "_decode_range_error": _decode_range_error,
            "_encode_range_error": _encode_range_error,
            "_encode_type_error": _encode_type_error,
            "_ProtocolError": ProtocolError,
            **self.constants,
        }

    def constant(self, prefix: str, value: object) -> str:
        name = f"_{prefix}{len(self.constants)}"
        self.constants[name] = value
        return name

    # -- bit-level helpers

    def extract(self, lay: SignalLayout, target: str = "r") -> list[str]:
        """Lines that put the signal's raw value (sign-extended) into ``target``."""
        expr = f"(p >> {lay.start})" if lay.start else "p"
        if lay.start + lay.length < self.bits:
            expr = f"{expr} & 0x{lay.mask:X}"
        lines = [f"{target} = {expr}"]
        if lay.signed:
            lines += [
                f"if {target} > {lay.natural_max}:",
                f"    {target} -= {1 << lay.length}",
            ]
        return lines

    def check_decoded_range(self, lay: SignalLayout, target: str = "r") -> list[str]:
        if (lay.raw_min, lay.raw_max) == (lay.natural_min, lay.natural_max):
            return []
        allowed = f"{lay.raw_min}..{lay.raw_max}"
        return [
            f"if not {lay.raw_min} <= {target} <= {lay.raw_max}:",
            f"    raise _decode_range_error({self.frame.name!r}, frame_id, {lay.name!r}, "
            f"{target}, {allowed!r})",
        ]

    def place(self, lay: SignalLayout, value: str) -> str:
        if lay.signed:
            value = f"({value} & 0x{lay.mask:X})"
        return f"p |= {value} << {lay.start}" if lay.start else f"p |= {value}"

    def crc_lines(self, register: str) -> list[str]:
        """Lines computing ``c``, the CRC, from the payload integer ``p`` and ``register``."""
        order = [i for i in range(self.frame.dlc) if i != self.frame.crc_byte]
        lines: list[str] = []
        current = register
        i = 0
        while i < len(order):
            byte = order[i]
            paired = i + 1 < len(order) and order[i + 1] == byte + 1
            width = 16 if paired else 8
            chunk = f"p >> {byte * 8}" if byte else "p"
            if (byte * 8) + width < self.bits:
                chunk = f"({chunk}) & 0x{(1 << width) - 1:X}"
            table = "_T16" if paired else "_T8"
            lines.append(f"c = {table}[({chunk}) ^ {current}]")
            current = "c"
            i += 2 if paired else 1
        if not lines:
            lines.append(f"c = {register}")
        lines.append(f"c ^= 0x{_crc.XOROUT:02X}")
        return lines

    # -- per field

    def encode_field(self, field: str, binding: Binding) -> list[str]:
        name = self.frame.name
        if isinstance(binding, NodeFromId):
            return [
                f"node_id = m.{field}",
                f"if not 0 <= node_id <= {self.node_id_max} or node_id.__class__ is bool:",
                f"    raise _encode_range_error({name!r}, {field!r}, node_id, "
                f"'0..{self.node_id_max}')",
            ]
        if isinstance(binding, Raw):
            lay = self.layouts[binding.signal]
            return [
                f"v = m.{field}",
                f"if not {lay.raw_min} <= v <= {lay.raw_max}:",
                f"    raise _encode_range_error({name!r}, {field!r}, v, "
                f"'an integer {lay.raw_min}..{lay.raw_max}')",
                self.place(lay, "v"),
            ]
        if isinstance(binding, Scaled):
            lay = self.layouts[binding.signal]
            # firmware_proto.rounding.scaled_to_raw, inlined: (v - offset) / scale in double
            # precision, as the generated C computes it, then a tie away from zero (C round()).
            value = "v"
            if lay.offset:
                value = f"({value} - {lay.offset!r})"
            if lay.scale != 1.0:
                value = f"{value} / {lay.scale!r}"
            lo, hi = lay.physical(lay.raw_min), lay.physical(lay.raw_max)
            allowed = f"{lo:g}..{hi:g} {lay.unit} (LSB {lay.scale:g})"
            return [
                f"v = m.{field}",
                "try:",
                f"    x = {value}",
                "    r = int(x)",  # truncates; ValueError for NaN, OverflowError for inf
                "except (ValueError, OverflowError):",
                f"    raise _encode_range_error({name!r}, {field!r}, v, {allowed!r}) from None",
                "x -= r",  # exact: the fraction of a double is a double
                "if x >= 0.5:",
                "    r += 1",
                "elif x <= -0.5:",
                "    r -= 1",
                f"if not {lay.raw_min} <= r <= {lay.raw_max}:",
                f"    raise _encode_range_error({name!r}, {field!r}, v, {allowed!r})",
                self.place(lay, "r"),
            ]
        if isinstance(binding, Choice):
            lay = self.layouts[binding.signal]
            table: dict[int, int] = {int(m): int(m) << lay.start for m in binding.enum}
            const = self.constant("E", table)
            allowed = ", ".join(m.name for m in binding.enum)
            return [
                f"r = {const}.get(m.{field})",
                "if r is None:",
                f"    raise _encode_range_error({name!r}, {field!r}, m.{field}, {allowed!r})",
                "p |= r",
            ]
        if isinstance(binding, Flags):
            members = list(binding.flags)
            wire_bits: dict[int, int] = {}
            for combo in range(1 << len(members)):
                flag_value, bits = 0, 0
                for i, member in enumerate(members):
                    if combo >> i & 1:
                        flag_value |= int(member)
                        bits |= 1 << self.layouts[binding.signals[str(member.name)]].start
                wire_bits[flag_value] = bits
            const = self.constant("F", wire_bits)
            allowed = f"a combination of {binding.flags.__name__} members"
            return [
                f"r = {const}.get(m.{field})",
                "if r is None:",
                f"    raise _encode_range_error({name!r}, {field!r}, m.{field}, {allowed!r})",
                "p |= r",
            ]
        if isinstance(binding, Bit):
            lay = self.layouts[binding.signal]
            return [f"if m.{field}:", f"    p |= {1 << lay.start}"]
        if isinstance(binding, Target):
            node = self.layouts[binding.node_signal]
            every = self.layouts[binding.all_signal]
            top = min(node.raw_max, self.node_id_max)
            return [
                f"v = m.{field}",
                "if v is None:",
                f"    p |= {1 << every.start}",
                "else:",
                f"    if not 0 <= v <= {top} or v.__class__ is bool:",
                f"        raise _encode_range_error({name!r}, {field!r}, v, "
                f"'0..{top} or None (all boards)')",
                "    " + self.place(node, "v"),
            ]
        raise AssertionError(binding)

    def decode_field(self, field: str, binding: Binding) -> tuple[list[str], str]:
        """Lines that compute a field into a local, and the local's name."""
        local = f"f_{field}"
        if isinstance(binding, NodeFromId):
            return [], "node_id"
        if isinstance(binding, Raw):
            lay = self.layouts[binding.signal]
            return self.extract(lay, local) + self.check_decoded_range(lay, local), local
        if isinstance(binding, Scaled):
            lay = self.layouts[binding.signal]
            lines = self.extract(lay) + self.check_decoded_range(lay)
            inverse = round(1.0 / lay.scale)
            if math.isclose(inverse * lay.scale, 1.0, rel_tol=1e-12):
                # raw / 1000 is the double nearest to the decimal value; raw * 0.001 may not be.
                value = f"r / {inverse}" if inverse != 1 else "r"
            else:
                value = f"r * {lay.scale!r}"
            if lay.offset:
                value = f"{value} {_signed_term(lay.offset)}"
            elif value == "r":
                value = "float(r)"
            return [*lines, f"{local} = {value}"], local
        if isinstance(binding, Choice):
            lay = self.layouts[binding.signal]
            by_raw: list[IntEnum | None] = [None] * (1 << lay.length)
            for member in binding.enum:
                by_raw[int(member)] = member
            const = self.constant("D", tuple(by_raw))
            allowed = ", ".join(f"{int(m)} ({m.name})" for m in binding.enum)
            return [
                *self.extract(lay),
                f"{local} = {const}[r]",
                f"if {local} is None:",
                f"    raise _decode_range_error({self.frame.name!r}, frame_id, "
                f"{lay.name!r}, r, {allowed!r})",
            ], local
        if isinstance(binding, Flags):
            starts = {
                flag: self.layouts[binding.signals[str(flag.name)]].start for flag in binding.flags
            }
            low, high = min(starts.values()), max(starts.values())
            decoded: list[IntFlag] = []
            for raw in range(1 << (high - low + 1)):
                combo = binding.flags(0)
                for flag, start in starts.items():
                    if raw >> (start - low) & 1:
                        combo |= flag
                decoded.append(combo)
            const = self.constant("G", tuple(decoded))
            span = SignalLayout("", low, high - low + 1, False, 1.0, 0.0, 0, 0, "")
            return [*self.extract(span), f"{local} = {const}[r]"], local
        if isinstance(binding, Bit):
            lay = self.layouts[binding.signal]
            return [f"{local} = (p >> {lay.start}) & 1 == 1"], local
        if isinstance(binding, Target):
            node = self.layouts[binding.node_signal]
            every = self.layouts[binding.all_signal]
            top = min(node.raw_max, self.node_id_max)
            lines = [
                *self.extract(node),
                f"if (p >> {every.start}) & 1:",
                "    if r:",
                f"        raise _decode_range_error({self.frame.name!r}, frame_id, "
                f"{node.name!r}, r, '0 when {every.name} = 1')",
                f"    {local} = None",
            ]
            if top < node.natural_max:
                lines += [
                    f"elif r > {top}:",
                    f"    raise _decode_range_error({self.frame.name!r}, frame_id, "
                    f"{node.name!r}, r, '0..{top}')",
                ]
            lines += ["else:", f"    {local} = r"]
            return lines, local
        raise AssertionError(binding)

    # -- whole functions

    def source(self) -> str:
        frame = self.frame
        bindings = FIELD_SIGNALS[frame.message_type]
        crc = self.layouts[CRC_SIGNAL]
        per_node = frame.per_node
        if per_node:
            registers = tuple(
                _crc.data_id_register(frame.base_id + n) for n in range(self.node_id_max + 1)
            )
            register = f"{self.constant('C', registers)}[node_id]"
            frame_id = f"{frame.base_id} + node_id"
        else:
            register = str(_crc.data_id_register(frame.base_id))
            frame_id = str(frame.base_id)

        body: list[str] = ["p = 0"]
        for field, binding in bindings.items():
            body += self.encode_field(field, binding)
        body += self.crc_lines(register)
        crc_shift = f" << {crc.start}" if crc.start else ""
        body.append(f'return {frame_id}, (p | c{crc_shift}).to_bytes({frame.dlc}, "little")')
        encode = [
            "def encode(m):",
            f'    """Encode a {frame.name} (generated from the DBC)."""',
            "    try:",
            *(f"        {line}" for line in body),
            "    except _ProtocolError:",
            "        raise",
            "    except TypeError as exc:",
            f"        raise _encode_type_error({frame.name!r}, m, exc) from exc",
        ]

        dec: list[str] = [
            f"if len(data) != {frame.dlc}:",
            f"    raise _length_error({frame.name!r}, frame_id, {frame.dlc}, data)",
            'p = int.from_bytes(data, "little")',
            *self.crc_lines("register"),
            *self.extract(crc, "received"),
            "if received != c:",
            f"    raise _crc_error({frame.name!r}, frame_id, c, received)",
        ]
        args: list[str] = []
        for field, binding in bindings.items():
            lines, local = self.decode_field(field, binding)
            dec += lines
            args.append(local)
        dec.append(f"return _cls({', '.join(args)})")
        decoder = [
            "def make_decoder(node_id, frame_id, register):",
            "    def decode(data):",
            f'        """Decode a {frame.name} frame (generated from the DBC)."""',
            *(f"        {line}" for line in dec),
            "    return decode",
        ]
        return "\n".join([*encode, "", "", *decoder, ""])
