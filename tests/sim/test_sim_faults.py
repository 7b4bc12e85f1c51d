"""Every injectable fault, and what it does to the frames on the bus (explicit times)."""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math

import pytest
from test_sim_frames import (
    ARM,
    CLEAR_FAULTS,
    ENCODER_FAULT,
    FAULT,
    IDLE,
    OVER_CURRENT,
    OVER_TEMPERATURE,
    UNDER_VOLTAGE,
    board_control,
    crc_ok,
    is_feedback,
    is_status,
    parse_feedback,
    parse_status,
    wheel_command,
)

from mecanum_drive.config import RobotConfig
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.sim.faults import (
    AddLatency,
    CorruptFrames,
    Fault,
    FaultName,
    FreezeEncoder,
    LatchFault,
    Reboot,
    SilenceFrames,
)
from mecanum_drive.sim.robot import SimulatedRobot
from mecanum_drive.sim.scenario import parse_scenario

FL = Wheel.FRONT_LEFT


@pytest.fixture
def cfg(robot_config: RobotConfig) -> RobotConfig:
    """Default robot, no feedback jitter (frame times are exact multiples of 10 ms)."""
    return robot_config.replace(sim=dataclasses.replace(robot_config.sim, feedback_jitter_s=0.0))


class Bus:
    """The robot's bus as a test sees it: every frame with its time; a host that keeps the
    boards armed and driving at a constant board speed."""

    def __init__(self, cfg: RobotConfig, *, drive_radps: float = 5.0) -> None:
        self.cfg = cfg
        self.robot = SimulatedRobot(cfg)
        self.robot.start(0.0)
        self.frames: list[tuple[float, int, bytes]] = []
        self.now = 0.0
        self.drive_radps = drive_radps
        self.counter = 0
        self.control_counter = 0
        self._k = 0
        self.control(ARM, None)

    def node(self, wheel: Wheel) -> int:
        return self.cfg.wheels[wheel].node_id

    def control(self, action: int, node: int | None) -> None:
        self.robot.receive(self.now, *board_control(action, self.control_counter, node))
        self.control_counter = (self.control_counter + 1) % 16

    def run(self, until_s: float) -> None:
        """1 kHz steps; every 10 ms a WheelCommand to every board."""
        while self.now < until_s - 1e-12:
            self._k += 1
            t = self._k * 0.001
            if self._k % 10 == 0:
                for wheel in WHEEL_ORDER:
                    frame = wheel_command(self.node(wheel), self.drive_radps, self.counter)
                    self.robot.receive(t, *frame)
                self.counter = (self.counter + 1) % 16
            self.frames.extend((t, i, d) for i, d in self.robot.step(t))
            self.now = t

    def of(
        self, wheel: Wheel, kind: str, t0: float = -1.0, t1: float = math.inf
    ) -> list[tuple[float, int, bytes]]:
        """(time, arbitration_id, data) of one board's feedback or status in [t0, t1)."""
        node = self.node(wheel)
        test = is_feedback if kind == "feedback" else is_status
        base = 0x40 if kind == "feedback" else 0x30
        return [
            (t, i, d) for t, i, d in self.frames if test(i) and i == base + node and t0 <= t < t1
        ]


def inject_at(bus: Bus, at_s: float, fault: Fault) -> None:
    """Schedule ``fault`` at ``at_s`` and run to it.  A fault acts on the frames due after its
    time, so the tests inject 5 ms before a 10 ms feedback slot."""
    bus.robot.schedule(fault, at_s)
    bus.run(at_s)


def test_fault_silence_feedback_only_that_board_for_its_duration(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.295, SilenceFrames(FL, frames="feedback", duration_s=0.2))
    bus.run(1.0)
    times = [round(t, 3) for t, _, _ in bus.of(FL, "feedback")]
    assert 0.29 in times
    assert not [t for t in times if 0.3 <= t < 0.5]
    assert 0.5 in times  # back at once, on its old phase
    assert len(bus.of(FL, "status", 0.3, 0.5)) == 2  # the heartbeat goes on
    assert len(bus.of(Wheel.REAR_RIGHT, "feedback", 0.3, 0.5)) == 20  # other boards unaffected


