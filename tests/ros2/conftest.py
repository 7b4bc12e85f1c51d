"""The ROS 2 tests need the ``ros2`` extra (tools/_venv.sh installs it).  Without it they skip on
a developer's machine and fail under ``CI=true``: CI must never pass without running them."""

from __future__ import annotations

import os

import pytest


def require(*modules: str) -> None:
    """Import ``modules`` or skip (fail under ``CI=true``), naming what to install."""
    import importlib

    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            why = f"{name} is not installed ({exc}): pip install -e '.[test,ros2,mcap,foxglove]'"
            if os.environ.get("CI") == "true":
                pytest.fail(f"CI=true and {why}", pytrace=False)
            pytest.skip(why, allow_module_level=True)
