"""The protocol's layout as read from the DBC: frames, ids, signals, and the rules they obey.

:func:`read_layout` turns a cantools database into plain, typed values (:class:`FrameInfo`,
:class:`SignalLayout`) and checks everything the codecs rely on, failing loud with a
:class:`~firmware_proto.errors.DatabaseError` that names the message and signal: standard ids,
Intel byte order, a byte-aligned 8-bit ``Crc`` and a ``Counter`` in every message, EStop at the
lowest id, no two frames on one id once node ids are added, and a one-to-one match between the
DBC's signals and :data:`~firmware_proto.fields.FIELD_SIGNALS`.

Per-node ids: a message whose attribute ``NodeIdAddressing`` is ``BasePlusNodeId`` is defined at
node 0 and board ``n`` sends or receives it on ``base_id + n``, ``n`` in 0..``NodeIdMax`` (a
database attribute).  The rule lives in the DBC as attributes, so nothing is written twice.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from firmware_proto.errors import DatabaseError, ValueRangeError
from firmware_proto.fields import (
    COUNTER_SIGNAL,
    CRC_SIGNAL,
    FIELD_SIGNALS,
    Binding,
    Bit,
    Choice,
    Flags,
    MessageType,
    NodeFromId,
    Raw,
    Scaled,
    Target,
)
from firmware_proto.messages import MESSAGE_TYPES

#: DBC attributes read here.
NODE_ADDRESSING_ATTRIBUTE = "NodeIdAddressing"
PER_NODE_ADDRESSING = "BasePlusNodeId"
NODE_ID_MAX_ATTRIBUTE = "NodeIdMax"
PROTOCOL_VERSION_ATTRIBUTE = "ProtocolVersion"

#: The highest 11-bit id.
SFF_MASK = 0x7FF


@dataclass(frozen=True, slots=True)
class SignalLayout:
    """One signal as the codec uses it: bit position, width, sign, scaling and raw range.

    :param start: least significant bit, counted from bit 0 of byte 0 (Intel order).
    :param raw_min: smallest valid raw value (the DBC minimum, as a raw value).
    :param raw_max: largest valid raw value (the DBC maximum, as a raw value).
    """

    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    raw_min: int
    raw_max: int
    unit: str

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1

    @property
    def natural_min(self) -> int:
        return -(1 << (self.length - 1)) if self.signed else 0

    @property
    def natural_max(self) -> int:
        return (1 << (self.length - 1)) - 1 if self.signed else (1 << self.length) - 1

    def physical(self, raw: int) -> float:
        """The physical value of a raw value."""
        return raw * self.scale + self.offset

    @property
    def physical_range(self) -> tuple[float, float]:
        """The smallest and largest physical value the signal carries: the DBC's minimum and
        maximum, as whole raw steps (what an encoder accepts, and what a sender saturates to)."""
        return self.physical(self.raw_min), self.physical(self.raw_max)


@dataclass(frozen=True, slots=True)
class FrameInfo:
    """One message as the DBC defines it.

    :param base_id: the id at node 0 (the only id when ``per_node`` is False).
    :param per_node: ``id = base_id + node_id`` for node ids 0..``node_id_max``.
    :param dlc: data length in bytes.
    :param cycle_time_s: the DBC's ``GenMsgCycleTime`` in s (None where unset).
    :param send_type: the DBC's ``GenMsgSendType`` (``Cyclic`` or ``CyclicIfActive``).
    :param crc_byte: index of the CRC byte in the payload.
    """

    name: str
    message_type: MessageType
    base_id: int
    per_node: bool
    node_id_max: int
    dlc: int
    cycle_time_s: float | None
    send_type: str | None
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    crc_byte: int
    comment: str | None

    def frame_id(self, node_id: int | None = None) -> int:
        """The frame id for ``node_id`` (required for per-node messages, else ignored).

        :raises ValueRangeError: missing or out-of-range node id.
        """
        if node_id is not None and (
            isinstance(node_id, bool)
            or not isinstance(node_id, int)
            or not 0 <= node_id <= self.node_id_max
        ):
            raise ValueRangeError(
                f"{self.name}: node_id got {node_id!r}, expected 0..{self.node_id_max}",
                field="node_id",
            )
        if not self.per_node:
            return self.base_id
        if node_id is None:
            raise ValueRangeError(
                f"{self.name}: node_id is required (id = 0x{self.base_id:03X} + node_id)",
                field="node_id",
            )
        return self.base_id + node_id

    @property
    def frame_ids(self) -> tuple[int, ...]:
        """Every id this message can use."""
        if self.per_node:
            return tuple(self.base_id + n for n in range(self.node_id_max + 1))
        return (self.base_id,)


@dataclass(frozen=True, slots=True)
class ProtocolLayout:
    """Everything the codecs need from the DBC.

    :param counter_modulus: values of the alive counter (16 for a 4-bit ``Counter``).
    :param ids: every frame id in use -> (frame, node id or None).
    """

    source: str
    node_id_max: int
    protocol_version: int
    counter_modulus: int
    frames: Mapping[str, FrameInfo]
    signals: Mapping[str, Mapping[str, SignalLayout]]
    ids: Mapping[int, tuple[FrameInfo, int | None]]


def read_layout(database: Any, source: str = "<database>") -> ProtocolLayout:
    """Read and check a loaded cantools database.

    :raises DatabaseError: the database breaks a rule the codecs rely on.
    """
    attributes = database.dbc.attributes if database.dbc is not None else {}
    node_id_max = _int_attribute(attributes, NODE_ID_MAX_ATTRIBUTE, source)
    protocol_version = _int_attribute(attributes, PROTOCOL_VERSION_ATTRIBUTE, source)
    names = {m.name for m in database.messages}
    if names != set(MESSAGE_TYPES):
        raise DatabaseError(
            f"{source}: messages {sorted(names)}, expected exactly {sorted(MESSAGE_TYPES)}"
        )
    frames: dict[str, FrameInfo] = {}
    signals: dict[str, dict[str, SignalLayout]] = {}
    ids: dict[int, tuple[FrameInfo, int | None]] = {}
    for db_message in database.messages:
        frame, layouts = _read_message(database, db_message, node_id_max, source)
        frames[frame.name] = frame
        signals[frame.name] = layouts
        nodes: list[int | None] = list(range(node_id_max + 1)) if frame.per_node else [None]
        for node_id in nodes:
            frame_id = frame.frame_id(node_id)
            if frame_id in ids:
                raise DatabaseError(
                    f"{source}: {frame.name} and {ids[frame_id][0].name} both use id "
                    f"0x{frame_id:03X}"
                )
            ids[frame_id] = (frame, node_id)
    counter_lengths = {layouts[COUNTER_SIGNAL].length for layouts in signals.values()}
    if len(counter_lengths) != 1:
        raise DatabaseError(f"{source}: Counter signals of different widths {counter_lengths}")
    if min(ids) != frames["EStop"].base_id:
        raise DatabaseError(f"{source}: EStop must have the lowest id (highest priority)")
    return ProtocolLayout(
        source=source,
        node_id_max=node_id_max,
        protocol_version=protocol_version,
        counter_modulus=1 << counter_lengths.pop(),
        frames=frames,
        signals=signals,
        ids=ids,
    )


def _read_message(
    database: Any, db_message: Any, node_id_max: int, source: str
) -> tuple[FrameInfo, dict[str, SignalLayout]]:
    name: str = db_message.name
    where = f"{source}: {name}"
    if db_message.is_extended_frame or not 0 <= db_message.frame_id <= SFF_MASK:
        raise DatabaseError(f"{where}: expected a standard 11-bit id")
    if not 0 < db_message.length <= 8:
        raise DatabaseError(f"{where}: DLC {db_message.length}, expected 1..8")
    if db_message.is_multiplexed() or db_message.is_container:
        raise DatabaseError(f"{where}: multiplexed or container messages are not supported")
    layouts = {signal.name: _read_signal(signal, where) for signal in db_message.signals}
    crc = layouts.get(CRC_SIGNAL)
    if crc is None or crc.length != 8 or crc.start % 8 or crc.signed:
        raise DatabaseError(f"{where}: expected an unsigned 8-bit, byte-aligned signal Crc")
    if COUNTER_SIGNAL not in layouts or layouts[COUNTER_SIGNAL].signed:
        raise DatabaseError(f"{where}: expected an unsigned signal Counter")
    attributes = db_message.dbc.attributes if db_message.dbc is not None else {}
    addressing = _enum_attribute(database, attributes, NODE_ADDRESSING_ATTRIBUTE, where)
    per_node = addressing == PER_NODE_ADDRESSING
    if per_node and db_message.frame_id + node_id_max > SFF_MASK:
        raise DatabaseError(f"{where}: base id + NodeIdMax exceeds 0x7FF")
    cls = MESSAGE_TYPES[name]
    bindings = FIELD_SIGNALS[cls]
    fields = [f.name for f in dataclasses.fields(cls)]
    if list(bindings) != fields:
        raise DatabaseError(f"{where}: field table {list(bindings)} != fields {fields}")
    if any(isinstance(b, NodeFromId) for b in bindings.values()) != per_node:
        raise DatabaseError(
            f"{where}: {NODE_ADDRESSING_ATTRIBUTE} must be {PER_NODE_ADDRESSING} exactly "
            "when the node id is carried by the frame id"
        )
    bound = [CRC_SIGNAL]
    for field, binding in bindings.items():
        bound.extend(_check_binding(field, binding, layouts, db_message, where))
    if sorted(bound) != sorted(layouts):
        raise DatabaseError(
            f"{where}: signals {sorted(layouts)} are not bound one to one by "
            f"FIELD_SIGNALS ({sorted(bound)})"
        )
    cycle_ms = db_message.cycle_time
    frame = FrameInfo(
        name=name,
        message_type=cls,
        base_id=db_message.frame_id,
        per_node=per_node,
        node_id_max=node_id_max,
        dlc=db_message.length,
        cycle_time_s=cycle_ms / 1000.0 if cycle_ms else None,
        send_type=db_message.send_type,
        senders=tuple(db_message.senders),
        receivers=tuple(sorted({r for s in db_message.signals for r in s.receivers})),
        crc_byte=crc.start // 8,
        comment=db_message.comment,
    )
    return frame, layouts


def _int_attribute(attributes: Mapping[str, Any], name: str, where: str) -> int:
    attribute = attributes.get(name)
    if attribute is None or not isinstance(attribute.value, int):
        raise DatabaseError(f"{where}: database attribute {name} (an integer) is missing")
    value: int = attribute.value
    return value


def _enum_attribute(database: Any, attributes: Mapping[str, Any], name: str, where: str) -> str:
    definition = database.dbc.attribute_definitions.get(name)
    if definition is None or not definition.choices:
        raise DatabaseError(f"{where}: attribute definition {name} (an ENUM) is missing")
    attribute = attributes.get(name)
    if attribute is None:
        default: str = definition.default_value
        return default
    value = attribute.value
    choice: str = definition.choices[value] if isinstance(value, int) else str(value)
    return choice


def _raw_bound(physical: float, scale: float, offset: float, *, upper: bool) -> int:
    raw = (physical - offset) / scale
    nearest = round(raw)
    if math.isclose(raw, nearest, rel_tol=0.0, abs_tol=1e-6):
        return nearest
    return math.floor(raw) if upper else math.ceil(raw)


def _read_signal(signal: Any, where: str) -> SignalLayout:
    if signal.byte_order != "little_endian":
        raise DatabaseError(f"{where}.{signal.name}: expected little-endian (Intel) byte order")
    if signal.is_float or signal.is_multiplexer or signal.multiplexer_ids:
        raise DatabaseError(f"{where}.{signal.name}: float or multiplexed signals unsupported")
    scale, offset = float(signal.scale), float(signal.offset)
    if not scale > 0.0:
        raise DatabaseError(f"{where}.{signal.name}: scale must be positive")
    length: int = signal.length
    signed: bool = signal.is_signed
    natural_min = -(1 << (length - 1)) if signed else 0
    natural_max = (1 << (length - 1)) - 1 if signed else (1 << length) - 1
    raw_min, raw_max = natural_min, natural_max
    if signal.minimum is not None:
        raw_min = max(raw_min, _raw_bound(signal.minimum, scale, offset, upper=False))
    if signal.maximum is not None:
        raw_max = min(raw_max, _raw_bound(signal.maximum, scale, offset, upper=True))
    if raw_min > raw_max:
        raise DatabaseError(f"{where}.{signal.name}: empty range")
    return SignalLayout(
        name=signal.name,
        start=signal.start,
        length=length,
        signed=signed,
        scale=scale,
        offset=offset,
        raw_min=raw_min,
        raw_max=raw_max,
        unit=signal.unit or "",
    )


def _check_binding(
    field: str,
    binding: Binding,
    layouts: Mapping[str, SignalLayout],
    db_message: Any,
    where: str,
) -> list[str]:
    """Check one table entry against the DBC; return the signals it binds."""

    def layout(signal: str) -> SignalLayout:
        if signal not in layouts:
            raise DatabaseError(f"{where}: field {field} needs signal {signal}, not in the DBC")
        return layouts[signal]

    def one_bit(signal: str) -> None:
        lay = layout(signal)
        if lay.length != 1 or lay.signed:
            raise DatabaseError(f"{where}.{signal}: expected an unsigned 1-bit signal")

    if isinstance(binding, Raw):
        lay = layout(binding.signal)
        if lay.scale != 1.0 or lay.offset != 0.0:
            raise DatabaseError(f"{where}.{binding.signal}: an integer field needs scale 1")
        return [binding.signal]
    if isinstance(binding, Scaled):
        layout(binding.signal)
        return [binding.signal]
    if isinstance(binding, Choice):
        lay = layout(binding.signal)
        choices = db_message.get_signal_by_name(binding.signal).choices or {}
        table = {str(name): int(value) for value, name in choices.items()}
        values = {m.name: int(m.value) for m in binding.enum}
        if table != values:
            raise DatabaseError(
                f"{where}.{binding.signal}: value table {table} differs from "
                f"{binding.enum.__name__} {values}"
            )
        if lay.scale != 1.0 or lay.offset != 0.0:
            raise DatabaseError(f"{where}.{binding.signal}: an enum signal needs scale 1")
        if not all(lay.natural_min <= v <= lay.natural_max for v in values.values()):
            raise DatabaseError(f"{where}.{binding.signal}: a value does not fit the signal")
        return [binding.signal]
    if isinstance(binding, Flags):
        names = {str(m.name) for m in binding.flags}
        if set(binding.signals) != names:
            raise DatabaseError(f"{where}: {field} maps {sorted(binding.signals)}, not {names}")
        for signal in binding.signals.values():
            one_bit(signal)
        return list(binding.signals.values())
    if isinstance(binding, Bit):
        one_bit(binding.signal)
        return [binding.signal]
    if isinstance(binding, Target):
        one_bit(binding.all_signal)
        lay = layout(binding.node_signal)
        if lay.signed or lay.scale != 1.0 or lay.offset != 0.0:
            raise DatabaseError(f"{where}.{binding.node_signal}: expected an unsigned integer")
        return [binding.node_signal, binding.all_signal]
    if isinstance(binding, NodeFromId):
        return []
    raise AssertionError(binding)
