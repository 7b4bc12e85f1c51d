"""Fixtures of the protocol tests."""

from __future__ import annotations

import contextlib
import logging
import os
import warnings
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager

import pytest

from tests.protocol.cbuild import CBuild, require_tool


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


@pytest.fixture(scope="session")
def c_build(tmp_path_factory: pytest.TempPathFactory) -> CBuild:
    """The session's C programs (compiled once each, on first use; see ``cbuild.py``)."""
    cc = os.environ.get("CC") or require_tool("host", "cc")
    return CBuild(tmp_path_factory.mktemp("c-build"), cc)
