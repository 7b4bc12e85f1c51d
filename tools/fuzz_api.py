"""Seeded fuzzing of the daemon's socket API (a tool, not a test).

The daemon runs in this process as ``mecanum-drive run --simulate`` runs it (the simulated
boards on python-can's ``virtual`` bus, the CAN port's reader thread, the control loop, the
API server's thread on a socket in a temporary directory), with ``daemon.client_rate_hz`` and
``client_burst`` raised so that no request is dropped by the rate limit (every packet gets a
reply, so every reply can be checked).  ``--clients`` connections send, in turn, one packet
each and read its reply (events of a subscription are read past):

* valid requests of every type (``set_twist`` within the limits, ``arm``, ``clear_faults``,
  now and then ``estop``, ``disarm``, ``subscribe``...), so the drive is ACTIVE often;
* invalid ones of a known class: not UTF-8, cut JSON, not an object, a duplicate key, longer
  than 4096 bytes, NaN / Infinity tokens and ``1e999``, an unknown type, a missing, unknown or
  mistyped field, an out-of-range value, an unknown topic, another API version, a bad ``id``;
* random bytes, and valid requests with a byte changed (any refusal but ``internal`` is right).

Checked (:mod:`tools.fuzz_checks`): every WheelCommand the drive sends (at the port, with the
drive's state; and as decoded from the bus), no exception escaping a thread, every reply's
outcome is what the packet's class must get and carries the request's id where it had a valid
one, no ``internal`` error, and the server's counters (``requests_ok``, ``errors`` by code)
equal what was sent, by kind.
"""

from __future__ import annotations

import argparse
import json
import random
import socket
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import can

from firmware_proto.codec import default_codec
from firmware_proto.messages import Message
from mecanum_drive.api.protocol import MAX_MESSAGE_BYTES, MAX_REQUEST_BYTES
from mecanum_drive.command.drive_state import DriveState
from mecanum_drive.config import RobotConfig, load_config
from mecanum_drive.daemon.app import Daemon, DaemonSettings
from tools.fuzz_checks import Checker, ThreadWatch, finish, print_table, resolve_seed

OK = "ok"
#: Any refusal but ``internal`` (a mutated or random packet).
ANY_REFUSAL = frozenset(
    {
        "malformed",
        "oversized",
        "unknown_type",
        "missing_field",
        "unknown_field",
        "wrong_type",
        "not_finite",
        "out_of_range",
        "invalid_value",
        "unsupported_version",
        "unavailable",
        "busy",
    }
)
REPLY_TIMEOUT_S = 3.0


@dataclass(frozen=True, slots=True)
class Packet:
    """One packet to send: its bytes, the outcomes it may get, its kind, and the id its reply
    must carry (``check_id`` False: none to check)."""

    data: bytes
    outcomes: frozenset[str]
    kind: str
    request_id: int | None = None
    check_id: bool = True


def _dump(obj: object) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


