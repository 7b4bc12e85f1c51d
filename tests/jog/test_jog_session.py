"""``jog --direct``: the daemon's wiring and the daemon's odometry payload, with the simulated
firmware in this process."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator
from typing import Any

import pytest

from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.jog.session import DirectSession
from mecanum_drive.odometry.estimator import Odometry
from mecanum_drive.odometry.feed import odometry_to_dict
from tests.helpers import wait_for


def _keys(data: dict[str, Any], prefix: str = "") -> set[str]:
    """Every key path of a nested dict."""
    keys = set()
    for key, value in data.items():
        keys.add(prefix + key)
        if isinstance(value, dict):
            keys |= _keys(value, f"{prefix}{key}.")
    return keys


@pytest.fixture
def session(robot_config: RobotConfig) -> Iterator[DirectSession]:
    # Tolerant of a loaded machine: a late status frame must not fault the drive mid-test.
    health = dataclasses.replace(robot_config.health, status_timeout_s=1.0, feedback_timeout_s=0.5)
    direct = DirectSession(robot_config.replace(health=health), simulate=True)
    yield direct
    direct.close()


@pytest.mark.integration  # the jog's own control loop and the simulated boards, in threads
def test_direct_session_publishes_the_daemons_odometry(
    robot_config: RobotConfig, session: DirectSession
) -> None:
    assert session.description.startswith("direct, simulated firmware on virtual:")
    # The same payload as the daemon's odometry topic (odometry_to_dict), so the jog screen
    # reads the same keys from either.
    expected = _keys(odometry_to_dict(Odometry.from_config(robot_config).snapshot()))
    assert _keys(session.status()["odometry"]) == expected
    assert wait_for(lambda: session.status()["odometry"]["initialized"], 3.0)
    session.arm()
    assert wait_for(lambda: session.status()["state"] == "ACTIVE", 3.0), session.status()
    end = time.monotonic() + 0.6
    while time.monotonic() < end:
        session.set_twist(Twist(0.3, 0.0, 0.0))
        time.sleep(0.05)
    session.set_twist(Twist(0.0, 0.0, 0.0))
    assert wait_for(lambda: session.status()["odometry"]["pose"]["x"] > 0.05, 3.0)
    session.reset_odometry()  # applied by the loop at its next cycle, as in the daemon
    assert wait_for(lambda: abs(session.status()["odometry"]["pose"]["x"]) < 0.01, 2.0)
