"""One simulated wheel board against hand-written frames (firmware_proto/README.md semantics).

No clock and no thread: every test drives the board with explicit times.  Frames in and out are
built and parsed by hand from the DBC layout (tests/sim/test_sim_frames.py), not with the codec.
"""

from __future__ import annotations

import math
from pathlib import Path

import can
import numpy as np
import pytest
from test_sim_frames import (
    ARM,
    ARMED,
    BAD_COMMAND_FRAMES,
    CLEAR_FAULTS,
    COMMAND_TIMEOUT,
    DISARM,
    ENCODER_FAULT,
    ESTOP,
    FAULT,
    HOLD,
    IDLE,
    OVER_CURRENT,
    Feedback,
    Status,
    board_control,
    codec_with,
    estop,
    is_feedback,
    is_status,
    parse_feedback,
    parse_status,
    wheel_command,
    wrap19,
)

from firmware_proto.codec import Codec, default_codec
from firmware_proto.messages import FaultFlags
from mecanum_drive.bus.receiver import FrameReceiver, TxCounters
from mecanum_drive.config import FirmwareConfig, RobotConfig
from mecanum_drive.core.wheels import Wheel
from mecanum_drive.sim.board import WheelBoard, default_clock
from mecanum_drive.sim.motor import Motor, MotorParams

NODE = 1
TIMEOUT_S = 0.1
DECEL = 100.0
FW = FirmwareConfig(
    command_timeout_s=TIMEOUT_S,
    feedback_period_s=0.01,
    status_period_s=0.1,
    stop_deceleration_radps2=DECEL,
)
CPR = 1000.0  # counts per wheel radian


class Bench:
    """A board on a test bench: frames in at given times, frames out collected and parsed."""

    def __init__(
        self,
        *,
        jitter_s: float = 0.0,
        max_speed: float = 25.0,
        tau_s: float = 0.02,
        accel: float = 1e4,
        cpr: float = CPR,
        fw: FirmwareConfig = FW,
        codec: Codec | None = None,
    ) -> None:
        params = MotorParams(
            time_constant_s=tau_s,
            max_accel_radps2=accel,
            max_speed_radps=max_speed,
            counts_per_wheel_rad=cpr,
        )
        self.board = WheelBoard(
            NODE,
            Motor(params, np.random.default_rng(0)),
            fw,
            codec or default_codec(),
            np.random.default_rng(1),
            feedback_jitter_s=jitter_s,
            max_speed_radps=max_speed,
        )
        self.board.power_up(0.0)
        self.feedback: list[tuple[float, Feedback]] = []
        self.status: list[tuple[float, Status]] = []
        self.raw: list[tuple[float, int, bytes]] = []
        self.now = 0.0
        self.run(0.0)

    def run(self, until_s: float, step_s: float = 0.001) -> None:
        """Step in ``step_s`` increments up to ``until_s``, collecting frames."""
        while True:
            t = min(self.now + step_s, until_s) if self.now < until_s else until_s
            for arbitration_id, data in self.board.step(t):
                self.raw.append((t, arbitration_id, data))
                if is_feedback(arbitration_id):
                    self.feedback.append((t, parse_feedback(arbitration_id, data)))
                elif is_status(arbitration_id):
                    self.status.append((t, parse_status(arbitration_id, data)))
            self.now = t
            if t >= until_s:
                return

    def send(self, at_s: float, frame: tuple[int, bytes]) -> None:
        self.run(at_s)
        self.board.receive(at_s, *frame)

    def arm(self, at_s: float, counter: int = 0) -> None:
        self.send(at_s, board_control(ARM, counter, NODE))

    def last_status(self) -> Status:
        """The status a fresh heartbeat reports now (forces one out of the board)."""
        return self.status[-1][1]


def test_board_powers_up_idle_and_sends_status_and_feedback_on_schedule() -> None:
    bench = Bench()
    bench.run(0.25)
    # Feedback at 0, 10, ..., 250 ms (26 frames), status at 0, 100, 200 ms.
    assert [round(t, 6) for t, _ in bench.feedback] == [round(0.01 * k, 6) for k in range(26)]
    assert [round(t, 6) for t, _ in bench.status] == [0.0, 0.1, 0.2]
    assert [fb.counter for _, fb in bench.feedback] == [k % 16 for k in range(26)]
    assert [st.counter for _, st in bench.status] == [0, 1, 2]
    status = bench.last_status()
    assert status.state == IDLE
    assert status.faults == 0
    assert status.firmware == (1, 0)
    assert status.bus_voltage_v == 24.0
    assert not any(fb.armed or fb.faulted for _, fb in bench.feedback)