@dataclass(slots=True)
class Generator:
    """The packets (see the module docstring), from one seeded RNG."""

    rng: random.Random
    next_id: int = 1
    kinds: Counter[str] = field(default_factory=Counter)

    def _id(self) -> int:
        self.next_id += 1
        return self.next_id

    def valid(self) -> Packet:
        """A request the server must serve."""
        rng, rid = self.rng, self._id()
        roll = rng.random()
        if roll < 0.45:
            twist = {
                "vx": round(rng.uniform(-0.5, 0.5), 4),
                "vy": round(rng.uniform(-0.5, 0.5), 4),
                "wz": round(rng.uniform(-1.0, 1.0), 4),
            }
            if rng.random() < 0.05:
                twist = {"vx": 0.0, "vy": 0.0, "wz": 0.0}  # gives up the ownership
            # Another client may own the drive ("Arbitration").
            return Packet(
                _dump({"type": "set_twist", "id": rid, **twist}),
                frozenset({OK, "busy"}),
                "valid:set_twist",
                rid,
            )
        if roll < 0.60:
            return Packet(_dump({"type": "arm", "id": rid}), frozenset({OK}), "valid:arm", rid)
        if roll < 0.70:
            req = {"type": "clear_faults", "id": rid}
            return Packet(_dump(req), frozenset({OK}), "valid:clear_faults", rid)
        if roll < 0.71:
            return Packet(_dump({"type": "estop", "id": rid}), frozenset({OK}), "valid:estop", rid)
        if roll < 0.72:
            req = {"type": "disarm", "id": rid}
            return Packet(_dump(req), frozenset({OK}), "valid:disarm", rid)
        if roll < 0.82:
            req = {"type": "get_health", "id": rid}
            return Packet(_dump(req), frozenset({OK}), "valid:get_health", rid)
        if roll < 0.88:
            req = {"type": "hello", "id": str(rid), "api_version": 1, "client": "fuzz"}
            return Packet(_dump(req), frozenset({OK}), "valid:hello", None, check_id=False)
        if roll < 0.93:
            req = {"type": "reset_odometry", "id": rid, "x": rng.uniform(-10, 10), "theta": 1.0}
            return Packet(_dump(req), frozenset({OK}), "valid:reset_odometry", rid)
        if roll < 0.96:
            req = {"type": "subscribe", "id": rid, "rate_hz": 5.0, "topics": ["health"]}
            return Packet(_dump(req), frozenset({OK}), "valid:subscribe", rid)
        req = {"type": "unsubscribe", "id": rid}
        return Packet(_dump(req), frozenset({OK}), "valid:unsubscribe", rid)

    def invalid(self) -> Packet:
        """A request of a known invalid class."""
        rng, rid = self.rng, self._id()
        twist = {"type": "set_twist", "id": rid, "vx": 0.1, "vy": 0.0, "wz": 0.0}
        body = _dump(twist)
        cases: list[tuple[str, bytes, str, bool]] = [
            ("not_utf8", b"\xff\xfe" + body, "malformed", False),
            ("cut_json", body[: rng.randrange(1, len(body) - 1)], "malformed", False),
            ("not_object", _dump([1, 2, 3]), "malformed", False),
            ("duplicate_key", body[:-1] + b',"vx":0.2}', "malformed", False),
            ("oversized", _dump({**twist, "pad": "x" * MAX_REQUEST_BYTES}), "oversized", False),
            ("nan_token", body.replace(b'"vx":0.1', b'"vx":NaN'), "not_finite", False),
            ("inf_token", body.replace(b'"vy":0.0', b'"vy":-Infinity'), "not_finite", False),
            ("overflow", body.replace(b'"wz":0.0', b'"wz":1e999'), "not_finite", True),
            ("unknown_type", _dump({"type": "fly", "id": rid}), "unknown_type", True),
            (
                "missing_field",
                _dump({"type": "set_twist", "id": rid, "vx": 0.1}),
                "missing_field",
                True,
            ),
            ("missing_type", _dump({"id": rid}), "missing_field", True),
            ("unknown_field", _dump({**twist, "speed": 1}), "unknown_field", True),
            ("wrong_type_str", _dump({**twist, "vx": "0.1"}), "wrong_type", True),
            ("wrong_type_bool", _dump({**twist, "wz": True}), "wrong_type", True),
            ("setpoint_limit", _dump({**twist, "vx": 50.0}), "out_of_range", True),
            (
                "pose_range",
                _dump({"type": "reset_odometry", "id": rid, "x": 1e7}),
                "out_of_range",
                True,
            ),
            (
                "rate_range",
                _dump({"type": "subscribe", "id": rid, "rate_hz": 1e4}),
                "out_of_range",
                True,
            ),
            (
                "unknown_topic",
                _dump({"type": "subscribe", "id": rid, "topics": ["odometri"]}),
                "invalid_value",
                True,
            ),
            (
                "api_version",
                _dump({"type": "hello", "id": rid, "api_version": 2}),
                "unsupported_version",
                True,
            ),
            ("id_bool", _dump({"type": "get_health", "id": True}), "wrong_type", False),
        ]
        kind, data, code, check_id = rng.choice(cases)
        outcomes = {code}
        if kind == "setpoint_limit":
            outcomes.add("busy")  # arbitration comes before the control core's limits
        return Packet(
            data, frozenset(outcomes), f"invalid:{kind}", rid if check_id else None, check_id
        )

    def hostile(self) -> Packet:
        """Random bytes, or a valid request with one byte changed: any refusal but internal;
        one that happens to be a valid request may be served."""
        rng = self.rng
        if rng.random() < 0.5:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
            kind = "hostile:random_bytes"
        else:
            base = bytearray(self.valid().data)
            base[rng.randrange(len(base))] = rng.randrange(1, 256)
            data = bytes(base)
            kind = "hostile:byte_changed"
        return Packet(data, ANY_REFUSAL | {OK}, kind, None, check_id=False)

    def packet(self) -> Packet:
        """The next packet: half valid, a third of a known invalid class, the rest hostile."""
        roll = self.rng.random()
        packet = self.valid() if roll < 0.5 else self.invalid() if roll < 0.83 else self.hostile()
        self.kinds[packet.kind] += 1
        return packet


