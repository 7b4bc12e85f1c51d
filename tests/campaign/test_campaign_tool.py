"""tools/campaign: the scenario file, the bounds from the configuration, the checker, and the
in-process campaign itself (issue 14, Deliver 3; docs/campaign.md)."""

from __future__ import annotations

import dataclasses
import importlib.util
import re
from pathlib import Path
from typing import Any

import pytest

from mecanum_drive.config import RobotConfig
from tests.campaign import campaign_tool

tool: Any = campaign_tool.load()

#: The issue's list, each with the scenario names that cover it.
ISSUE_LIST = {
    "each board silent": [
        "front_left silent",
        "front_right silent",
        "rear_left silent",
        "rear_right silent",
    ],
    "feedback-only silent": ["feedback-only silent"],
    "status-only silent": ["status-only silent"],
    "latched board faults": [
        "latched over-current",
        "latched encoder fault",
        "latched over-temperature (cause persists)",
    ],
    "stuck counter": ["stuck counter"],
    "counter jump": ["counter jump"],
    "CRC storm": ["CRC storm"],
    "short-frame storm": ["short-frame storm"],
    "board reboot": ["board reboot"],
    "board latency": ["board latency"],
    "setpoints stop": ["setpoints stop"],
    "client killed mid-drive": ["client killed mid-drive"],
    "e-stop via API and via bus": ["e-stop via API", "e-stop via bus"],
    "host transmit dead": ["host transmit dead"],
    "host receive thread hung": ["host receive thread hung"],
    "control cycle exception": ["control cycle exception"],
    "daemon SIGSTOP / SIGCONT": ["daemon SIGSTOP / SIGCONT"],
    "daemon SIGKILL, SIGTERM, SIGHUP": ["daemon SIGKILL", "daemon SIGTERM", "daemon SIGHUP"],
    "wrong firmware major": ["wrong firmware major"],
    "bus-off": ["bus-off"],
}

#: The in-process scenarios ./tools/test runs: one of each rule and each host check (the whole
#: in-process list takes about 60 s on this 2-core machine under the other engineers' load,
#: twice the budget; `tools/campaign` runs all of them).
QUICK = (
    "rear_left silent",
    "status-only silent",
    "latched over-current",
    "stuck counter",
    "CRC storm",
    "client killed mid-drive",
    "e-stop via API",
    "e-stop via bus",
    "host transmit dead",
    "host receive thread hung",
    "control cycle exception",
    "wrong firmware major",
    "bus-off",
)


@pytest.fixture(scope="module")
def campaign() -> Any:
    return tool.load_campaign(tool.DEFAULT_SCENARIOS)


def row(**changes: Any) -> Any:
    """A fabricated row that passes; ``changes`` spoil it."""
    good = tool.Row(
        scenario="front_left silent",
        mode="in_process",
        expected_state="FAULT",
        expected_reason=r"^front_left: deadline missed \(WheelFeedback: ",
        bound_s=0.215,
        detect_bound_s=0.05,
        state="FAULT",
        reason="front_left: deadline missed (WheelFeedback: 3 deadlines of 10 ms missed)",
        detected_s=0.04,
        rest_s=0.16,
    )
    return dataclasses.replace(good, **changes)


def test_scenario_file_covers_the_issue_list(campaign: Any) -> None:
    names = {s.name for s in campaign.scenarios}
    missing = {item: [n for n in want if n not in names] for item, want in ISSUE_LIST.items()}
    assert not {k: v for k, v in missing.items() if v}


def test_scenario_file_draws_random_wheels_from_the_seed() -> None:
    a = tool.load_campaign(tool.DEFAULT_SCENARIOS, seed=1)
    b = tool.load_campaign(tool.DEFAULT_SCENARIOS, seed=1)
    assert a == b
    for scenario in a.scenarios:
        wheel = scenario.fields.get("wheel")
        if wheel is not None:
            assert wheel in tool.WHEELS
            assert "{wheel}" not in scenario.reason


def test_bad_scenario_file_names_every_problem() -> None:
    data = {
        "seed": "x",
        "scenarios": [
            {
                "name": "a",
                "fault": {"nonsense": {}},
                "expect": {"state": "FAULT", "reason": "x"},
                "bound": ["stop_ramp"],
            },
            {
                "name": "b",
                "fault": {"sim": {}},
                "expect": {"state": "GONE", "reason": "x"},
                "bound": ["soon"],
                "colour": 1,
            },
        ],
    }
    with pytest.raises(tool.CampaignError) as info:
        tool.parse_campaign(data, "campaign.yaml")
    text = str(info.value)
    for expected in (
        "seed: got 'x'",
        "scenarios[0].fault: got {'nonsense': {}}",
        "scenarios[1].expect.state: got 'GONE'",
        "scenarios[1].bound: got ['soon']",
        "scenarios[1].colour: unknown key",
    ):
        assert expected in text


def test_checker_passes_a_good_row() -> None:
    assert tool.check(row()) == []


def test_checker_fails_a_row_whose_reason_does_not_match() -> None:
    problems = tool.check(row(reason="front_left: feedback stale (WheelFeedback: 0.21 s)"))
    assert len(problems) == 1
    assert "does not match" in problems[0]


