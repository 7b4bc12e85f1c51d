"""The windowed supervision of the boards' cyclic frames: explicit bus times, no clock."""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_drive.command import reasons
from mecanum_drive.command.reasons import Reason, parse_reason
from mecanum_drive.command.supervision import (
    MIN_OK_FRAMES,
    Arrival,
    StreamKind,
    StreamRule,
    StreamState,
    Supervisor,
)
from mecanum_drive.config import RobotConfig
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel

P = 0.01  # the feedback period of config/robot.yaml
RULE = StreamRule(
    period_s=P,
    tolerance=0.5,
    miss_budget=2,
    max_counter_delta=2,
    window_frames=16,
    max_window_errors=2,
)
FB = StreamKind.FEEDBACK


class Bus:
    """Four boards' feedback frames, numbered as the receive path numbers them."""

    def __init__(self) -> None:
        self.seq = itertools.count()
        self.counters = {w: itertools.cycle(range(16)) for w in WHEEL_ORDER}

    def frame(
        self, wheel: Wheel, t: float, *, counter: int | None = None, error: str | None = None
    ) -> Arrival:
        value = next(self.counters[wheel]) if counter is None and error is None else counter
        return Arrival(next(self.seq), FB, wheel, t, value, error)

    def round(self, t: float, *, skip: Iterable[Wheel] = ()) -> list[Arrival]:
        return [self.frame(w, t) for w in WHEEL_ORDER if w not in skip]


def supervisor() -> Supervisor:
    return Supervisor({(FB, w): RULE for w in WHEEL_ORDER})


def rounds(bus: Bus, start: int, stop: int, **kw: Iterable[Wheel]) -> Iterator[list[Arrival]]:
    for k in range(start, stop):
        yield bus.round(k * P, **kw)


def test_streams_go_nodata_init_valid() -> None:
    sup, bus = supervisor(), Bus()
    assert sup.verdict(FB, Wheel.FRONT_LEFT).state is StreamState.NODATA  # type: ignore[union-attr]
    assert sup.problem(FB, Wheel.FRONT_LEFT) is None
    sup.observe(bus.round(0.0))
    verdict = sup.verdict(FB, Wheel.FRONT_LEFT)
    assert verdict is not None
    assert verdict.state is StreamState.INIT
    problem = sup.problem(FB, Wheel.FRONT_LEFT)
    assert problem is not None
    assert problem.rule == reasons.STARTING
    assert problem.text == "front_left: starting (WheelFeedback: INIT: 1 of 2 frames in sequence)"
    for batch in rounds(bus, 1, MIN_OK_FRAMES):
        sup.observe(batch)
    assert all(v.state is StreamState.VALID for v in sup.verdicts().values())
    assert sup.problem(FB, Wheel.FRONT_LEFT) is None


def test_silent_board_is_invalid_after_tolerance_plus_budget_periods() -> None:
    """Deadlines at last + (k + 0.5) periods; the third missed one (budget 2) is INVALID: the
    others' frame at last + 4 periods is the first reference past last + 3.5 periods."""
    sup, bus = supervisor(), Bus()
    for batch in rounds(bus, 0, 10):
        sup.observe(batch)
    last = 9 * P
    for k in range(10, 13):  # others at last + 1, 2, 3 periods: 0, 1, 2 misses
        sup.observe(bus.round(k * P, skip=[Wheel.REAR_LEFT]))
        assert sup.problem(FB, Wheel.REAR_LEFT) is None, k
    assert sup.verdict(FB, Wheel.REAR_LEFT).missed == 2  # type: ignore[union-attr]
    sup.observe(bus.round(13 * P, skip=[Wheel.REAR_LEFT]))
    problem = sup.problem(FB, Wheel.REAR_LEFT)
    assert problem == Reason(
        "rear_left",
        reasons.DEADLINE_MISSED,
        "WheelFeedback",
        "3 deadlines of 10 ms missed > miss_budget 2; no frame for 0.040 s of bus time",
    )
    assert sup.reference_s == pytest.approx(last + 4 * P)
    assert RULE.detection_s == pytest.approx(3.5 * P)
    # The others are fine, and the silent board's return starts it over (INIT, then VALID).
    assert sup.problem(FB, Wheel.FRONT_LEFT) is None
    sup.observe(bus.round(14 * P))
    assert sup.verdict(FB, Wheel.REAR_LEFT).state is StreamState.INIT  # type: ignore[union-attr]
    sup.observe(bus.round(15 * P))
    assert sup.verdict(FB, Wheel.REAR_LEFT).state is StreamState.VALID  # type: ignore[union-attr]