def test_fault_silence_status_keeps_feedback(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.245, SilenceFrames(FL, frames="status", duration_s=0.5))
    bus.run(1.2)
    assert [round(t, 3) for t, _, _ in bus.of(FL, "status", 0.2)] == [0.2, 0.8, 0.9, 1.0, 1.1, 1.2]
    assert len(bus.of(FL, "feedback", 0.25, 0.75)) == 50  # slots 0.25 .. 0.74


def test_fault_silence_all_without_duration_lasts(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.095, SilenceFrames(FL))
    bus.run(2.0)
    assert not bus.of(FL, "feedback", 0.1)
    assert not bus.of(FL, "status", 0.1)


@pytest.mark.parametrize(
    ("flag", "bit", "reading", "value"),
    [
        ("over_current", OVER_CURRENT, "motor_current_a", 31.75),
        ("over_temperature", OVER_TEMPERATURE, "temperature_c", 95.0),
        ("under_voltage", UNDER_VOLTAGE, "bus_voltage_v", 18.0),
        ("encoder_fault", ENCODER_FAULT, None, None),
    ],
)
def test_fault_latch_shows_in_status_and_feedback(
    cfg: RobotConfig, flag: FaultName, bit: int, reading: str | None, value: float | None
) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.345, LatchFault(FL, flag, duration_s=0.3))
    bus.run(0.45)
    status = parse_status(*bus.of(FL, "status")[-1][1:])
    assert (status.state, status.faults) == (FAULT, bit)
    if reading is not None:
        assert getattr(status, reading) == value
    fb = parse_feedback(*bus.of(FL, "feedback")[-1][1:])
    assert fb.faulted
    assert not fb.armed
    other = parse_status(*bus.of(Wheel.FRONT_RIGHT, "status")[-1][1:])
    assert other.faults == 0


def test_fault_over_current_stops_at_once_encoder_fault_ramps(cfg: RobotConfig) -> None:
    oc = Bus(cfg, drive_radps=10.0)
    inject_at(oc, 0.5, LatchFault(FL, "over_current"))
    enc = Bus(cfg, drive_radps=10.0)
    inject_at(enc, 0.5, LatchFault(FL, "encoder_fault"))
    oc.run(0.52)
    enc.run(0.52)
    # tau = 30 ms with the target at zero at once, vs. a target ramping at 100 rad/s^2.
    v_oc = oc.robot.board(FL).motor.velocity_radps
    v_enc = enc.robot.board(FL).motor.velocity_radps
    assert abs(v_oc) < abs(v_enc)
    assert oc.robot.board(FL).target_radps == 0.0
    assert abs(enc.robot.board(FL).target_radps) == pytest.approx(10.0 - 100.0 * 0.02, abs=1e-9)


def test_fault_persisting_cause_relatches_after_clear_faults(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.2, LatchFault(FL, "encoder_fault", duration_s=0.5))
    bus.run(0.4)
    bus.control(CLEAR_FAULTS, bus.node(FL))  # cause still there: latches again
    bus.run(0.6)
    assert parse_status(*bus.of(FL, "status")[-1][1:]).faults == ENCODER_FAULT
    bus.run(0.75)  # the cause ended at 0.7
    bus.control(CLEAR_FAULTS, bus.node(FL))
    bus.run(0.85)
    status = parse_status(*bus.of(FL, "status")[-1][1:])
    assert (status.state, status.faults) == (IDLE, 0)


def test_fault_one_off_latch_clears_for_good(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.2, LatchFault(FL, "under_voltage"))
    bus.run(0.3)
    bus.control(CLEAR_FAULTS, None)
    bus.run(0.45)
    status = parse_status(*bus.of(FL, "status")[-1][1:])
    assert (status.state, status.faults, status.bus_voltage_v) == (IDLE, 0, 24.0)