def api_config(socket_dir: str) -> RobotConfig:
    """The embedded default configuration, its socket in ``socket_dir``, no rate limit in
    the way (see the module docstring)."""
    cfg = load_config()
    return cfg.replace(
        daemon=replace(
            cfg.daemon,
            socket_path=str(Path(socket_dir) / "drive.sock"),
            client_rate_hz=100_000.0,
            client_burst=100_000,
        )
    )


class Connection:
    """One client: one packet at a time, its reply awaited (events read past)."""

    def __init__(self, path: str) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.sock.settimeout(REPLY_TIMEOUT_S)
        self.sock.connect(path)
        self.events = 0

    def ask(self, data: bytes) -> dict[str, Any] | None:
        """Send ``data``; the reply, or None when none came."""
        self.sock.send(data)
        deadline = time.monotonic() + REPLY_TIMEOUT_S
        while time.monotonic() < deadline:
            try:
                raw = self.sock.recv(MAX_MESSAGE_BYTES)
            except TimeoutError:
                return None
            if not raw:
                return None
            msg = json.loads(raw)
            if msg.get("type") == "event":
                self.events += 1
                continue
            reply: dict[str, Any] = msg
            return reply
        return None

    def close(self) -> None:
        self.sock.close()


def _check_port(
    daemon: Daemon, checker: Checker, counter: list[int]
) -> Callable[[Sequence[Message]], int]:
    """A checking ``send`` for the daemon's port (it runs in the loop thread, right after the
    cycle that decided the commands)."""
    hardware, loop = daemon.hardware, daemon.loop
    assert hardware is not None
    assert loop is not None
    inner = hardware.send

    def send(messages: Sequence[Message]) -> int:
        state = loop.state
        for message in messages:
            checker.command(message, state, at=counter[0])
        return inner(messages)

    return send


def fuzz(args: argparse.Namespace) -> dict[str, Any]:
    """One run; returns its JSON document."""
    rng = random.Random(args.seed)
    gen = Generator(rng)
    checker = Checker(0.0)
    sent: Counter[str] = Counter()  # outcomes the replies had, by code
    states: Counter[str] = Counter()
    with tempfile.TemporaryDirectory(prefix="fuzz-api-") as tmp, ThreadWatch(checker):
        cfg = api_config(tmp)
        checker.max_wheel_speed_radps = cfg.control.max_wheel_speed_radps
        daemon = Daemon(DaemonSettings(cfg, simulate=True))
        daemon.startup()
        counter = [0]
        assert daemon.hardware is not None
        assert daemon.loop is not None
        daemon.hardware.send = _check_port(daemon, checker, counter)  # type: ignore[method-assign,assignment]
        sniffer = can.Bus(
            interface="virtual", channel=daemon.cfg.can.channel, receive_own_messages=False
        )
        stop = threading.Event()
        codec = default_codec()

        def sniff() -> None:
            while not stop.is_set():
                msg = sniffer.recv(timeout=0.05)
                if msg is None:
                    continue
                try:
                    decoded = codec.decode(msg.arbitration_id, bytes(msg.data))
                except Exception:
                    continue
                # On the wire: finite and within limits (the state is the port check's job).
                checker.command(decoded, DriveState.ACTIVE, on_wire=True)

        sniff_thread = threading.Thread(target=sniff, name="fuzz-sniffer", daemon=True)
        sniff_thread.start()
        server = daemon.server
        assert server is not None
        conns = [Connection(server.path) for _ in range(args.clients)]
        start = time.perf_counter()
        try:
            for i in range(args.messages):
                counter[0] = i
                conn = conns[i % len(conns)]
                packet = gen.packet()
                try:
                    reply = conn.ask(packet.data)
                except OSError as exc:
                    checker.exception("client socket", exc, i)
                    conns[i % len(conns)] = Connection(server.path)
                    continue
                _judge(checker, packet, reply, sent, i)
                if i % 100 == 0:
                    states[daemon.loop.state.value] += 1
        finally:
            wall_s = time.perf_counter() - start
            time.sleep(0.2)
            counters = server.counters()
            for conn in conns:
                conn.close()
            stop.set()
            sniff_thread.join(timeout=2.0)
            sniffer.shutdown()
            cycle_errors = daemon.loop.health().loop.cycle_errors
            daemon.shutdown()
    if cycle_errors:
        checker.violate("cycle_error", f"{cycle_errors} control cycles failed")
    seen = dict(counters.get("errors", {}))
    seen[OK] = counters.get("requests_ok", 0)
    checker.counters("server", dict(sent), seen)
    return {
        "tool": "fuzz api",
        "seed": args.seed,
        "messages": args.messages,
        "clients": args.clients,
        "wall_s": wall_s,
        "messages_per_s": args.messages / wall_s if wall_s > 0 else None,
        "injected_by_kind": dict(sorted(gen.kinds.items())),
        "replies_by_outcome": dict(sorted(sent.items())),
        "drive_states_sampled": dict(states),
        "commands_checked": checker.commands_checked,
        "violations": checker.summary(),
    }