def test_a_stall_of_every_sender_or_of_the_host_blames_no_board() -> None:
    """All four late together (one simulator thread, a host that did not read): the frames
    that end the gap are catching up and do not move the reference; nobody is INVALID."""
    sup, bus = supervisor(), Bus()
    for batch in rounds(bus, 0, 10):
        sup.observe(batch)
    # 0.3 s of nothing, then one board's catching-up frame first, in a batch of its own.
    sup.observe([bus.frame(Wheel.FRONT_LEFT, 0.39)])
    assert sup.reference_s == pytest.approx(9 * P)
    sup.observe([bus.frame(w, 0.39) for w in WHEEL_ORDER[1:]])
    for k in range(40, 45):
        sup.observe(bus.round(k * P))
    assert all(v.state is StreamState.VALID for v in sup.verdicts().values())


def test_a_stall_in_the_middle_of_a_round_blames_no_board() -> None:
    """The senders' thread stopped after front_left's frame: the three others' frames come
    60 ms late and are catching up; front_left is not blamed for them."""
    sup, bus = supervisor(), Bus()
    for batch in rounds(bus, 0, 10):
        sup.observe(batch)
    sup.observe([bus.frame(Wheel.FRONT_LEFT, 0.10)])
    sup.observe([bus.frame(w, 0.16) for w in WHEEL_ORDER[1:]])
    assert sup.problem(FB, Wheel.FRONT_LEFT) is None
    sup.observe(bus.round(0.16))
    sup.observe(bus.round(0.17))
    assert all(v.state is StreamState.VALID for v in sup.verdicts().values())


def test_a_backlog_read_late_is_judged_on_the_bus_time() -> None:
    """The host read a 0.2 s backlog in one go: bus stamps keep their 10 ms rhythm."""
    sup, bus = supervisor(), Bus()
    backlog = [a for batch in rounds(bus, 0, 20) for a in batch]
    sup.observe(backlog[:1])  # a cycle ran while the reader had taken one frame
    sup.observe(backlog[1:])
    assert all(v.state is StreamState.VALID for v in sup.verdicts().values())


def test_stuck_counter_names_the_cause() -> None:
    sup, bus = supervisor(), Bus()
    for batch in rounds(bus, 0, 10):
        sup.observe(batch)
    stuck = 9  # rear_left's last counter
    for k in range(10, 14):
        others = bus.round(k * P, skip=[Wheel.REAR_LEFT])
        sup.observe([*others, bus.frame(Wheel.REAR_LEFT, k * P, counter=stuck)])
        if k < 12:
            assert sup.problem(FB, Wheel.REAR_LEFT) is None, k
    problem = sup.problem(FB, Wheel.REAR_LEFT)
    assert problem is not None
    assert problem.rule == reasons.COUNTER_STUCK
    assert problem.source == "rear_left"


def test_refused_frames_name_the_cause() -> None:
    sup, bus = supervisor(), Bus()
    for batch in rounds(bus, 0, 10):
        sup.observe(batch)
    for k in range(10, 15):
        others = bus.round(k * P, skip=[Wheel.REAR_LEFT])
        sup.observe([*others, bus.frame(Wheel.REAR_LEFT, k * P, error="CrcError")])
    problem = sup.problem(FB, Wheel.REAR_LEFT)
    assert problem is not None
    assert problem.rule == reasons.FRAMES_CORRUPT
    assert "CrcError" in problem.detail


