"""Shared fixtures: the default configuration and a fixture that fails a test leaving a bus open."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from mecanum_drive.config import RobotConfig, load_config

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = REPO_ROOT / "config" / "robot.yaml"


def pytest_configure(config: pytest.Config) -> None:
    """Hypothesis's profiles, before any test module is imported; only where its plugin runs:
    the HIL guest turns it off (``-p no:hypothesispytest``), since importing hypothesis costs
    a minute there and no HIL test uses it."""
    if not config.pluginmanager.has_plugin("hypothesispytest"):
        return
    from hypothesis import settings

    settings.register_profile("ci", max_examples=200, deadline=None, derandomize=True)
    settings.register_profile("dev", max_examples=100, deadline=None)
    settings.register_profile("thorough", max_examples=5000, deadline=None)
    settings.load_profile(
        os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") == "true" else "dev")
    )


@pytest.fixture
def robot_config() -> RobotConfig:
    """The documented default configuration, config/robot.yaml."""
    return load_config(DEFAULT_CONFIG)


@pytest.fixture(autouse=True)
def _no_open_buses() -> Iterator[None]:
    """Fail a test that leaves a python-can bus open (as python-can's own conftest does)."""
    try:
        import can
    except ImportError:  # pragma: no cover - python-can is a hard dependency
        yield
        return
    created: list[can.BusABC] = []
    original_init = can.BusABC.__init__

    def tracking_init(self: can.BusABC, *args: object, **kwargs: object) -> None:
        created.append(self)
        original_init(self, *args, **kwargs)  # type: ignore[arg-type]

    can.BusABC.__init__ = tracking_init  # type: ignore[method-assign]
    try:
        yield
    finally:
        can.BusABC.__init__ = original_init  # type: ignore[method-assign]
    still_open = [bus for bus in created if not getattr(bus, "_is_shutdown", True)]
    for bus in still_open:
        bus.shutdown()
    assert not still_open, f"test left {len(still_open)} CAN bus(es) open: {still_open}"
