"""The DBC itself: loads cleanly, describes every message, and obeys the id scheme."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path

import cantools
import pytest

from firmware_proto.codec import DEFAULT_DBC, Codec, default_codec
from firmware_proto.counter import COUNTER_MODULUS
from firmware_proto.errors import DatabaseError
from firmware_proto.messages import (
    MESSAGE_TYPES,
    BoardControl,
    EStop,
    ImuYawRate,
    WheelCommand,
    WheelFeedback,
    WheelStatus,
)


def test_dbc_loads_strict_without_warnings_or_log_records(
    no_warnings: Callable[[], AbstractContextManager[None]],
) -> None:
    with no_warnings():
        db = cantools.database.load_file(str(DEFAULT_DBC), strict=True)
        Codec(db)
    assert {m.name for m in db.messages} == set(MESSAGE_TYPES)


def test_dbc_every_message_has_a_cycle_time_sender_and_comment() -> None:
    db = cantools.database.load_file(str(DEFAULT_DBC), strict=True)
    for message in db.messages:
        assert message.cycle_time, message.name
        assert message.send_type in {"Cyclic", "CyclicIfActive"}, message.name
        assert message.senders, message.name
        assert message.comment, message.name
        assert not message.is_extended_frame, message.name
        assert message.length <= 8, message.name
        for signal in message.signals:
            assert signal.byte_order == "little_endian", signal.name
            assert signal.comment, f"{message.name}.{signal.name}"


def test_dbc_cantools_dump_shows_every_message() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(DEFAULT_DBC)],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    for name in MESSAGE_TYPES:
        assert f"Name:           {name}" in result.stdout


def test_dbc_id_scheme() -> None:
    codec = default_codec()
    # EStop is the highest priority; per-board messages use base + node id, node 0..15.
    assert codec.frame_id(EStop) == 0x000
    assert codec.frame_id(BoardControl) == 0x010
    assert codec.frame_id(WheelCommand, 0) == 0x020
    assert codec.frame_id(WheelCommand, 15) == 0x02F
    assert codec.frame_id(WheelStatus, 3) == 0x033
    assert codec.frame_id(WheelFeedback, 2) == 0x042
    assert codec.frame_id(ImuYawRate) == 0x050
    assert codec.node_id_max == 15
    ids = [i for frame in codec.frames for i in frame.frame_ids]
    assert len(ids) == len(set(ids))
    assert min(ids) == codec.frame_id(EStop)
    assert max(ids) <= 0x7FF


def test_dbc_counter_modulus_matches_counter_module() -> None:
    assert default_codec().counter_modulus == COUNTER_MODULUS == 16


def test_dbc_frame_info_reads_dlc_period_and_senders() -> None:
    codec = default_codec()
    info = codec.frame_info("WheelFeedback")
    assert (info.dlc, info.per_node, info.senders, info.crc_byte) == (8, True, ("WheelBoard",), 0)
    assert info.cycle_time_s == pytest.approx(0.010)
    assert codec.frame_info(WheelCommand).dlc == 4
    assert codec.frame_info(EStop).send_type == "CyclicIfActive"
    assert codec.protocol_version == 2


def _broken(tmp_path: Path, old: str, new: str) -> Path:
    text = DEFAULT_DBC.read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "broken.dbc"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ('VAL_ 32 Mode 0 "HOLD" 1 "VELOCITY" ;', 'VAL_ 32 Mode 0 "HOLD" 1 "RUN" ;', "value table"),
        ("BO_ 80 ImuYawRate: 4 Imu", "BO_ 37 ImuYawRate: 4 Imu", "both use id"),
        ("SG_ Limited : 14|1@1+", "SG_ Limitd : 14|1@1+", "not in the DBC"),
        ("BO_ 0 EStop: 2 Host", "BO_ 96 EStop: 2 Host", "lowest id"),
        ('BA_ "NodeIdAddressing" BO_ 64 1;', "", "NodeIdAddressing"),
        ('BA_ "NodeIdMax" 15;', "", "NodeIdMax"),
        (" SG_ Crc : 0|8@1+ (1,0) [0|255] \"\" Host\n SG_ Counter : 8|4@1+ (1,0) [0|15] \"\" Host\n"
         " SG_ Valid", " SG_ Crc : 0|8@1+ (1,0) [0|255] \"\" Host\n SG_ Counter : 8|3@1+ (1,0) "
         "[0|7] \"\" Host\n SG_ Valid", "different widths"),
    ],
)  # fmt: skip
def test_dbc_rule_violations_raise_database_error(
    tmp_path: Path, old: str, new: str, match: str
) -> None:
    with pytest.raises(DatabaseError, match=match):
        Codec.from_dbc(_broken(tmp_path, old, new))


def test_dbc_missing_file_raises_database_error(tmp_path: Path) -> None:
    with pytest.raises(DatabaseError, match="cannot load"):
        Codec.from_dbc(tmp_path / "missing.dbc")