def test_board_never_moves_without_arm() -> None:
    bench = Bench()
    for k in range(20):  # valid commands, but the board is IDLE
        bench.send(0.01 * k, wheel_command(NODE, 10.0, counter=k))
    bench.run(0.3)
    assert bench.board.motor.velocity_radps == 0.0
    assert bench.board.stats.accepted_commands == 20  # accepted (counted), not acted on
    assert bench.last_status().state == IDLE


def test_board_arm_then_drive_follows_the_command() -> None:
    bench = Bench()
    bench.arm(0.05)
    for k in range(40):  # 10 rad/s every 10 ms from 0.06 s to 0.45 s
        bench.send(0.06 + 0.01 * k, wheel_command(NODE, 10.0, counter=k))
    bench.run(0.45)
    assert bench.status[-1][1].state == ARMED
    fb = bench.feedback[-1][1]
    assert fb.armed
    assert not fb.faulted
    # tau = 20 ms: after 390 ms the speed is 10 (1 - e^-19.5) = 10 to the LSB.
    assert fb.velocity_radps == pytest.approx(10.0, abs=1e-3)
    # Position = floor(angle * counts per rad) of the exact first-order integral.
    t = 0.45 - 0.06
    angle = 10.0 * (t - 0.02 * (1 - math.exp(-t / 0.02)))
    assert fb.position_counts == math.floor(angle * CPR)


def test_board_hold_mode_stops_but_stays_armed() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.send(0.01, wheel_command(NODE, 5.0, counter=0))
    bench.send(0.05, wheel_command(NODE, 5.0, counter=1, mode=HOLD))
    assert bench.board.target_radps == 0.0
    bench.send(0.09, wheel_command(NODE, 5.0, counter=2, mode=HOLD))
    bench.run(0.1)
    assert bench.last_status().state == ARMED


def test_board_clamps_to_its_maximum_speed_and_flags_it() -> None:
    bench = Bench(max_speed=8.0)
    bench.arm(0.0)
    for k in range(30):
        bench.send(0.001 + 0.01 * k, wheel_command(NODE, 20.0, counter=k))
    bench.run(0.3)
    assert bench.board.target_radps == 8.0
    assert bench.feedback[-1][1].limited
    assert bench.feedback[-1][1].velocity_radps == pytest.approx(8.0, abs=1e-3)


def test_board_command_timeout_ramps_to_zero_and_latches() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.send(0.05, wheel_command(NODE, 10.0, counter=0))
    bench.run(0.1495, step_s=0.0005)
    assert bench.board.state.name == "ARMED"
    bench.run(0.15, step_s=0.0005)  # exactly 0.05 + 0.1 s: the watchdog fires
    assert bench.board.state.name == "FAULT"
    assert bench.board.faults == FaultFlags.COMMAND_TIMEOUT
    bench.run(0.2)
    # Ramp at 100 rad/s^2 from 10 rad/s: 5 rad/s after 50 ms, zero after 100 ms.
    assert bench.board.target_radps == pytest.approx(5.0, abs=1e-9)
    bench.run(0.26)
    assert bench.board.target_radps == 0.0
    status = bench.last_status()
    assert status.state == FAULT
    assert status.faults == COMMAND_TIMEOUT
    assert bench.feedback[-1][1].faulted


def test_board_watchdog_starts_at_arming() -> None:
    bench = Bench()
    bench.arm(0.02)
    bench.run(0.1195, step_s=0.0005)
    assert bench.board.state.name == "ARMED"
    bench.run(0.12, step_s=0.0005)
    assert bench.board.faults == FaultFlags.COMMAND_TIMEOUT