def test_fault_freeze_encoder_holds_position_and_reads_zero_speed(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.395, FreezeEncoder(FL, duration_s=0.3))
    bus.run(1.0)
    frozen = [parse_feedback(i, d) for _, i, d in bus.of(FL, "feedback", 0.395, 0.695)]
    assert len({fb.position_counts for fb in frozen}) == 1
    assert all(fb.velocity_radps == 0.0 for fb in frozen)
    assert not any(fb.faulted for fb in frozen)  # the board does not notice
    before = parse_feedback(*bus.of(FL, "feedback", 0.385, 0.395)[0][1:])
    after = [parse_feedback(i, d) for _, i, d in bus.of(FL, "feedback", 0.695)]
    assert after[-1].position_counts > after[0].position_counts > frozen[0].position_counts
    assert frozen[0].position_counts > before.position_counts
    # The counts moved while frozen are lost, not caught up: 0.3 s at 5 rad/s.
    board = bus.robot.board(FL)
    true_counts = math.floor(board.motor.angle_rad * cfg.wheels[FL].counts_per_wheel_rad)
    lost = true_counts - after[-1].position_counts  # the last frame is sampled at t = 1.0
    assert lost == pytest.approx(0.3 * 5.0 * cfg.wheels[FL].counts_per_wheel_rad, rel=1e-3)
    # The truth knows the wheel kept turning.
    truth = bus.robot.truth().wheels[0]
    assert not truth.encoder_frozen
    assert truth.angle_rad * cfg.wheels[FL].direction > 0.0


def test_fault_overlapping_freezes_hold_the_encoder_until_the_last_ends(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.195, FreezeEncoder(FL, duration_s=0.3))  # to 0.495
    inject_at(bus, 0.295, FreezeEncoder(FL, duration_s=0.4))  # to 0.695
    bus.run(1.0)
    positions = {
        round(t, 3): parse_feedback(i, d).position_counts for t, i, d in bus.of(FL, "feedback")
    }
    held = positions[0.2]
    assert all(positions[round(0.2 + 0.01 * k, 3)] == held for k in range(50))  # to 0.69
    assert positions[0.7] != held


def test_fault_corrupt_crc_for_a_count(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.195, CorruptFrames(FL, corruption="crc", frames="feedback", count=3))
    bus.run(0.6)
    feedback = bus.of(FL, "feedback", 0.2)
    bad = [t for t, i, d in feedback if not crc_ok(i, d)]
    assert [round(t, 3) for t in bad] == [0.2, 0.21, 0.22]
    assert all(len(d) == 8 for _, _, d in feedback)
    assert all(crc_ok(i, d) for _, i, d in bus.of(FL, "status"))
    ended = [r for r in bus.robot.fault_log if r.event == "end"]
    assert [round(r.time_s, 3) for r in ended] == [0.22]


def test_fault_corrupt_length_for_a_time(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.295, CorruptFrames(FL, corruption="length", frames="all", duration_s=0.25))
    bus.run(1.0)
    short = [(round(t, 3), i) for t, i, d in bus.frames if len(d) != 8]
    assert short
    assert all(0.3 <= t < 0.55 for t, _ in short)
    assert {i for _, i in short} == {0x40 + bus.node(FL), 0x30 + bus.node(FL)}
    assert len(short) == 25 + 3  # feedback at 0.30..0.54, status at 0.3, 0.4, 0.5


def test_fault_tx_latency_delays_the_boards_frames(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.295, AddLatency(FL, latency_s=0.025, direction="tx", duration_s=0.3))
    bus.run(1.0)
    times = [round(t, 3) for t, _, _ in bus.of(FL, "feedback", 0.2, 0.7)]
    # Slot 0.30 leaves at 0.325; nothing goes out in between; the rate is unchanged.
    assert [t for t in times if 0.29 < t < 0.325] == []
    assert 0.325 in times
    assert 0.335 in times
    # Contents are what the board sampled 25 ms earlier: the counter sequence has no gap.
    counters = [parse_feedback(i, d).counter for _, i, d in bus.of(FL, "feedback")]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters))


def test_fault_rx_latency_delays_commands_to_the_board(cfg: RobotConfig) -> None:
    bus = Bus(cfg, drive_radps=0.0)
    inject_at(bus, 0.15, AddLatency(FL, latency_s=0.04, direction="rx"))
    bus.run(0.2)
    bus.control(2, None)  # DISARM at 0.2 reaches front_left only at 0.24
    bus.run(0.201)
    assert bus.robot.board(FL).state.name == "ARMED"
    assert bus.robot.board(Wheel.FRONT_RIGHT).state.name == "IDLE"
    bus.run(0.241)
    assert bus.robot.board(FL).state.name == "IDLE"


