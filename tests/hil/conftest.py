"""Fixtures for the hardware-in-the-loop suite on a real SocketCAN vcan bus.

The suite runs through ``tools/hil`` (natively or in a throw-away VM, see ``docs/hil.md``).
Fixtures:

- ``vcan_channel``: the channel name from ``MECANUM_VCAN_CHANNEL`` (default ``vcan0``), checked
  to be a CAN interface that is up and opens with python-can's ``socketcan`` interface. When it
  is not usable the test FAILS under ``CI=true`` or ``MECANUM_HIL_REQUIRE=1`` (tools/hil sets
  it) and is skipped with the reason otherwise.
- ``open_bus``: opens ``socketcan`` buses on that channel and shuts every one down at teardown.
- ``start_process``: starts a child with the repo's interpreter (by default
  ``.venv/bin/python -m mecanum_drive ARGS``), logs its stdout/stderr to files, shows its stderr
  in the report of a failed test, and always kills and reaps it (its whole process group).
- ``start_module_process``: the same for children shared by every test of a module (a daemon
  and a simulator started once, because each child costs tens of seconds of imports in the
  VM); stopped when the module's last test is done, their stderr shown in the report of any
  failed test of the module.
- ``board_implementation``: the wheel boards' firmware the drive scenarios run against, once
  each (module scope): ``python`` (``mecanum-drive sim``) and ``c`` (``board_host``, the C
  firmware of ``firmware_proto/c/board``); ``c_board_host`` builds that program once per
  session (``cc``, installed by ``tools/c-toolchain`` when missing).
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Generator, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import can
import pytest
from hil_process import LoggedProcess, stop_process

from tests.protocol.cbuild import BOARD_DIR, BOARD_SOURCES, CBuild, require_tool

REPO_ROOT = Path(__file__).resolve().parents[2]
#: The interpreter children run with: the project's virtualenv, as tools/hil uses it.
HIL_PYTHON = (
    str(REPO_ROOT / ".venv" / "bin" / "python")
    if (REPO_ROOT / ".venv" / "bin" / "python").exists()
    else sys.executable
)
DEFAULT_CHANNEL = "vcan0"
#: Seconds a child gets to exit after SIGTERM before SIGKILL (generous: emulated guests are slow).
TERMINATE_GRACE_S = 10.0
#: Lines of a child's stderr shown in a failed test's report.
STDERR_TAIL_LINES = 200
#: Starts the one-line summary of each failure (tools/hil repeats these lines at its end).
FAILURE_MARK = "HIL-FAILED"

_ARPHRD_CAN = 280  # /sys/class/net/<if>/type of a CAN interface (linux/if_arp.h)
_IFF_UP = 0x1  # /sys/class/net/<if>/flags bit (linux/if.h)

_PROCESSES_KEY = pytest.StashKey[list[LoggedProcess]]()
#: The wheel boards' firmware the drive scenarios run against (``board_implementation``).
BOARD_IMPLEMENTATIONS = ("python", "c")


def channel_required() -> bool:
    """Return whether an unusable channel must fail the suite instead of skipping it."""
    return os.environ.get("CI", "").lower() in {"true", "1"} or (
        os.environ.get("MECANUM_HIL_REQUIRE") == "1"
    )


def channel_problem(channel: str) -> str | None:
    """Return why ``channel`` cannot carry the suite's frames, or ``None`` when it can.

    :param channel: network interface name, e.g. ``vcan0``.
    """
    sysfs = Path("/sys/class/net") / channel
    if not sysfs.exists():
        return f"no network interface {channel!r} (create it: sudo tools/vcan-setup {channel})"
    if int((sysfs / "type").read_text()) != _ARPHRD_CAN:
        return f"{channel!r} is not a CAN interface"
    if not int((sysfs / "flags").read_text(), 16) & _IFF_UP:
        return f"{channel!r} is down (sudo ip link set up {channel})"
    try:
        can.Bus(interface="socketcan", channel=channel).shutdown()
    except (OSError, can.CanError) as exc:
        return f"python-can cannot open socketcan channel {channel!r}: {exc}"
    return None


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """Return the usable vcan channel name from ``MECANUM_VCAN_CHANNEL``; fail or skip if none."""
    channel = os.environ.get("MECANUM_VCAN_CHANNEL", DEFAULT_CHANNEL)
    problem = channel_problem(channel)
    if problem is not None:
        message = f"vcan channel {channel!r} (MECANUM_VCAN_CHANNEL) is not usable: {problem}"
        if channel_required():
            pytest.fail(f"{message} [CI/tools/hil: failing, not skipping]", pytrace=False)
        pytest.skip(message)
    return channel


@pytest.fixture
def open_bus(vcan_channel: str) -> Iterator[Callable[..., can.BusABC]]:
    """Yield ``open_bus(**kwargs)``: a socketcan bus on the vcan channel, shut down at teardown.

    Keyword arguments go to :class:`can.Bus` (``can_filters``, ``receive_own_messages``, ...).
    """
    buses: list[can.BusABC] = []

    def _open(**kwargs: Any) -> can.BusABC:
        kwargs.setdefault("channel", vcan_channel)
        bus = can.Bus(interface="socketcan", **kwargs)
        buses.append(bus)
        return bus

    yield _open
    for bus in reversed(buses):
        bus.shutdown()


def spawn(
    processes: list[LoggedProcess],
    directory: Path,
    args: Sequence[str | os.PathLike[str]],
    *,
    module: str | None = "mecanum_drive",
    env: Mapping[str, str] | None = None,
    label: str | None = None,
) -> LoggedProcess:
    """Start ``HIL_PYTHON -m module *args`` with its output in ``directory``; append it to
    ``processes`` (see ``start_process``)."""
    argv = [HIL_PYTHON, *(["-m", module] if module else []), *(os.fspath(a) for a in args)]
    first = os.fspath(args[0]) if args else ""
    name = label or module or (Path(first).stem if first[:1] not in ("", "-") else "python")
    index = len(processes)
    stdout_path = directory / f"proc{index}-{name}.stdout"
    stderr_path = directory / f"proc{index}-{name}.stderr"
    child_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    with stdout_path.open("wb") as out, stderr_path.open("wb") as err:
        process = LoggedProcess(
            argv,
            cwd=REPO_ROOT,
            env=child_env,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=err,
            start_new_session=True,
        )
    process.label = name
    process.stdout_path = stdout_path
    process.stderr_path = stderr_path
    processes.append(process)
    return process


@pytest.fixture
def start_process(
    request: pytest.FixtureRequest, tmp_path: Path
) -> Iterator[Callable[..., LoggedProcess]]:
    """Yield ``start_process(args, *, module="mecanum_drive", env=None, label=None)``.

    Starts ``HIL_PYTHON -m module *args`` (``module=None``: ``HIL_PYTHON *args``, for a script)
    in the repo root, in its own process group, with ``PYTHONUNBUFFERED=1`` and ``env`` laid
    over the current environment. Returns the :class:`LoggedProcess` (a ``Popen``). At teardown
    every child is terminated (SIGTERM, then SIGKILL after ``TERMINATE_GRACE_S``) and reaped; a
    failed test's report shows each child's stderr.
    """
    processes: list[LoggedProcess] = []
    request.node.stash[_PROCESSES_KEY] = processes

    def _start(
        args: Sequence[str | os.PathLike[str]],
        *,
        module: str | None = "mecanum_drive",
        env: Mapping[str, str] | None = None,
        label: str | None = None,
    ) -> LoggedProcess:
        return spawn(processes, tmp_path, args, module=module, env=env, label=label)

    yield _start
    for process in reversed(processes):
        stop_process(process, TERMINATE_GRACE_S)


@pytest.fixture(scope="module")
def start_module_process(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Callable[..., LoggedProcess]]:
    """Yield ``start_module_process(args, ...)``: ``start_process`` for the whole module.

    The children live until the module's last test has finished (then SIGTERM, SIGKILL after
    ``TERMINATE_GRACE_S``, reaped); the report of every failed test of the module shows their
    stderr.
    """
    processes: list[LoggedProcess] = []
    request.node.stash[_PROCESSES_KEY] = processes  # the module's node
    directory = tmp_path_factory.mktemp("children")

    def _start(
        args: Sequence[str | os.PathLike[str]],
        *,
        module: str | None = "mecanum_drive",
        env: Mapping[str, str] | None = None,
        label: str | None = None,
    ) -> LoggedProcess:
        return spawn(processes, directory, args, module=module, env=env, label=label)

    yield _start
    for process in reversed(processes):
        stop_process(process, TERMINATE_GRACE_S)


@pytest.fixture(scope="module", params=BOARD_IMPLEMENTATIONS)
def board_implementation(request: pytest.FixtureRequest) -> str:
    """The board firmware a module's rig runs: ``python`` or ``c`` (the module runs once each)."""
    implementation: str = request.param
    return implementation