def test_counter_jumps_beyond_the_window_budget() -> None:
    """Counter steps of 3 every 10 ms while the others step by 1: frames neither the time gap
    nor the other boards explain (max_counter_delta 2 allows a step of 2).  Each is judged a
    period of bus time later; the third error in the window is INVALID."""
    sup, bus = supervisor(), Bus()
    for batch in rounds(bus, 0, 10):
        sup.observe(batch)
    counter = 9
    for n, k in enumerate(range(10, 14)):
        counter = (counter + 3) % 16
        others = bus.round(k * P, skip=[Wheel.REAR_LEFT])
        sup.observe([*others, bus.frame(Wheel.REAR_LEFT, k * P, counter=counter)])
        verdict = sup.verdict(FB, Wheel.REAR_LEFT)
        assert verdict is not None
        assert verdict.window_errors == n  # the step before this one's
    problem = sup.problem(FB, Wheel.REAR_LEFT)
    assert problem is not None
    assert problem.rule == reasons.COUNTER_JUMPS
    assert "3 errors in the last 13 frames > max_window_errors 2" in problem.detail


def test_counter_step_explained_by_the_time_gap_is_no_error() -> None:
    """A sender that skipped slots (frames superseded after its own stall) steps its counter
    by as many: in sequence for the time it took."""
    sup, bus = supervisor(), Bus()
    for batch in rounds(bus, 0, 10):
        sup.observe(batch)
    sup.observe([bus.frame(w, 0.15, counter=(9 + 6) % 16) for w in WHEEL_ORDER])
    verdict = sup.verdict(FB, Wheel.FRONT_LEFT)
    assert verdict is not None
    assert verdict.window_errors == 0


def test_a_late_simulator_catching_up_in_bursts_blames_no_board() -> None:
    """One thread sends for all four boards and runs late: it catches up in bursts, stamped
    when sent, the newest frame of each board only.  Every board's counter jumps by the same
    slots within a few ms of bus time, and one board's frame of a burst may leave well after
    the others'.  The other boards' counters explain both: no error, no missed deadline."""
    sup, bus = supervisor(), Bus()
    for batch in rounds(bus, 0, 10):
        sup.observe(batch)
    counter, t = 9, 0.09
    for burst in range(12):
        counter = (counter + 4) % 16  # four slots since the last burst
        t += 0.007
        late = WHEEL_ORDER[burst % 4]  # its frame leaves 45 ms after the others'
        sup.observe([bus.frame(w, t, counter=counter) for w in WHEEL_ORDER if w is not late])
        t += 0.045
        sup.observe([bus.frame(late, t, counter=counter)])
        for key, verdict in sup.verdicts().items():
            assert verdict.state is not StreamState.INVALID, (burst, key, verdict)


def test_one_board_jumping_alone_is_an_error() -> None:
    """The same jumps on one board while the others keep their rhythm: counter errors."""
    sup, bus = supervisor(), Bus()
    for batch in rounds(bus, 0, 10):
        sup.observe(batch)
    counter = 9
    for k in range(10, 15):
        counter = (counter + 4) % 16
        sup.observe(
            [
                *bus.round(k * P, skip=[Wheel.FRONT_LEFT]),
                bus.frame(Wheel.FRONT_LEFT, k * P, counter=counter),
            ]
        )
    problem = sup.problem(FB, Wheel.FRONT_LEFT)
    assert problem is not None
    assert problem.rule == reasons.COUNTER_JUMPS


