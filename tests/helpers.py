"""Helpers shared by the tests (host and HIL): one way to wait for something to happen."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import pytest

T = TypeVar("T")


def wait_for(
    check: Callable[[], T],
    timeout_s: float = 2.0,
    *,
    what: str | None = None,
    poll_s: float = 0.005,
    alive: Callable[[], None] | None = None,
    detail: Callable[[], str] | None = None,
) -> T:
    """Call ``check`` until it returns something truthy, and return that.

    After ``timeout_s``: with ``what``, the test fails, saying what it waited for (and
    ``detail()``); without, the last (falsy) value is returned, for ``assert wait_for(...), why``.

    :param poll_s: sleep between two checks (0: none, for a ``check`` that blocks by itself).
    :param alive: called before each check (e.g. to fail early when a child process died).
    """
    deadline = time.monotonic() + timeout_s
    while True:
        if alive is not None:
            alive()
        value = check()
        if value:
            return value
        if time.monotonic() > deadline:
            if what is None:
                return value
            extra = f"; {detail()}" if detail is not None else ""
            pytest.fail(f"timed out after {timeout_s:g} s waiting for {what}{extra}")
        if poll_s > 0.0:
            time.sleep(poll_s)