def test_board_fault_ignores_commands_and_arm_until_clear() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.run(0.2)  # command timeout
    bench.arm(0.21, counter=1)
    bench.send(0.22, wheel_command(NODE, 10.0, counter=0))
    bench.run(0.3)
    assert bench.last_status().state == FAULT
    assert bench.board.target_radps == 0.0
    bench.send(0.31, board_control(CLEAR_FAULTS, 2, NODE))
    bench.run(0.4)
    status = bench.last_status()
    assert (status.state, status.faults) == (IDLE, 0)  # to IDLE, never straight to ARMED
    bench.arm(0.41, counter=3)
    bench.run(0.45)
    assert bench.board.state.name == "ARMED"


def test_board_disarm_ramps_down_to_idle() -> None:
    bench = Bench()
    bench.arm(0.0)
    for k in range(10):
        bench.send(0.01 * k, wheel_command(NODE, 8.0, counter=k))
    bench.send(0.095, board_control(DISARM, 1, NODE))
    assert bench.board.state.name == "IDLE"
    bench.run(0.135)  # 40 ms of ramp at 100 rad/s^2: 8 -> 4
    assert bench.board.target_radps == pytest.approx(4.0, abs=1e-9)
    bench.run(0.5)  # an IDLE board has no watchdog: no fault
    assert bench.board.faults == FaultFlags(0)
    assert bench.board.motor.velocity_radps == pytest.approx(0.0, abs=1e-6)


def test_board_repeated_counter_is_rejected_and_does_not_feed_the_watchdog() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.send(0.01, wheel_command(NODE, 5.0, counter=3))
    # A stuck sender: the same counter twice, spaced so the streak never reaches three.
    bench.send(0.05, wheel_command(NODE, 9.0, counter=3))
    assert bench.board.target_radps == 5.0  # ignored
    assert bench.board.stats.rejected_frames == 1
    bench.send(0.09, wheel_command(NODE, 9.0, counter=3))
    bench.run(0.1095, step_s=0.0005)
    assert bench.board.state.name == "ARMED"
    bench.run(0.111)  # 0.01 + 0.1: only the first frame fed the watchdog
    assert bench.board.faults == FaultFlags.COMMAND_TIMEOUT
    bench.run(0.2)
    assert bench.last_status().rejected_frames == 2


def test_board_skipped_counter_is_accepted_and_counted() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.send(0.01, wheel_command(NODE, 2.0, counter=14))
    bench.send(0.02, wheel_command(NODE, 3.0, counter=2))  # 15, 0, 1 missing
    assert bench.board.target_radps == 3.0
    assert bench.board.stats.skipped_commands == 3
    assert bench.board.stats.rejected_frames == 0


def test_board_first_command_after_arming_takes_any_counter() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.send(0.01, wheel_command(NODE, 2.0, counter=7))
    bench.send(0.02, board_control(DISARM, 1, NODE))
    bench.arm(0.03, counter=2)
    bench.send(0.04, wheel_command(NODE, 4.0, counter=7))  # same counter as before arming
    assert bench.board.target_radps == 4.0
    assert bench.board.stats.rejected_frames == 0


def test_board_bad_crc_is_ignored_and_counted() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.send(0.01, wheel_command(NODE, 2.0, counter=0))
    arbitration_id, data = wheel_command(NODE, 9.0, counter=1)
    bench.send(0.02, (arbitration_id, bytes([data[0] ^ 0x80]) + data[1:]))
    assert bench.board.target_radps == 2.0
    bench.send(0.03, wheel_command(NODE, 3.0, counter=1))  # the counter was not consumed
    assert bench.board.target_radps == 3.0
    bench.run(0.1)
    assert bench.last_status().rejected_frames == 1
    assert bench.board.faults == FaultFlags(0)


def test_board_wrong_length_is_ignored_and_counted() -> None:
    bench = Bench()
    bench.arm(0.0)
    arbitration_id, data = wheel_command(NODE, 9.0, counter=0)
    bench.send(0.01, (arbitration_id, data + b"\x00"))
    bench.send(0.02, (arbitration_id, data[:3]))
    assert bench.board.target_radps == 0.0
    assert bench.board.stats.rejected_frames == 2


def test_board_undefined_mode_is_rejected() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.send(0.01, wheel_command(NODE, 9.0, counter=0, mode=2))
    assert bench.board.target_radps == 0.0
    assert bench.board.stats.rejected_frames == 1