def test_a_trip_between_two_cycles_is_still_seen() -> None:
    """INVALID and back to INIT within one batch: the cycle still gets the INVALID verdict."""
    sup, bus = supervisor(), Bus()
    for batch in rounds(bus, 0, 10):
        sup.observe(batch)
    batch = []
    for k in range(10, 13):  # three refused frames, then one in sequence
        batch += bus.round(k * P, skip=[Wheel.REAR_LEFT])
        batch.append(bus.frame(Wheel.REAR_LEFT, k * P, error="CrcError"))
    batch.append(bus.frame(Wheel.REAR_LEFT, 13 * P, counter=13))
    sup.observe(batch)
    verdict = sup.verdict(FB, Wheel.REAR_LEFT)
    assert verdict is not None
    assert verdict.state is StreamState.INVALID
    assert verdict.problem is not None
    assert verdict.problem.rule == reasons.FRAMES_CORRUPT
    sup.observe(bus.round(14 * P))
    assert sup.verdict(FB, Wheel.REAR_LEFT).state is StreamState.INIT  # type: ignore[union-attr]


def test_arrivals_already_seen_are_skipped_and_gaps_counted() -> None:
    sup, bus = supervisor(), Bus()
    first = bus.round(0.0)
    sup.observe(first)
    sup.observe(first)  # the next snapshot still holds them
    verdict = sup.verdict(FB, Wheel.FRONT_LEFT)
    assert verdict is not None
    assert verdict.frames == 1
    next(bus.seq)  # one arrival fell out of the handover's window
    sup.observe(bus.round(P))
    assert sup.arrivals_lost == 1


def test_supervisor_from_config_derives_the_periods(robot_config: RobotConfig) -> None:
    sup = Supervisor.from_config(robot_config)
    feedback = sup.rule((StreamKind.FEEDBACK, Wheel.FRONT_LEFT))
    status = sup.rule((StreamKind.STATUS, Wheel.FRONT_LEFT))
    assert feedback.period_s == robot_config.firmware.feedback_period_s
    assert status.period_s == robot_config.firmware.status_period_s
    # config/robot.yaml: (1 + 0.5 + 2) x 10 ms and (1 + 0.5 + 1) x 100 ms.
    assert feedback.detection_s == pytest.approx(0.035)
    assert status.detection_s == pytest.approx(0.25)
    assert sup.verdict(StreamKind.IMU, None) is None  # no IMU configured


@given(
    gaps=st.lists(st.floats(0.005, 0.0149), min_size=5, max_size=60),
    stall_at=st.integers(0, 59),
    stall_s=st.floats(0.0, 2.0),
)
def test_no_board_is_blamed_while_all_keep_their_rhythm(
    gaps: list[float], stall_at: int, stall_s: float
) -> None:
    """Any rhythm within the tolerance, with one stall of every sender anywhere: no verdict
    but VALID once each stream had its frames."""
    sup, bus = supervisor(), Bus()
    t = 0.0
    sup.observe(bus.round(t))
    for i, gap in enumerate(gaps):
        t += gap + (stall_s if i == stall_at else 0.0)
        for w in WHEEL_ORDER:
            counter = None
            if i == stall_at and stall_s > 0:  # the counters step with the slots missed
                counter = (next(bus.counters[w]) + int(stall_s / P)) % 16
            sup.observe([bus.frame(w, t, counter=counter)])
        for key, verdict in sup.verdicts().items():
            assert verdict.state is not StreamState.INVALID, (key, verdict)


@pytest.mark.parametrize(
    "reason",
    [
        Reason("rear_left", reasons.DEADLINE_MISSED, "WheelFeedback", "3 deadlines (x)"),
        Reason("front_left", "fault OVER_TEMPERATURE", "WheelStatus", "latched"),
        Reason("host", reasons.RECEIVE_PATH_DEAD, "receive thread"),
    ],
)
def test_reason_text_has_one_format_and_reads_back(reason: Reason) -> None:
    text = reason.text
    assert text.startswith(f"{reason.source}: {reason.rule} ({reason.message}")
    assert parse_reason(text) == reason
    assert parse_reason(f"arm refused: {text}") == reason
    assert parse_reason(f"arm refused in FAULT: clear faults first ({text})") == reason
    assert parse_reason("not armed") is None
