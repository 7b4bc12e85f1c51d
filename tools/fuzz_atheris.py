"""Coverage-guided fuzzing (atheris, libFuzzer) of the codec's decode and the API's request
parser (a tool, not a test; the optional extra ``fuzz``: ``pip install -e '.[fuzz]'``).

Targets:

* ``codec``: the first two bytes pick an 11-bit id (half the time one of the protocol's), the
  rest is the payload; :meth:`firmware_proto.codec.Codec.decode` may only raise
  :class:`~firmware_proto.errors.ProtocolError`, and what it decodes must encode again and
  decode to the same message (reserved bits aside);
* ``api``: the input is one packet; :func:`mecanum_drive.api.protocol.parse_request` may only
  raise :class:`~mecanum_drive.api.protocol.RequestError`, and its error reply must be JSON
  that fits a packet.

Without a corpus directory among the arguments, ``out/atheris-TARGET/`` is used, seeded with
valid inputs (every frame of the protocol, encoded; every request type of docs/api.md): random
bytes alone seldom get past the CRC or the JSON decoder.  Any other exception is a finding:
libFuzzer writes the input to ``crash-<sha1>`` and stops; ``tools/fuzz atheris TARGET
crash-<sha1>`` runs that input again.  The arguments after the target go to libFuzzer
(``-runs=N``, ``-max_total_time=S``, ``-seed=N``, a corpus directory).
The codec's decoders are compiled from the DBC at start-up (``exec``): atheris instruments the
modules imported under :func:`atheris.instrument_imports` (the codec's Python, the schema, the
protocol), and each compiled decoder with :func:`atheris.instrument_func`.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

USAGE = "usage: tools/fuzz atheris {codec,api} [libFuzzer options] [corpus or crash file]"


def codec_target(
    instrument: Callable[[Callable[..., Any]], object] | None = None,
) -> Callable[[bytes], None]:
    """The ``codec`` target's one-input function.

    :param instrument: ``atheris.instrument_func``, for the decoders compiled at run time.
    """
    from firmware_proto.codec import default_codec
    from firmware_proto.errors import ProtocolError

    codec = default_codec()
    ids = [frame.frame_id(n) for frame in codec.frames for n in _nodes(frame)]
    if instrument is not None:
        # The decoders are compiled from the DBC at run time: instrumented one by one (a
        # private attribute, read by this harness only).
        for decoder in set(codec._decoders.values()):
            instrument(decoder)

    def one_input(data: bytes) -> None:
        if len(data) < 2:
            return
        pick = int.from_bytes(data[:2], "little")
        arbitration_id = ids[pick % len(ids)] if pick & 0x8000 else pick & 0x7FF
        try:
            message = codec.decode(arbitration_id, data[2:])
        except ProtocolError:
            return
        again = codec.decode(*codec.encode(message))
        if again != message:
            raise AssertionError(f"decode(encode({message!r})) gave {again!r}")

    return one_input


def _nodes(frame: Any) -> range | list[None]:
    return range(frame.node_id_max + 1) if frame.per_node else [None]


def api_target() -> Callable[[bytes], None]:
    """The ``api`` target's one-input function."""
    from mecanum_drive.api.protocol import (
        MAX_MESSAGE_BYTES,
        ParseContext,
        RequestError,
        Topic,
        encode,
        parse_request,
    )

    ctx = ParseContext(max_rate_hz=20.0, topics=frozenset(Topic))

    def one_input(data: bytes) -> None:
        try:
            parse_request(data, ctx)
        except RequestError as exc:
            if len(encode(exc.to_reply())) > MAX_MESSAGE_BYTES:
                raise AssertionError("error reply longer than a packet") from exc

    return one_input


def codec_seeds() -> Iterable[bytes]:
    """Valid frames of every message, as the ``codec`` target reads them."""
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

    codec = default_codec()
    ids = [frame.frame_id(n) for frame in codec.frames for n in _nodes(frame)]
    messages: list[Message] = [
        EStop(counter=1),
        BoardControl(node_id=None, action=BoardAction.ARM, counter=2),
        BoardControl(node_id=3, action=BoardAction.CLEAR_FAULTS, counter=3),
        WheelCommand(node_id=1, velocity_radps=-2.5, mode=CommandMode.VELOCITY, counter=4),
        WheelFeedback(2, -123456, 3.25, FeedbackFlags.ARMED, 5),
        WheelStatus(3, BoardState.FAULT, FaultFlags(1), 24.0, -1.5, 40.0, 1, 2, 7, 6),
        ImuYawRate(yaw_rate_radps=0.5, valid=True, counter=7),
    ]
    for message in messages:
        arbitration_id, data = codec.encode(message)
        yield (0x8000 | ids.index(arbitration_id)).to_bytes(2, "little") + data


def api_seeds() -> Iterable[bytes]:
    """One valid request of every type."""
    requests: list[dict[str, Any]] = [
        {"type": "hello", "id": 1, "api_version": 1, "client": "fuzz"},
        {"type": "set_twist", "id": "a", "vx": 0.1, "vy": -0.2, "wz": 0.3},
        {"type": "arm", "id": 2},
        {"type": "estop"},
        {"type": "reset_odometry", "id": 3, "x": 1.0, "y": 2.0, "theta": 0.5},
        {"type": "get_health", "id": None},
        {"type": "subscribe", "id": 4, "rate_hz": 10.0, "topics": ["odometry", "truth"]},
        {"type": "unsubscribe", "id": 5},
    ]
    return [json.dumps(r).encode() for r in requests]


def seeded_corpus(target: str) -> Path:
    """``out/atheris-TARGET/``, with the seeds written in where missing."""
    corpus = Path("out") / f"atheris-{target}"
    corpus.mkdir(parents=True, exist_ok=True)
    for seed in codec_seeds() if target == "codec" else api_seeds():
        (corpus / f"seed-{hashlib.sha1(seed).hexdigest()[:12]}").write_bytes(seed)
    return corpus


def main(argv: list[str]) -> int:
    """``tools/fuzz atheris TARGET [libFuzzer arguments]``."""
    if not argv or argv[0] not in ("codec", "api"):
        print(USAGE, file=sys.stderr)
        return 2
    try:
        import atheris  # type: ignore[import-untyped]
    except ImportError:
        print(
            "tools/fuzz atheris: atheris is not installed (pip install -e '.[fuzz]')",
            file=sys.stderr,
        )
        return 2
    target, rest = argv[0], argv[1:]
    # Imported here first: only what is imported under instrument_imports gets coverage.
    with atheris.instrument_imports():
        one_input = codec_target(atheris.instrument_func) if target == "codec" else api_target()
    if not any(not arg.startswith("-") for arg in rest):
        rest.append(str(seeded_corpus(target)))
    atheris.Setup([sys.argv[0], *rest], one_input)
    atheris.Fuzz()
    return 0