def test_board_three_rejected_in_a_row_latch_bad_command_frames() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.send(0.005, wheel_command(NODE, 4.0, counter=0))
    arbitration_id, data = wheel_command(NODE, 4.0, counter=1)
    corrupt = (arbitration_id, bytes([data[0] ^ 1]) + data[1:])
    # Two bad frames, then a good one: tolerated (the streak restarts).
    bench.send(0.01, corrupt)
    bench.send(0.02, corrupt)
    bench.send(0.03, (arbitration_id, data))
    assert bench.board.state.name == "ARMED"
    # Bad CRC, wrong length, repeated counter: three in a row.
    bench.send(0.04, corrupt)
    bench.send(0.05, (arbitration_id, data[:2]))
    assert bench.board.state.name == "ARMED"
    bench.send(0.06, (arbitration_id, data))  # counter 1 again: repeated
    assert bench.board.state.name == "FAULT"
    assert bench.board.faults == FaultFlags.BAD_COMMAND_FRAMES
    bench.run(0.1)
    assert bench.last_status().faults == BAD_COMMAND_FRAMES
    assert bench.last_status().rejected_frames == 5


def test_board_estop_stops_at_once_and_latches_until_clear() -> None:
    bench = Bench()
    bench.arm(0.0)
    for k in range(10):
        bench.send(0.01 * k, wheel_command(NODE, 10.0, counter=k))
    bench.send(0.095, estop(0))
    assert bench.board.target_radps == 0.0  # at once, no ramp
    assert bench.board.faults == FaultFlags.ESTOP
    bench.run(0.1)
    assert (bench.last_status().state, bench.last_status().faults) == (FAULT, ESTOP)
    # Neither commands, nor Arm, nor time release it.
    bench.arm(0.15, counter=1)
    bench.send(0.16, wheel_command(NODE, 10.0, counter=10))
    bench.run(1.0)
    assert bench.last_status().faults == ESTOP
    assert bench.board.motor.velocity_radps == pytest.approx(0.0, abs=1e-9)
    bench.send(1.01, board_control(CLEAR_FAULTS, 2, NODE))
    assert bench.board.state.name == "IDLE"
    assert bench.board.faults == FaultFlags(0)


def test_board_estop_with_bad_crc_or_repeated_counter_still_stops() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.send(0.01, wheel_command(NODE, 10.0, counter=0))
    arbitration_id, data = estop(3)
    bench.send(0.02, (arbitration_id, bytes([data[0] ^ 0xFF]) + data[1:]))
    assert bench.board.faults == FaultFlags.ESTOP
    assert bench.board.target_radps == 0.0
    assert bench.board.stats.rejected_frames == 1
    bench.send(0.03, board_control(CLEAR_FAULTS, 1, NODE))
    bench.send(0.04, estop(3))
    bench.send(0.05, board_control(CLEAR_FAULTS, 2, NODE))
    bench.send(0.06, estop(3))  # a stuck e-stop sender: repeated counter, still obeyed
    assert bench.board.faults == FaultFlags.ESTOP
    assert bench.board.stats.rejected_frames == 2
    # Neither bad e-stop frame counts towards BAD_COMMAND_FRAMES.
    assert not bench.board.faults & FaultFlags.BAD_COMMAND_FRAMES


def test_board_estop_in_idle_also_latches() -> None:
    bench = Bench()
    bench.send(0.01, estop(0))
    assert bench.board.state.name == "FAULT"
    assert bench.board.faults == FaultFlags.ESTOP


def test_board_over_current_stops_at_once_other_faults_ramp() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.send(0.01, wheel_command(NODE, 10.0, counter=0))
    bench.run(0.05)
    bench.board.latch_fault(FaultFlags.OVER_CURRENT)
    assert bench.board.target_radps == 0.0
    other = Bench()
    other.arm(0.0)
    other.send(0.01, wheel_command(NODE, 10.0, counter=0))
    other.run(0.05)
    other.board.latch_fault(FaultFlags.ENCODER_FAULT)
    assert other.board.target_radps == 10.0  # ramps from here
    other.run(0.08)
    assert other.board.target_radps == pytest.approx(7.0, abs=1e-9)
    other.run(0.1)
    assert other.last_status().faults == ENCODER_FAULT


