"""The host's own checks, cause first: stall, receive path, transmit path, bus-off."""

from __future__ import annotations

import dataclasses

from mecanum_drive.command import reasons
from mecanum_drive.command.host_monitor import HostMonitor, HostSample
from mecanum_drive.config import RobotConfig

PERIOD = 0.01


def monitor(robot_config: RobotConfig) -> HostMonitor:
    return HostMonitor.from_config(robot_config)


def test_quiet_host_has_no_problem(robot_config: RobotConfig) -> None:
    mon = monitor(robot_config)
    for i in range(100):
        t = i * PERIOD
        assert mon.check(HostSample(t, PERIOD, t - 0.005)) == ()
        mon.record_send(t, 0)
    counters = mon.counters()
    assert counters.stalls == 0
    assert counters.max_gap_s == PERIOD


def test_a_stall_comes_first_and_excuses_the_receiver(robot_config: RobotConfig) -> None:
    """A 1.5 s stop of the process: the receive thread did not run either."""
    mon = monitor(robot_config)
    found = mon.check(HostSample(10.0, 1.5, 8.5))
    assert [r.rule for r in found] == [reasons.STALLED]
    assert found[0].text.startswith(
        "host: stalled (control cycle: 1.500 s between two cycles > "
        "firmware.command_timeout_s 0.1 s"
    )
    # The next cycle, on time: a receive thread that still has not woken is dead.
    found = mon.check(HostSample(10.01, PERIOD, 8.5))
    assert [r.rule for r in found] == [reasons.RECEIVE_PATH_DEAD]
    assert mon.counters().stalls == 1


def test_short_stall_is_no_fault_and_does_not_blame_the_receiver(
    robot_config: RobotConfig,
) -> None:
    """A 90 ms stop (under the boards' 100 ms watchdog): the receive thread's heartbeat is
    as old as the stall plus its 20 ms wait, more than a receiver timeout of 0.1 s."""
    health = dataclasses.replace(robot_config.health, receiver_timeout_s=0.1)
    mon = monitor(robot_config.replace(health=health))
    assert mon.check(HostSample(5.0, 0.09 + PERIOD, 5.0 - 0.09 - 0.02 - PERIOD)) == ()
    # Without the stall, the same heartbeat is a dead receive path.
    assert mon.check(HostSample(5.01, PERIOD, 5.0 - 0.09 - 0.02 - PERIOD)) != ()


def test_hung_receiver_is_named_after_its_timeout(robot_config: RobotConfig) -> None:
    mon = monitor(robot_config)
    timeout = robot_config.health.receiver_timeout_s
    assert mon.check(HostSample(1.0, PERIOD, 1.0 - timeout)) == ()
    found = mon.check(HostSample(1.0 + PERIOD, PERIOD, 1.0 - timeout))
    assert [r.rule for r in found] == [reasons.RECEIVE_PATH_DEAD]
    assert found[0].source == "host"


def test_send_failures_beyond_the_budget_in_the_window(robot_config: RobotConfig) -> None:
    """Five frames a cycle failing: the budget (8) is exceeded on the second cycle, long
    before the boards' 100 ms watchdog; failures older than the window expire."""
    mon = monitor(robot_config)
    mon.record_send(0.0, 5)
    assert mon.check(HostSample(0.01, PERIOD, 0.01)) == ()
    mon.record_send(0.01, 5)
    found = mon.check(HostSample(0.02, PERIOD, 0.02, last_error="send: [Errno 100] down"))
    assert [r.rule for r in found] == [reasons.CANNOT_TRANSMIT]
    assert found[0].text == (
        "host: cannot transmit (WheelCommand: 10 frames failed to send within 0.1 s > "
        "supervision.transmit_error_budget 8; last: send: [Errno 100] down)"
    )
    assert mon.counters().transmit_failures_in_window == 10
    assert mon.check(HostSample(0.2, PERIOD, 0.2)) == ()  # the window moved on
    # Sporadic failures (one every 20 ms: at most 6 within the window) stay within budget.
    for i in range(30):
        mon.record_send(1.0 + i * 0.02, 1)
    assert mon.check(HostSample(1.6, PERIOD, 1.6)) == ()


def test_bus_off_now_and_bus_off_between_two_cycles(robot_config: RobotConfig) -> None:
    mon = monitor(robot_config)
    found = mon.check(HostSample(1.0, PERIOD, 1.0, bus_off=True, bus_off_count=1))
    assert [r.rule for r in found] == [reasons.BUS_OFF]
    assert found[0].source == "bus"
    assert mon.check(HostSample(1.01, PERIOD, 1.01, bus_off=False, bus_off_count=1)) == ()
    # Bus-off and restart (restart-ms) both between two cycles: still seen once.
    found = mon.check(HostSample(1.02, PERIOD, 1.02, bus_off=False, bus_off_count=2))
    assert [r.rule for r in found] == [reasons.BUS_OFF]
    assert "went bus-off and restarted" in found[0].detail
    assert mon.check(HostSample(1.03, PERIOD, 1.03, bus_off_count=2)) == ()