def test_checker_fails_a_row_whose_bound_is_missed() -> None:
    problems = tool.check(row(rest_s=0.3))
    assert problems == ["wheels below 0.1 rad/s after 0.300 s > bound 0.215 s"]
    assert tool.check(row(rest_s=None)) == ["wheels never below 0.1 rad/s"]


def test_checker_fails_a_row_in_the_wrong_state_or_with_an_error() -> None:
    assert tool.check(row(state="ACTIVE")) == ["state ACTIVE, expected FAULT"]
    assert tool.check(row(error="RuntimeError: boom")) == ["error: RuntimeError: boom"]


def test_table_marks_the_failed_rows() -> None:
    text = tool.table([row(), row(scenario="late", rest_s=0.5)])
    lines = text.splitlines()
    assert re.search(r"^front_left silent .* ok ", lines[2])
    assert re.search(r"^late .* NO ", lines[3])
    assert "  ! late: wheels below 0.1 rad/s after 0.500 s > bound 0.215 s" in lines


def test_silent_board_bound_is_three_periods_plus_budget_plus_stop_ramp(
    robot_config: RobotConfig,
) -> None:
    """Default config: (3 + 2) x 10 ms = 50 ms; the stop ramp is one 10 ms cycle for the
    DISARM, then 5.2 rad/s at 100 rad/s^2 (52 ms) behind a 30 ms motor, which lags 3 rad/s
    and then decays below 0.1 rad/s in 30 ms x ln(30) = 102 ms."""
    terms = tool.bound_terms(robot_config, (0.4, 0.0, 0.0))
    assert terms["feedback_deadline"] == pytest.approx(0.05)
    wheel = tool.drive_wheel_speed_radps(robot_config, (0.4, 0.0, 0.0))
    assert wheel == pytest.approx(0.4 / robot_config.geometry.wheel_radius_m)
    ramp = 0.01 + wheel / 100.0 + 0.03 * __import__("math").log(3.0 / 0.1)
    assert terms["stop_ramp"] == pytest.approx(ramp)


def test_bounds_follow_a_slower_configuration(robot_config: RobotConfig) -> None:
    """The HIL guest's config (feedback at 20 Hz, loop at 50 Hz): the same file, bounds of
    its own."""
    slow = robot_config.replace(
        firmware=dataclasses.replace(robot_config.firmware, feedback_period_s=0.05),
        control=dataclasses.replace(robot_config.control, loop_hz=50.0),
    )
    terms = tool.bound_terms(slow, (0.4, 0.0, 0.0))
    assert terms["feedback_deadline"] == pytest.approx(0.25)
    assert terms["loop"] == pytest.approx(0.04)
    assert tool.seconds({"feedback_periods": 40}, slow) == pytest.approx(2.0)


@pytest.mark.integration
@pytest.mark.slow
def test_in_process_campaign_every_row_within_its_bound(
    campaign: Any, robot_config: RobotConfig, tmp_path: Path
) -> None:
    """The short in-process campaign: each row in its state, its reason matching, the wheels
    below 0.1 rad/s within its bound (rows spoilt by a stall of this process are measured
    again, at most twice, and say so)."""
    quick = dataclasses.replace(
        campaign, scenarios=tuple(s for s in campaign.scenarios if s.name in QUICK)
    )
    assert len(quick.scenarios) == len(QUICK)
    target = tool.InProcessTarget(robot_config, tmp_path)
    try:
        rows = tool.run_campaign(target, quick)
    finally:
        target.close()
    report = tool.table(rows)
    assert [r.scenario for r in rows] == [s.name for s in quick.scenarios], report
    assert all(not tool.check(r) for r in rows), report


@pytest.mark.integration
@pytest.mark.slow
def test_processes_campaign_on_udp_multicast(campaign: Any, tmp_path: Path) -> None:
    """The processes mode (``mecanum-drive run`` + ``mecanum-drive sim``) where no vcan exists:
    python-can's udp_multicast on loopback, a group of this test's own (msgpack, which
    udp_multicast needs, is in the ``test`` extra; without it this fails, never skips)."""
    import os

    assert importlib.util.find_spec("msgpack") is not None, (
        "python-can's udp_multicast needs msgpack: pip install -e '.[test]'"
    )

    group = f"239.74.{os.getpid() % 200 + 10}.{os.getppid() % 200 + 10}"
    wanted = (
        "rear_right silent",
        "client killed mid-drive",
        "daemon SIGSTOP / SIGCONT",
        "daemon SIGTERM",
        "daemon SIGKILL",
    )
    some = dataclasses.replace(
        campaign, scenarios=tuple(s for s in campaign.scenarios if s.name in wanted)
    )
    target = tool.ProcessTarget(
        tool.REPO_ROOT / "config" / "robot.yaml",
        tmp_path,
        interface="udp_multicast",
        channel=group,
    )
    try:
        rows = tool.run_campaign(target, some)
    finally:
        target.close()
    report = tool.table(rows)
    assert [r.scenario for r in rows] == list(wanted), report
    assert all(not tool.check(r) for r in rows), report
