"""Bus monitor table and text: known frames at explicit times in, rows and rates out."""

from __future__ import annotations

import pytest

from firmware_proto.codec import Codec, default_codec
from firmware_proto.messages import (
    BoardState,
    EStop,
    FaultFlags,
    FeedbackFlags,
    WheelFeedback,
    WheelStatus,
)
from mecanum_drive.monitor.render import format_row, render_plain, summary
from mecanum_drive.monitor.table import ERROR_ROW, UNKNOWN_ROW, BusTable, Row, Severity

NO_FAULTS = FaultFlags(0)


@pytest.fixture(scope="module")
def codec() -> Codec:
    return default_codec()


def _status(
    node: int,
    counter: int,
    *,
    state: BoardState = BoardState.ARMED,
    faults: FaultFlags = NO_FAULTS,
) -> WheelStatus:
    return WheelStatus(node, state, faults, 24.0, 1.5, 35.0, 1, 0, 0, counter)


def _feedback(node: int, counter: int, velocity: float = 1.234) -> WheelFeedback:
    return WheelFeedback(node, 1000 + counter, velocity, FeedbackFlags.ARMED, counter)


def _row(rows: list[Row], name: str, node: int | None = None) -> Row:
    return next(r for r in rows if r.name == name and r.node_id == node)


def test_monitor_table_rates_ages_and_signals(codec: Codec) -> None:
    table = BusTable(codec, window_s=10.0)
    for n in range(101):  # 100 Hz for 1 s: 101 frames, 100 intervals of 10 ms
        table.add(n * 0.01, *codec.encode(_feedback(0, n % 16)))
    for n in range(11):  # 10 Hz
        table.add(n * 0.1, *codec.encode(_status(1, n % 16)))
    rows = table.rows(1.05)
    fb = _row(rows, "WheelFeedback", 0)
    assert fb.frames == 101
    assert fb.rate_hz == pytest.approx(100.0)
    assert fb.expected_hz == pytest.approx(100.0)  # the DBC's cycle time, 10 ms
    assert fb.age_s == pytest.approx(0.05)
    assert fb.signals["velocity_radps"] == pytest.approx(1.234)
    assert fb.signals["flags"] == ["ARMED"]
    assert fb.checks() == "ok"
    assert fb.severity is Severity.OK
    st = _row(rows, "WheelStatus", 1)
    assert st.rate_hz == pytest.approx(10.0)
    assert st.signals["state"] == "ARMED"
    assert st.signals["bus_voltage_v"] == 24.0
    ids = [r.frame_id or 0 for r in rows]
    assert ids == sorted(ids)  # by id


def test_monitor_table_counts_crc_errors_and_keeps_the_last_good_signals(codec: Codec) -> None:
    table = BusTable(codec)
    frame_id, data = codec.encode(_status(2, 0))
    table.add(0.0, frame_id, data)
    bad = bytes([data[0] ^ 0xFF]) + data[1:]
    for k in range(3):
        table.add(0.1 * (k + 1), frame_id, bad)
    row = _row(table.rows(0.5), "WheelStatus", 2)
    assert row.frames == 4
    assert row.crc_errors == 3
    assert row.bad_frames == 3
    assert row.checks() == "crc 3"
    assert row.severity is Severity.FAULT
    assert "bad frames" in row.notes
    assert row.signals["state"] == "ARMED"
    assert table.bad_frames == 3
    assert table.decoded_frames == 1


def test_monitor_table_alive_counter_repeats_and_skips(codec: Codec) -> None:
    table = BusTable(codec)
    for t, counter in enumerate([0, 1, 1, 2, 5, 6]):  # one repeat; 5 after 2 skips 3 and 4
        table.add(t * 0.01, *codec.encode(_feedback(3, counter)))
    row = _row(table.rows(0.06), "WheelFeedback", 3)
    assert (row.counter_repeats, row.counter_skips) == (1, 2)
    assert row.checks() == "repeat 1, skip 2"
    assert row.severity is Severity.FAULT  # a repeating counter is a stuck sender


def test_monitor_table_faults_are_highlighted(codec: Codec) -> None:
    table = BusTable(codec)
    table.add(
        0.0, *codec.encode(_status(0, 0, state=BoardState.FAULT, faults=FaultFlags.OVER_CURRENT))
    )
    table.add(0.0, *codec.encode(EStop(0)))
    rows = table.rows(0.01)
    status = _row(rows, "WheelStatus", 0)
    assert status.severity is Severity.FAULT
    assert "FAULT state" in status.notes
    assert "faults OVER_CURRENT" in status.notes
    assert _row(rows, "EStop").severity is Severity.FAULT


def test_monitor_table_unknown_ids_error_frames_and_wrong_lengths(codec: Codec) -> None:
    table = BusTable(codec)
    table.add(0.0, 0x7F0, b"\x01\x02")
    table.add(0.0, 0x20000040, b"", is_error_frame=True)  # bus-off, as SocketCAN reports it
    frame_id, data = codec.encode(_feedback(0, 0))
    table.add(0.0, frame_id, data[:5])
    rows = table.rows(0.1)
    unknown = _row(rows, UNKNOWN_ROW)
    assert unknown.frame_id == 0x7F0
    assert unknown.signals == {"data": "01 02"}
    assert unknown.severity is Severity.WARN
    errors = _row(rows, ERROR_ROW)
    assert errors.frames == 1
    assert errors.signals == {"classes": "bus-off"}
    assert errors.severity is Severity.FAULT
    assert _row(rows, "WheelFeedback", 0).length_errors == 1
    assert rows[-2:] == [r for r in rows if r.name in (UNKNOWN_ROW, ERROR_ROW)]  # special last


def test_monitor_table_stale_rows_and_the_window(codec: Codec) -> None:
    table = BusTable(codec, window_s=1.0)
    for n in range(50):
        table.add(n * 0.01, *codec.encode(_feedback(1, n % 16)))
    later = table.rows(5.0)
    row = _row(later, "WheelFeedback", 1)
    assert row.rate_hz == 0.0  # every frame left the 1 s window
    assert "stale" in row.notes
    assert row.severity is Severity.WARN
    assert row.frames == 50


def test_monitor_render_plain_table(codec: Codec) -> None:
    table = BusTable(codec, window_s=10.0)
    for n in range(11):
        table.add(n * 0.1, *codec.encode(_status(1, n % 16)))
    rows = table.rows(1.0)
    lines = render_plain(summary("virtual:x", 1.0, table.frames, 0, 0), rows)
    assert lines[0] == "bus virtual:x: 1.00 s, 11 frames, 0 refused by the codec, 0 error frames"
    assert lines[1].split()[:4] == ["message", "node", "id", "rate"]
    assert lines[2].split()[:6] == ["WheelStatus", "1", "0x031", "10.0", "10.0", "0.000"]
    assert "state=ARMED" in lines[2]
    assert "faults=-" in lines[2]
    assert render_plain("head", []) == ["head", "(no frames received)"]
    assert format_row(rows[0]).startswith("   WheelStatus")
