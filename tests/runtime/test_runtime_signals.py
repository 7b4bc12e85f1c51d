"""The signal helper: a flag and a self-pipe, the main-thread guard, handlers restored."""

from __future__ import annotations

import os
import signal
import threading
import time

from mecanum_drive.runtime.signals import STOP_SIGNALS, ExitRequest, signal_name


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def test_signals_stop_signals_include_sighup() -> None:
    assert set(STOP_SIGNALS) == {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}


def test_signals_set_by_code_is_seen_and_records_no_signal() -> None:
    request = ExitRequest()
    assert not request.is_set()
    assert request.wait(0.0) is False
    request.set()
    assert request.is_set()
    assert request.wait(10.0) is True  # at once: the flag is checked before sleeping
    assert request.first_signal is None
    request.close()


def test_signals_a_signal_sets_it_and_the_old_handler_comes_back() -> None:
    seen: list[int] = []
    previous = signal.signal(signal.SIGUSR1, lambda signum, _frame: seen.append(signum))
    try:
        request = ExitRequest((signal.SIGUSR1,))
        with request.capture() as captured:
            assert captured is request
            os.kill(os.getpid(), signal.SIGUSR1)
            os.kill(os.getpid(), signal.SIGUSR1)
            assert request.is_set()
            assert request.received == [signal.SIGUSR1, signal.SIGUSR1]
            assert request.first_signal == signal.SIGUSR1
        assert seen == []  # ours handled both
        os.kill(os.getpid(), signal.SIGUSR1)
        assert seen == [signal.SIGUSR1]  # the previous handler is back
    finally:
        signal.signal(signal.SIGUSR1, previous)


def test_signals_wait_wakes_at_once_on_a_signal() -> None:
    request = ExitRequest((signal.SIGALRM,))
    with request.capture():
        started = time.monotonic()
        signal.setitimer(signal.ITIMER_REAL, 0.05)
        try:
            assert request.wait(10.0) is True
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
        # Woken by the pipe about 0.05 s in, not at the 10 s timeout (slack for a loaded host).
        assert time.monotonic() - started < 5.0
    assert request.received == [signal.SIGALRM]


def test_signals_capture_closes_the_pipe() -> None:
    before = _open_fds()
    request = ExitRequest((signal.SIGUSR1,))
    with request.capture():
        request.wait(0.0)  # opens the pipe
        assert _open_fds() == before + 2
    assert _open_fds() == before


def test_signals_capture_outside_the_main_thread_installs_nothing() -> None:
    handler_before = signal.getsignal(signal.SIGUSR1)
    result: list[object] = []

    def body() -> None:
        request = ExitRequest((signal.SIGUSR1,))
        with request.capture():  # signal.signal() would raise ValueError here
            result.append(signal.getsignal(signal.SIGUSR1))
            request.set()
            result.append(request.wait(0.0))

    thread = threading.Thread(target=body)
    thread.start()
    thread.join(10.0)
    assert result == [handler_before, True]


def test_signals_signal_name() -> None:
    assert signal_name(signal.SIGHUP) == "SIGHUP"
    assert signal_name(12345) == "12345"