def test_board_persistent_cause_latches_again_after_clear() -> None:
    bench = Bench()
    bench.board.add_fault_cause(FaultFlags.OVER_CURRENT)
    bench.send(0.05, board_control(CLEAR_FAULTS, 0, NODE))
    assert bench.board.faults == FaultFlags.OVER_CURRENT  # still there
    bench.run(0.1)
    status = bench.last_status()
    assert (status.state, status.faults) == (FAULT, OVER_CURRENT)
    assert status.motor_current_a == 31.75  # the reading shows the cause
    bench.board.remove_fault_cause(FaultFlags.OVER_CURRENT)
    bench.send(0.15, board_control(CLEAR_FAULTS, 1, NODE))
    assert bench.board.state.name == "IDLE"
    assert bench.board.faults == FaultFlags(0)


def test_board_control_for_another_node_is_ignored_broadcast_applies() -> None:
    bench = Bench()
    bench.send(0.01, board_control(ARM, 0, NODE + 1))
    assert bench.board.state.name == "IDLE"
    bench.send(0.02, board_control(ARM, 1, None))
    assert bench.board.state.name == "ARMED"


def test_board_control_repeated_counter_is_rejected() -> None:
    bench = Bench()
    bench.send(0.01, board_control(ARM, 4, NODE + 1))  # another node's, same counter sequence
    bench.send(0.02, board_control(ARM, 4, NODE))
    assert bench.board.state.name == "IDLE"
    assert bench.board.stats.rejected_frames == 1
    bench.send(0.03, board_control(ARM, 5, NODE))
    assert bench.board.state.name == "ARMED"


def test_board_ignores_frames_of_other_nodes_and_types() -> None:
    bench = Bench()
    bench.arm(0.0)
    bench.send(0.01, wheel_command(NODE + 1, 10.0, counter=0))
    bench.send(0.02, (0x123, b"\x01\x02"))
    bench.send(0.03, (0x040 + NODE, bytes(8)))  # someone else's feedback frame on our id
    assert bench.board.target_radps == 0.0
    assert bench.board.stats.rejected_frames == 0


def test_board_saturates_speed_and_current_to_the_ranges_of_its_dbc(tmp_path: Path) -> None:
    # The ranges come from the DBC: narrowed there (feedback speed +-20 rad/s, motor current
    # -16..15.75 A), a 25 rad/s wheel and an over-current read at the new ends.
    codec = codec_with(
        tmp_path,
        {'[-32.767|32.767] "rad/s" Host': '[-20|20] "rad/s" Host', "[-32|31.75]": "[-16|15.75]"},
    )
    bench = Bench(codec=codec)
    bench.arm(0.0)
    for k in range(60):
        speed = 25.0 if k < 30 else -25.0
        bench.send(0.001 + 0.01 * k, wheel_command(NODE, speed, counter=k))
        if k == 29:
            assert bench.board.motor.velocity_radps > 24.9
            assert bench.feedback[-1][1].velocity_radps == 20.0
    bench.run(0.6)
    assert bench.board.motor.velocity_radps < -24.9
    assert bench.feedback[-1][1].velocity_radps == -20.0
    bench.board.add_fault_cause(FaultFlags.OVER_CURRENT)
    bench.run(0.7)
    assert bench.last_status().motor_current_a == 15.75


def test_board_feedback_jitter_delays_but_keeps_the_phase() -> None:
    bench = Bench(jitter_s=0.002)
    bench.run(2.0, step_s=0.0001)
    times = np.array([t for t, _ in bench.feedback])
    slots = np.round(times / 0.01 - 0.1)  # jitter < 2 ms: round to the slot
    delay = times - slots * 0.01
    assert len(times) == 200  # no drift: one frame per slot
    assert delay.min() >= -1e-9
    assert delay.max() < 0.002 + 1e-4  # + one step of quantization
    assert delay.std() > 0.0003  # it really jitters (uniform on [0, 2 ms): sigma ~ 0.58 ms)


