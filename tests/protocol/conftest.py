"""Fixtures of the protocol tests."""

from __future__ import annotations

import contextlib
import logging
import warnings
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager

import pytest


@pytest.fixture
def no_warnings(
    caplog: pytest.LogCaptureFixture,
) -> Callable[[], AbstractContextManager[None]]:
    """A guard: any warning inside it raises, and it fails if a WARNING record was logged."""

    @contextlib.contextmanager
    def guard() -> Iterator[None]:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with caplog.at_level(logging.DEBUG):
                yield
        assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []

    return guard
