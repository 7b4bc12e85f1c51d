"""The firmware model alone, on a fake board: no motor, no link, no random draw.

What the firmware reads comes from :class:`FakeBoard`'s fields; frames in and out are the
hand-written ones of tests/sim/test_sim_frames.py.  The semantics in full are tested through
the simulated board (tests/sim/test_sim_board.py); these show the firmware needs nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from test_sim_frames import (
    ARM,
    CLEAR_FAULTS,
    DISARM,
    ENCODER_FAULT,
    FAULT,
    IDLE,
    board_control,
    is_feedback,
    is_status,
    parse_feedback,
    parse_status,
    wheel_command,
    wrap19,
)

from firmware_proto.codec import default_codec
from firmware_proto.messages import BoardState, FaultFlags
from mecanum_drive.config import FirmwareConfig
from mecanum_drive.sim.firmware import Frame, WheelFirmware

NODE = 2
FW = FirmwareConfig(
    command_timeout_s=0.1,
    feedback_period_s=0.01,
    status_period_s=0.1,
    stop_deceleration_radps2=100.0,
)
NO_FAULTS = FaultFlags(0)


@dataclass
class FakeBoard:
    """A BoardHardware whose readings a test sets."""

    counts: int = 0
    velocity_radps: float = 0.0
    current_a: float = 0.0
    voltage_v: float = 24.0
    temp_c: float = 35.0
    causes: FaultFlags = NO_FAULTS
    delay_s: float = 0.0
    encoder_resets: int = 0

    def encoder_counts(self) -> int:
        return self.counts

    def measured_velocity_radps(self) -> float:
        return self.velocity_radps

    def motor_current_a(self) -> float:
        return self.current_a

    def bus_voltage_v(self) -> float:
        return self.voltage_v

    def temperature_c(self) -> float:
        return self.temp_c

    def fault_causes(self) -> FaultFlags:
        return self.causes

    def reset_encoder(self) -> None:
        self.encoder_resets += 1

    def feedback_delay_s(self) -> float:
        return self.delay_s


def booted(board: FakeBoard, at_s: float = 0.0) -> WheelFirmware:
    firmware = WheelFirmware(NODE, FW, default_codec(), board, max_speed_radps=25.0)
    firmware.boot(at_s)
    return firmware


def run(firmware: WheelFirmware, until_s: float) -> list[tuple[float, Frame]]:
    """Service every timer up to ``until_s``, at its time; the frames with their times."""
    out: list[tuple[float, Frame]] = []
    while (t := firmware.next_timer_s()) <= until_s:
        out.extend((t, frame) for frame in firmware.service(t))
    return out


def test_firmware_reports_what_its_board_reads_saturated_to_the_dbc_ranges() -> None:
    board = FakeBoard(
        counts=(1 << 32) + 5, velocity_radps=-40.0, current_a=50.0, voltage_v=100.0, temp_c=300.0
    )
    firmware = booted(board)
    frames = run(firmware, 0.0)
    assert [round(t, 9) for t, _ in frames] == [0.0, 0.0]
    feedback = parse_feedback(*frames[0][1])
    status = parse_status(*frames[1][1])
    assert (feedback.position_counts, feedback.velocity_radps) == (5, -32.767)  # 19 bits wrap
    assert (status.bus_voltage_v, status.motor_current_a, status.temperature_c) == (
        63.75,
        31.75,
        215.0,
    )
    board.velocity_radps, board.current_a, board.voltage_v, board.temp_c = 40.0, -50.0, -1.0, -99
    frames = run(firmware, 0.1)
    feedback = parse_feedback(*frames[-2][1])
    status = parse_status(*frames[-1][1])
    assert feedback.velocity_radps == 32.767
    assert (status.bus_voltage_v, status.motor_current_a, status.temperature_c) == (
        0.0,
        -32.0,
        -40.0,
    )
    assert firmware.stats.feedback_sent == 11  # slots 0, 10, ..., 100 ms
    assert firmware.stats.status_sent == 2


def test_firmware_feedback_task_runs_the_boards_delay_after_its_slot() -> None:
    firmware = booted(FakeBoard(delay_s=0.0004), at_s=1.0)
    frames = run(firmware, 1.025)
    feedback = [round(t, 9) for t, (i, _) in frames if is_feedback(i)]
    status = [round(t, 9) for t, (i, _) in frames if is_status(i)]
    assert feedback == [1.0004, 1.0104, 1.0204]  # slot + delay: the phase does not drift
    assert status == [1.0]


def test_firmware_boot_zeroes_the_encoder_and_detects_a_persisting_cause() -> None:
    board = FakeBoard(causes=FaultFlags.ENCODER_FAULT)
    firmware = booted(board)
    assert board.encoder_resets == 1
    assert (firmware.state, firmware.faults) == (BoardState.FAULT, FaultFlags.ENCODER_FAULT)
    run(firmware, 0.0)
    firmware.receive(0.01, *board_control(CLEAR_FAULTS, 0, NODE))  # still there: latches again
    assert firmware.faults == FaultFlags.ENCODER_FAULT
    board.causes = FaultFlags(0)
    firmware.receive(0.02, *board_control(CLEAR_FAULTS, 1, None))
    assert (firmware.state, firmware.faults) == (BoardState.IDLE, FaultFlags(0))
    status = parse_status(*next(f for _, f in run(firmware, 0.1) if is_status(f[0])))
    assert (status.state, status.faults) == (IDLE, 0)
    board.causes = FaultFlags.ENCODER_FAULT
    firmware.boot(0.2)  # a reboot with the cause present: found again at boot
    assert board.encoder_resets == 2
    status = parse_status(*next(f for _, f in run(firmware, 0.2) if is_status(f[0])))
    assert (status.state, status.faults, status.counter) == (FAULT, ENCODER_FAULT, 0)


def test_firmware_stop_ramp_steps_on_the_speed_loop_grid_from_boot() -> None:
    firmware = booted(FakeBoard(), at_s=0.0003)
    firmware.receive(0.001, *board_control(ARM, 0, NODE))
    firmware.receive(0.002, *wheel_command(NODE, 0.35, counter=0))
    assert (firmware.target_radps, firmware.ramping) == (0.35, False)
    firmware.receive(0.0045, *board_control(DISARM, 1, NODE))
    assert firmware.ramping
    # Ticks at boot + k ms: the first after 4.5 ms is at 5.3 ms.
    assert firmware.next_speed_tick_s(0.0045) == pytest.approx(0.0053, abs=1e-12)
    targets = []
    while firmware.ramping:  # 100 rad/s^2 x 1 ms = 0.1 rad/s per tick
        firmware.speed_tick()
        targets.append(round(firmware.target_radps, 9))
    assert targets == [0.25, 0.15, 0.05, 0.0]


def test_firmware_halt_turns_the_power_stage_off() -> None:
    firmware = booted(FakeBoard())
    firmware.receive(0.001, *board_control(ARM, 0, NODE))
    firmware.receive(0.002, *wheel_command(NODE, 5.0, counter=0))
    firmware.latch(FaultFlags.OVER_TEMPERATURE)  # ramps from 5 rad/s
    assert (firmware.target_radps, firmware.ramping) == (5.0, True)
    firmware.halt()
    assert (firmware.state, firmware.faults, firmware.target_radps) == (
        BoardState.IDLE,
        FaultFlags(0),
        0.0,
    )
    assert not firmware.ramping


def test_firmware_position_is_the_count_modulo_2_19_signed() -> None:
    board = FakeBoard(counts=(1 << 18) + 3)  # just past the largest: wraps to the most negative
    feedback = parse_feedback(*run(booted(board), 0.0)[0][1])
    assert feedback.position_counts == -(1 << 18) + 3 == wrap19(board.counts)


def test_firmware_sample_time_is_its_own_clock_from_boot_with_offset_and_drift() -> None:
    """SampleTime: ``offset + (t - boot) * (1 + ppm * 1e-6)``, floored to 50 us, modulo 2^13;
    RESTARTED until the first wrap."""
    firmware = WheelFirmware(
        NODE, FW, default_codec(), FakeBoard(), clock_offset_s=0.00123, clock_drift_ppm=100.0
    )
    firmware.boot(5.0)
    frames = [(t, parse_feedback(*f)) for t, f in run(firmware, 5.5) if is_feedback(f[0])]
    ticks = {round(t - 5.0, 6): (fb.sample_ticks, fb.restarted) for t, fb in frames}
    # At boot: 1.23 ms = 24.6 ticks -> 24.  At 10 ms: 1.23 + 10 * 1.0001 = 11.231 ms -> 224.
    assert ticks[0.0] == (24, True)
    assert ticks[0.01] == (224, True)
    # At 400 ms: 1.23 + 400.04 = 401.27 ms -> 8025; at 410 ms: 411.271 ms -> 8225 = 8192 + 33.
    assert ticks[0.4] == (8025, True)
    assert ticks[0.41] == (33, False)
    assert all(not restarted for t, (_, restarted) in ticks.items() if t >= 0.41)


def test_firmware_sample_time_restarts_at_a_reboot() -> None:
    firmware = booted(FakeBoard())
    run(firmware, 1.0)
    firmware.boot(1.003)
    first = parse_feedback(*run(firmware, 1.003)[0][1])
    assert (first.sample_ticks, first.restarted) == (0, True)
    assert firmware.sample_clock_ticks(1.013) == 200


@pytest.mark.parametrize(
    "kwargs", [{"clock_offset_s": -1.0}, {"clock_offset_s": 0.4096}, {"clock_drift_ppm": 2000.0}]
)
def test_firmware_refuses_an_impossible_clock(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="clock_"):
        WheelFirmware(NODE, FW, default_codec(), FakeBoard(), **kwargs)