def test_board_position_wraps_modulo_2_19() -> None:
    # 2^24 counts/rev x 1000 gear / 2 pi = 2.67e9 counts per wheel rad: past 2^32 in 1.6 s.
    # (Protocol 1 carried the count modulo 2^32; protocol 2's Position is 19 bits.)
    cpr = (1 << 24) * 1000.0 / (2 * math.pi)
    bench = Bench(cpr=cpr, tau_s=0.001)
    bench.arm(0.0)
    for k in range(300):
        bench.send(0.01 * k, wheel_command(NODE, 1.0, counter=k))
    bench.run(3.0)
    _, fb = bench.feedback[-1]
    true_counts = math.floor(bench.board.motor.angle_rad * cpr)
    assert true_counts > 1 << 32  # it did wrap
    assert fb.position_counts == wrap19(true_counts)


def test_board_rejected_frames_wrap_modulo_256() -> None:
    bench = Bench()
    arbitration_id, data = wheel_command(NODE, 1.0, counter=0)
    for k in range(300):  # IDLE: bad frames latch BAD_COMMAND_FRAMES but keep counting
        bench.send(0.0001 * k, (arbitration_id, data[:2]))
    bench.run(0.1)
    assert bench.board.stats.rejected_frames == 300
    assert bench.last_status().rejected_frames == 300 % 256


def test_board_time_must_not_go_back() -> None:
    bench = Bench()
    bench.run(0.5)
    with pytest.raises(ValueError, match="time went back"):
        bench.board.step(0.4)


def test_board_repeated_arm_while_armed_changes_nothing() -> None:
    # The host repeats BoardControl until the status confirms it: a late Arm must not reset
    # the counter check (nor restart the watchdog).
    bench = Bench()
    bench.arm(0.0, counter=0)
    bench.send(0.01, wheel_command(NODE, 3.0, counter=6))
    bench.arm(0.02, counter=1)
    bench.send(0.03, wheel_command(NODE, 9.0, counter=6))  # repeated: still rejected
    assert bench.board.target_radps == 3.0
    assert bench.board.stats.rejected_frames == 1
    bench.run(0.1095, step_s=0.0005)
    assert bench.board.state.name == "ARMED"
    bench.run(0.111)  # 0.01 + 0.1 s after the last valid command, not after the late Arm
    assert bench.board.faults == FaultFlags.COMMAND_TIMEOUT


def test_board_default_clocks_differ_per_node_and_from_the_simulators() -> None:
    clocks = [default_clock(node) for node in range(4)]
    assert len({offset for offset, _ in clocks}) == 4
    assert len({drift for _, drift in clocks}) == 4
    assert all(offset > 0.0 and drift != 0.0 for offset, drift in clocks)


def test_board_sample_time_through_the_receiver_is_the_boards_clock(
    robot_config: RobotConfig,
) -> None:
    """Issue 15: the host's stamps late by up to 40 ms (a busy reader), the board's own clock
    1.90 ms ahead at boot and 10 ppm fast (node 1's default): the receiver's board time is the
    board's, to the tick, and a frame read late keeps its 10 ms interval."""
    bench = Bench()  # node 1: front_right in config/robot.yaml
    bench.run(2.0)
    offset_s, drift_ppm = default_clock(NODE)
    rx = FrameReceiver(robot_config)
    latency = np.random.default_rng(7).uniform(0.0, 0.04, len(bench.raw))
    stamp_s = 0.0
    board_times = []
    for (t, arbitration_id, data), late_s in zip(bench.raw, latency, strict=True):
        if not is_feedback(arbitration_id):
            continue
        stamp_s = max(stamp_s, t + late_s)  # read in order, each up to 40 ms late
        rx.receive(
            can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False), stamp_s
        )
        sample = rx.snapshot(0.0, TxCounters()).feedback[Wheel.FRONT_RIGHT]
        assert sample.board_time_s is not None
        board_times.append((t, sample.board_time_s))
    assert len(board_times) == 201  # 0, 10, ..., 2000 ms
    for t, board_time_s in board_times:
        expected_ticks = math.floor((offset_s + t * (1 + drift_ppm * 1e-6)) / 50e-6 + 1e-6)
        assert board_time_s == pytest.approx(expected_ticks * 50e-6, abs=1e-12)
    intervals = np.diff([b for _, b in board_times])
    assert np.all(np.abs(intervals - 0.010) <= 50e-6)  # one tick of flooring, never the host's