@pytest.fixture(scope="session")
def c_board_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``board_host`` (firmware_proto/c/board/host), built once per session."""
    cc = os.environ.get("CC") or require_tool("host", "cc")
    host = BOARD_DIR / "host"
    build = CBuild(tmp_path_factory.mktemp("c-board-host"), cc)
    return build.program(
        "board_host",
        (*BOARD_SOURCES, host / "motor.c", host / "board_host.c"),
        include=(host,),
        std="c11",
    )


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    """Attach the stderr of the test's (and its module's) children to a failed phase."""
    report: pytest.TestReport = yield
    if report.failed:
        # The test's own children, then those of its module (start_module_process).
        children = [
            p for node in reversed(item.listchain()) for p in node.stash.get(_PROCESSES_KEY, [])
        ]
        for process in children:
            lines = process.stderr_text().splitlines()[-STDERR_TAIL_LINES:]
            state = "running" if process.poll() is None else f"exit status {process.returncode}"
            report.sections.append(
                (
                    f"stderr of child {process.label!r} ({state}; {process.stderr_path})",
                    "\n".join(lines) or "(empty)",
                )
            )
        _show_now(item.config, report)
    return report


def _show_now(config: pytest.Config, report: pytest.TestReport) -> None:
    """Print a failure as it happens, not only in the summary at the end: in the VM, a run
    killed at its time limit (tools/hil, exit 13) never reaches the summary, and the failures
    before the kill are what explains it."""
    terminal = config.pluginmanager.get_plugin("terminalreporter")
    if terminal is None:
        return
    terminal.write_line("")
    terminal.write_sep(
        "!", f"{report.nodeid} failed ({report.when}); details now, summary at the end"
    )
    terminal.write_line(report.longreprtext)
    for title, text in report.sections:
        terminal.write_sep("-", title)
        terminal.write_line(text)
    # Last, one line that tools/hil repeats at the very end of its output (where a CI log's
    # tail shows it): the children's stderr above can be hundreds of lines.
    terminal.write_line(f"{FAILURE_MARK} {report.nodeid} ({report.when}): {_reason(report)}")


def _reason(report: pytest.TestReport) -> str:
    """The failure's own message in one line: pytest's ``E`` lines, else its last line."""
    lines = report.longreprtext.splitlines()
    message = [line[1:].strip() for line in lines if line.startswith("E ")]
    text = " / ".join(message) if message else (lines[-1] if lines else "(no message)")
    return text if len(text) <= 600 else text[:600] + "..."