def test_fault_reboot_resets_counters_position_and_state(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.495, Reboot(FL, downtime_s=0.1))
    bus.run(1.0)
    assert not bus.of(FL, "feedback", 0.495, 0.5945)
    assert not bus.of(FL, "status", 0.495, 0.5945)
    first_fb_t, first_fb_id, first_fb_data = bus.of(FL, "feedback", 0.495)[0]
    assert first_fb_t == pytest.approx(0.595)  # boots after its downtime, on a new phase
    first_fb = parse_feedback(first_fb_id, first_fb_data)
    first_st = parse_status(*bus.of(FL, "status", 0.495)[0][1:])
    assert first_fb.counter == 0
    assert first_st.counter == 0
    assert first_st.state == IDLE
    assert first_fb.position_counts == 0
    assert not first_fb.armed
    # Before the reboot it was armed and far from 0.
    last_fb = parse_feedback(*bus.of(FL, "feedback", 0.4, 0.495)[-1][1:])
    assert last_fb.armed
    assert abs(last_fb.position_counts) > 1000
    # Rebooted IDLE: it ignores the commands until re-armed.
    assert bus.robot.board(FL).target_radps == 0.0
    bus.control(ARM, bus.node(FL))
    bus.run(1.05)
    assert bus.robot.board(FL).state.name == "ARMED"


def test_fault_reboot_without_downtime_keeps_the_heartbeat(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.545, Reboot(FL))
    bus.run(0.7)
    statuses = [(round(t, 3), parse_status(i, d)) for t, i, d in bus.of(FL, "status", 0.5)]
    assert [t for t, _ in statuses] == [0.5, 0.545, 0.645]  # new phase from the boot
    assert statuses[1][1].counter == 0


def test_fault_every_injection_is_logged_with_its_time(
    cfg: RobotConfig, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="mecanum_drive.sim")
    bus = Bus(cfg)
    scenario = parse_scenario(
        {
            "events": [
                {"at_s": 0.1, "fault": "freeze_encoder", "wheel": "front_left", "duration_s": 0.1},
                {"at_s": 0.3, "fault": "reboot", "wheel": "rear_right"},
                {"at_s": 0.3, "fault": "slip", "wheel": "all", "ground_fraction": 0.5},
            ]
        }
    )
    bus.robot.load_scenario(scenario)
    bus.run(0.5)
    log = [
        (round(r.time_s, 3), r.event, r.wheel.value, type(r.fault).__name__)
        for r in bus.robot.fault_log
    ]
    assert log == [
        (0.1, "start", "front_left", "FreezeEncoder"),
        (0.2, "end", "front_left", "FreezeEncoder"),
        (0.3, "start", "rear_right", "Reboot"),
        (0.3, "start", "front_left", "Slip"),
        (0.3, "start", "front_right", "Slip"),
        (0.3, "start", "rear_left", "Slip"),
        (0.3, "start", "rear_right", "Slip"),
    ]
    messages = [r.getMessage() for r in caplog.records if r.name.startswith("mecanum_drive.sim")]
    assert "sim fault: t=0.1000 s front_left: freeze encoder for 0.1 s" in messages
    assert "sim fault: t=0.2000 s front_left: end of: freeze encoder for 0.1 s" in messages
    assert len(messages) == len(log)


def test_fault_scheduled_in_the_past_applies_at_once(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    bus.run(0.5)
    bus.robot.schedule(SilenceFrames(FL), at_s=0.1)
    bus.run(0.6)
    assert bus.robot.fault_log[0].time_s == 0.5
    assert not bus.of(FL, "feedback", 0.5 + 1e-9)


def test_fault_reboot_with_a_persisting_cause_boots_into_fault(cfg: RobotConfig) -> None:
    bus = Bus(cfg)
    inject_at(bus, 0.2, LatchFault(FL, "encoder_fault", duration_s=1.0))
    inject_at(bus, 0.3, Reboot(FL))
    bus.run(0.45)
    status = parse_status(*bus.of(FL, "status", 0.3)[-1][1:])
    assert (status.state, status.faults) == (FAULT, ENCODER_FAULT)  # found again at boot
    assert status.rejected_frames == 0