def _judge(
    checker: Checker, packet: Packet, reply: dict[str, Any] | None, sent: Counter[str], at: int
) -> None:
    """The reply against what the packet's class must get."""
    if reply is None:
        checker.violate("no_reply", f"{packet.kind}: {packet.data[:80]!r}", at)
        return
    if reply.get("ok") is True:
        outcome = OK
    else:
        error = reply.get("error") or {}
        outcome = str(error.get("code"))
    sent[outcome] += 1
    if outcome == "internal":
        checker.violate("internal_error", f"{packet.kind}: {packet.data[:80]!r} -> {reply}", at)
    elif outcome not in packet.outcomes:
        checker.violate(
            "wrong_outcome",
            f"{packet.kind}: {packet.data[:80]!r}: expected {sorted(packet.outcomes)}, "
            f"got {outcome} ({reply.get('error')})",
            at,
        )
    if packet.check_id and reply.get("id") != packet.request_id:
        checker.violate(
            "reply_id", f"{packet.kind}: sent id {packet.request_id}, reply {reply}", at
        )


def parser() -> argparse.ArgumentParser:
    """The ``api`` subcommand's arguments."""
    p = argparse.ArgumentParser(prog="tools/fuzz api", description=__doc__.split("\n", 1)[0])
    p.add_argument("--messages", type=int, default=10_000)
    p.add_argument("--clients", type=int, default=4)
    p.add_argument("--seed", type=int, default=None, help="default: from the clock, printed")
    p.add_argument("--json", type=Path, default=Path("out/fuzz_api.json"))
    return p


def report(doc: dict[str, Any], json_path: Path | None) -> int:
    """Print the table, write the JSON; 1 if any invariant was violated."""
    rows: list[tuple[str, object]] = [
        ("seed", doc["seed"]),
        ("messages", doc["messages"]),
        ("clients", doc["clients"]),
        ("wall time s", f"{doc['wall_s']:.1f}"),
        ("messages/s", f"{doc['messages_per_s']:.0f}"),
        ("drive states (sampled)", doc["drive_states_sampled"]),
        ("commands checked", doc["commands_checked"]),
    ]
    rows += [(f"reply {k}", v) for k, v in doc["replies_by_outcome"].items()]
    rows.append(("violations", doc["violations"]["total"]))
    rows += [(f"  {k}", v) for k, v in doc["violations"]["by_kind"].items()]
    print_table("fuzz api", rows)
    for v in doc["violations"]["first"][:10]:
        print(f"  violation {v['kind']} at message {v['at']}: {v['detail']}")
    return finish(doc, json_path)


def main(argv: list[str] | None = None) -> int:
    """``tools/fuzz api``."""
    args = parser().parse_args(argv)
    args.seed = resolve_seed(args.seed, "fuzz api")
    return report(fuzz(args), args.json)


if __name__ == "__main__":
    sys.exit(main())
