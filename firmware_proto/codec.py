"""The CAN codec: protocol messages to ``(arbitration_id, payload)`` and back, built from the DBC.

The DBC is parsed once, with cantools, when a :class:`Codec` is built
(:mod:`firmware_proto.layout` reads and checks it).  Every id, DLC, bit position, width, sign,
scale, offset and range comes from it; the only table written in Python is
:data:`~firmware_proto.fields.FIELD_SIGNALS`, which names the signal behind each field.  From
both, :mod:`firmware_proto.compiler` generates a straight-line encoder and decoder per message:
cantools' generic ``encode_message``/``decode_message`` cost tens of microseconds a frame, and
the control loop encodes four and decodes four frames per cycle at up to 1 kHz
(``tools/bench_codec.py`` measures both against a hand-written ``struct`` codec).

Frame checks follow README "Frame checks": known id, exact DLC, then the CRC-8 SAE J1850 over
the data id (frame id, 2 bytes little-endian) and every payload byte except the CRC byte, then
value ranges.  :meth:`Codec.decode` raises only :mod:`firmware_proto.errors` types, whatever
the input.  The alive counter is returned, not judged: that needs state
(:mod:`firmware_proto.counter`).  Reserved bits are sent as 0 and ignored on receipt.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from firmware_proto.compiler import Decoder, Encoder, compile_message
from firmware_proto.errors import (
    DatabaseError,
    FrameLengthError,
    ProtocolError,
    UnknownFrameError,
)
from firmware_proto.fields import (
    FIELD_SIGNALS,
    Bit,
    Choice,
    Flags,
    MessageType,
    Raw,
    Scaled,
    Target,
)
from firmware_proto.layout import SFF_MASK, FrameInfo, SignalLayout, read_layout
from firmware_proto.messages import Message

#: The packaged DBC, the single source of truth.
DEFAULT_DBC = Path(__file__).with_name("mecanum.dbc")

#: The node that sends the frames a host receives by default (:meth:`Codec.receive_filters`).
WHEEL_BOARD_NODE = "WheelBoard"


class Codec:
    """Encodes and decodes the protocol's messages, compiled from a cantools database.

    A codec holds no state once built: one instance can be shared by every thread.

    :param database: a loaded ``cantools.database.can.Database`` (see :meth:`from_dbc`).
    :param source: where it came from, for error messages.
    :raises DatabaseError: the database breaks a rule the codec relies on.
    """

    def __init__(self, database: Any, *, source: str = "<database>") -> None:
        layout = read_layout(database, source)
        self._database = database
        self._layout = layout
        self.node_id_max: int = layout.node_id_max
        """The largest node id (DBC attribute ``NodeIdMax``)."""
        self.protocol_version: int = layout.protocol_version
        """The protocol version (DBC attribute ``ProtocolVersion``)."""
        self.counter_modulus: int = layout.counter_modulus
        """Values of the alive counter (16 for the DBC's 4-bit ``Counter``)."""
        self._frames = dict(layout.frames)
        self._by_id = dict(layout.ids)
        self._sources: dict[str, str] = {}
        self._encoders: dict[type, Encoder] = {}
        self._decoders: dict[int, Decoder] = {}
        for frame in self._frames.values():
            compiled = compile_message(frame, layout.signals[frame.name], self.node_id_max)
            self._sources[frame.name] = compiled.source
            self._encoders[frame.message_type] = compiled.encode
            self._decoders.update(compiled.decoders)

    @classmethod
    def from_dbc(cls, path: str | Path | None = None) -> Codec:
        """Load a DBC file with cantools (strict) and compile a codec from it.

        :param path: the DBC file; default the packaged ``mecanum.dbc``.
        :raises DatabaseError: the file cannot be read or parsed, or breaks a codec rule.
        """
        import cantools

        file = Path(path) if path is not None else DEFAULT_DBC
        try:
            database = cantools.database.load_file(str(file), database_format="dbc", strict=True)
        except Exception as exc:  # OSError, or cantools' parse and strict-mode errors
            raise DatabaseError(f"{file}: cannot load: {exc}") from exc
        return cls(database, source=str(file))

    # ---------------------------------------------------------------- description

    @property
    def database(self) -> Any:
        """The cantools database the codec was compiled from."""
        return self._database

    @property
    def frames(self) -> tuple[FrameInfo, ...]:
        """Every message, in DBC order."""
        return tuple(self._frames.values())

    def frame_info(self, message: MessageType | str) -> FrameInfo:
        """The DBC's description of a message class or DBC message name.

        :raises UnknownFrameError: no such message.
        """
        name = message if isinstance(message, str) else getattr(message, "__name__", "")
        try:
            return self._frames[name]
        except KeyError:
            raise UnknownFrameError(
                f"no message {message!r}; expected one of {', '.join(self._frames)}"
            ) from None

    def signal_layouts(self, message: MessageType | str) -> Mapping[str, SignalLayout]:
        """The signals of a message by DBC name, as read from the DBC."""
        return dict(self._layout.signals[self.frame_info(message).name])

    def field_range(self, message: MessageType | str, field: str) -> tuple[float, float]:
        """The range of a numeric field, from the DBC signal that carries it, in the field's
        units: the smallest and largest value :meth:`encode` accepts, and what a sender
        saturates a reading to (``field_range(WheelFeedback, "velocity_radps")`` is
        ``(-32.767, 32.767)``).

        :param field: a field carried as a number (``velocity_radps``, ``bus_voltage_v``, ...).
        :raises UnknownFrameError: no such message.
        :raises KeyError: the message has no numeric field of that name.
        """
        info = self.frame_info(message)
        bindings = FIELD_SIGNALS[info.message_type]
        binding = bindings.get(field)
        if not isinstance(binding, Raw | Scaled):
            numeric = [name for name, b in bindings.items() if isinstance(b, Raw | Scaled)]
            raise KeyError(
                f"{info.name} has no numeric field {field!r}; expected one of {', '.join(numeric)}"
            )
        return self._layout.signals[info.name][binding.signal].physical_range

    def frame_id(self, message: MessageType | str, node_id: int | None = None) -> int:
        """The arbitration id of a message for a node.

        ``node_id`` is required for per-node messages (``id = base_id + node_id``); for a
        message with a fixed id (EStop, BoardControl, ImuYawRate) it may be given and does not
        change the id.

        :raises UnknownFrameError: no such message.
        :raises ValueRangeError: missing or out-of-range node id.
        """
        return self.frame_info(message).frame_id(node_id)

    def identify(self, arbitration_id: int) -> tuple[FrameInfo, int | None]:
        """The message an arbitration id belongs to, and the node id it carries (or None).

        :raises UnknownFrameError: the id is not used by the protocol.
        """
        try:
            return self._by_id[arbitration_id]
        except (KeyError, TypeError):
            raise _unknown_id(arbitration_id) from None

    def receive_filters(
        self,
        node_ids: Iterable[int],
        messages: Iterable[MessageType | str] | None = None,
    ) -> list[dict[str, int | bool]]:
        """Kernel acceptance filters (python-can ``can_filters``) for exactly these frames.

        :param node_ids: the boards to listen to.
        :param messages: the messages to accept; default every message a WheelBoard sends
            (what a host receives).  Fixed-id messages are accepted once, whatever the nodes.
        :returns: ``{"can_id", "can_mask", "extended": False}`` dicts; aligned runs of ids are
            merged into one masked filter, and no id outside the requested set passes.
        """
        nodes = list(node_ids)
        if messages is None:
            frames = [f for f in self._frames.values() if WHEEL_BOARD_NODE in f.senders]
        else:
            frames = [self.frame_info(m) for m in messages]
        ids: set[int] = set()
        for frame in frames:
            if frame.per_node:
                ids.update(frame.frame_id(n) for n in nodes)
            else:
                ids.add(frame.base_id)
        return [
            {"can_id": can_id, "can_mask": mask, "extended": False}
            for can_id, mask in _aligned_blocks(ids)
        ]

    def source(self, message: MessageType | str) -> str:
        """The Python source compiled for a message's encoder and decoder."""
        return self._sources[self.frame_info(message).name]

    # ---------------------------------------------------------------- encode / decode

    def encode(self, message: Message) -> tuple[int, bytes]:
        """A message as ``(arbitration_id, payload)``, CRC included.

        :raises ValueRangeError: a field cannot be encoded (range, NaN, type, node id).
        :raises UnknownFrameError: not a protocol message.
        """
        try:
            encoder = self._encoders[message.__class__]
        except KeyError:
            raise UnknownFrameError(f"cannot encode {message!r}: not a protocol message") from None
        return encoder(message)

    def decode(self, arbitration_id: int, data: bytes) -> Message:
        """The message in a received standard (11-bit) frame.

        Checks, in order: known id, exact DLC, CRC, value ranges.  The alive counter is
        returned as is (see :mod:`firmware_proto.counter`); reserved bits are ignored.

        :raises UnknownFrameError: the id is not used by the protocol.
        :raises FrameLengthError: the length differs from the DLC.
        :raises CrcError: the CRC byte is wrong.
        :raises ValueRangeError: a raw value is undefined or outside its range.
        """
        try:
            decoder = self._decoders[arbitration_id]
        except (KeyError, TypeError):
            raise _unknown_id(arbitration_id) from None
        try:
            return decoder(data)
        except ProtocolError:
            raise
        except (TypeError, ValueError, IndexError) as exc:  # not bytes-like
            raise FrameLengthError(
                f"0x{arbitration_id:03X}: cannot decode {type(data).__name__} data: {exc}",
                arbitration_id=arbitration_id,
            ) from exc

    def to_signals(self, message: Message) -> dict[str, float | int]:
        """The DBC signal values of a message (physical, enums as numbers), without ``Crc``.

        Computed from the field table alone, independently of the compiled encoder, so that
        cantools can encode the same message as a cross-check (``tools/gen-protocol``).
        """
        out: dict[str, float | int] = {}
        for field, binding in FIELD_SIGNALS[type(message)].items():
            value = getattr(message, field)
            if isinstance(binding, Raw | Scaled):
                out[binding.signal] = value
            elif isinstance(binding, Choice):
                out[binding.signal] = int(value)
            elif isinstance(binding, Flags):
                for member_name, signal in binding.signals.items():
                    out[signal] = int(binding.flags[member_name] in value)
            elif isinstance(binding, Bit):
                out[binding.signal] = int(bool(value))
            elif isinstance(binding, Target):
                out[binding.node_signal] = 0 if value is None else value
                out[binding.all_signal] = int(value is None)
        return out


@functools.cache
def default_codec() -> Codec:
    """The codec of the packaged DBC, built once per process."""
    return Codec.from_dbc()


def _unknown_id(arbitration_id: object) -> UnknownFrameError:
    if isinstance(arbitration_id, int):
        return UnknownFrameError(
            f"no message with arbitration id 0x{arbitration_id:03X}",
            arbitration_id=arbitration_id,
        )
    return UnknownFrameError(f"arbitration id {arbitration_id!r} is not an integer")


def _aligned_blocks(ids: Iterable[int]) -> list[tuple[int, int]]:
    """Cover a set of 11-bit ids exactly with aligned power-of-two blocks: (id, mask) pairs."""
    wanted = set(ids)
    blocks: list[tuple[int, int]] = []
    for can_id in sorted(wanted):
        if any(can_id & mask == base for base, mask in blocks):
            continue
        size = 1
        while (
            can_id % (size * 2) == 0
            and size * 2 <= SFF_MASK + 1
            and all(i in wanted for i in range(can_id, can_id + size * 2))
        ):
            size *= 2
        blocks.append((can_id, SFF_MASK & ~(size - 1)))
    return blocks
