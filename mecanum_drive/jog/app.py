"""The jog tool's curses shell: keys in, screen out, and a safe exit whatever ends it.

Three threads: this one reads keys (``getch`` with a short timeout, so input is never blocked
for long) and draws; :class:`~mecanum_drive.jog.sender.CommandSender` sends the twist and the
commands; :class:`~mecanum_drive.jog.poller.StatusPoller` fetches the status.  The terminal is in
raw mode: Ctrl-C arrives as a key (quit now), Ctrl-Z cannot suspend the jog while the robot
moves.  SIGHUP (the terminal or the SSH link closed), SIGTERM and SIGINT end the jog the same
way as quitting: the sender stops, zero is sent, the drive is disarmed (``jog.disarm_on_exit``),
the session is closed.  The quit request is :class:`~mecanum_drive.runtime.signals.ExitRequest`,
which a signal handler may set (a ``threading.Event`` takes a lock: a signal arriving while the
UI thread is inside ``Event.set`` would deadlock the handler against it).
"""

from __future__ import annotations

import contextlib
import curses
import enum
import logging
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

from mecanum_drive.config import RobotConfig
from mecanum_drive.core.se2 import Twist
from mecanum_drive.jog.command import JogCommand
from mecanum_drive.jog.deadman import Deadman
from mecanum_drive.jog.keymap import (
    KEY_CTRL_C,
    KEY_ESC,
    KEY_RESIZE,
    Command,
    initial_speeds,
    speed_range,
)
from mecanum_drive.jog.poller import StatusPoller
from mecanum_drive.jog.screen import LinkView, Style, lookup, render
from mecanum_drive.jog.sender import CommandSender
from mecanum_drive.jog.session import DriveSession
from mecanum_drive.runtime.signals import STOP_SIGNALS, ExitRequest

log = logging.getLogger(__name__)

#: How long one ``getch`` waits, ms: bounds the key-to-action latency of the UI thread.
GETCH_TIMEOUT_MS = 10
#: Esc is a prefix of the arrow keys' escape sequences: wait this long (ms) to tell them apart.
ESC_DELAY_MS = 25
#: Zero twists sent on exit (a lost one must not leave the last twist standing).
EXIT_ZERO_SENDS = 3

_CTRL_C = 3
_ESC = 27


class Prompt(enum.Enum):
    """A question on the bottom line, answered with y (anything else cancels)."""

    QUIT = "Quit the jog? The robot stops.  y = yes, any other key = no"
    CLEAR_ESTOP = "Clear the E-STOP and arm?  y = yes, any other key = no"


def key_name(ch: int, keyname: Callable[[int], bytes] = curses.keyname) -> str | None:
    """The key string of a ``getch`` code (see :mod:`~mecanum_drive.jog.keymap`); None for none."""
    if ch < 0:
        return None
    if ch == _CTRL_C:
        return KEY_CTRL_C
    if ch == _ESC:
        return KEY_ESC
    if ch == curses.KEY_RESIZE:
        return KEY_RESIZE
    if ch < 256:
        return chr(ch)
    try:
        return keyname(ch).decode("ascii", "replace")
    except ValueError:
        return f"KEY_{ch}"


class JogApp:
    """The jog: keyboard, screen, sender and status threads around one :class:`DriveSession`.

    :param session: the drive; closed by :meth:`run`.
    :param cfg: the configuration (``jog`` and ``limits``).
    """

    def __init__(
        self,
        session: DriveSession,
        cfg: RobotConfig,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        jog = cfg.jog
        self._session = session
        self._cfg = cfg
        self._clock = clock
        self._bounds = speed_range(jog, cfg.limits)
        self._lock = threading.Lock()
        self._command = JogCommand(
            initial_speeds(jog, cfg.limits),
            self._bounds,
            Deadman(jog.deadman_timeout_s, jog.repeat_timeout_s),
        )
        self._sender = CommandSender(session, self._twist_source, jog.send_hz, clock=clock)
        self._poller = StatusPoller(session, jog.status_hz, clock=clock)
        self._draw_period_s = 1.0 / jog.status_hz
        self._quit = ExitRequest(STOP_SIGNALS)
        self._prompt: Prompt | None = None
        self._show_help = True
        self._colors: dict[Style, int] = {}

    # -- thread-safe pieces ----------------------------------------------------------------------

    def _twist_source(self, now_s: float) -> tuple[Twist, float | None]:
        with self._lock:
            return self._command.twist(now_s), self._command.expires_s()

    def request_quit(self, signum: int | None = None) -> None:
        """End the jog (from a signal handler or any thread)."""
        self._quit.set(signum)

    # -- keys ------------------------------------------------------------------------------------

    def _state(self) -> str | None:
        state = lookup(self._poller.latest().status, "state")
        return state if isinstance(state, str) else None

    def _rearm(self) -> None:
        self._session.clear_faults()
        self._session.arm()

    def on_key(self, key: str, now_s: float) -> None:
        """Apply one key (the UI thread)."""
        if self._prompt is not None:
            prompt, self._prompt = self._prompt, None
            with self._lock:
                self._command.stop()
            self._sender.kick()
            if key in ("y", "Y"):
                if prompt is Prompt.QUIT:
                    self.request_quit()
                else:
                    self._sender.submit("clear faults and arm", self._rearm)
            return
        with self._lock:
            command = self._command.key(key, now_s)
        self._sender.kick()
        if command is Command.ESTOP:
            self._sender.submit("e-stop", self._session.estop)
        elif command is Command.REARM:
            if self._state() == "ESTOP":
                self._prompt = Prompt.CLEAR_ESTOP
            else:
                self._sender.submit("clear faults and arm", self._rearm)
        elif command is Command.DISARM:
            self._sender.submit("disarm", self._session.disarm)
        elif command is Command.RESET_ODOMETRY:
            self._sender.submit("reset odometry", self._session.reset_odometry)
        elif command is Command.HELP:
            self._show_help = not self._show_help
        elif command is Command.QUIT:
            self._prompt = Prompt.QUIT
        elif command is Command.QUIT_NOW:
            self.request_quit()

    # -- screen ----------------------------------------------------------------------------------

    def screen_lines(self, now_s: float) -> list[tuple[str, Style]]:
        """What the screen shows at ``now_s``, as (text, style) pairs."""
        with self._lock:
            view = self._command.view(now_s)
        sample = self._poller.latest()
        stats = self._sender.stats()
        link = LinkView(
            source=self._session.description,
            status_age_s=None if sample.stamp_s is None else now_s - sample.stamp_s,
            status_error=sample.error,
            sends=stats.sends,
            send_errors=stats.send_errors,
            send_error=stats.send_error,
            command_error=stats.command_error,
        )
        lines = render(
            view,
            sample.status,
            link,
            self._bounds,
            show_help=self._show_help,
            prompt=self._prompt.value if self._prompt else None,
        )
        return [(line.text, line.style) for line in lines]

    def _init_colors(self) -> None:
        self._colors = {
            Style.NORMAL: curses.A_NORMAL,
            Style.TITLE: curses.A_BOLD,
            Style.DIM: curses.A_DIM,
            Style.OK: curses.A_NORMAL,
            Style.WARN: curses.A_BOLD,
            Style.ALERT: curses.A_REVERSE | curses.A_BOLD,
        }
        with contextlib.suppress(curses.error):
            if curses.has_colors():
                curses.start_color()
                curses.use_default_colors()
                for pair, (style, color) in enumerate(
                    ((Style.OK, curses.COLOR_GREEN), (Style.WARN, curses.COLOR_YELLOW)), start=1
                ):
                    curses.init_pair(pair, color, -1)
                    self._colors[style] = curses.color_pair(pair) | (
                        curses.A_BOLD if style is Style.WARN else 0
                    )
                curses.init_pair(3, curses.COLOR_WHITE, curses.COLOR_RED)
                self._colors[Style.ALERT] = curses.color_pair(3) | curses.A_BOLD

    def _draw(self, stdscr: Any, now_s: float) -> None:
        lines = self.screen_lines(now_s)
        height, width = stdscr.getmaxyx()
        stdscr.erase()
        prompt = lines.pop() if self._prompt is not None else None
        for row, (text, style) in enumerate(lines[: max(0, height - (1 if prompt else 0))]):
            with contextlib.suppress(curses.error):
                stdscr.addnstr(row, 0, text, max(0, width - 1), self._colors.get(style, 0))
        if prompt is not None and height > 0:
            with contextlib.suppress(curses.error):
                stdscr.addnstr(height - 1, 0, prompt[0], max(0, width - 1), self._colors[prompt[1]])
        stdscr.refresh()

    def _ui(self, stdscr: Any) -> None:
        curses.raw()
        curses.noecho()
        with contextlib.suppress(curses.error):
            curses.set_escdelay(ESC_DELAY_MS)
        stdscr.keypad(True)
        stdscr.timeout(GETCH_TIMEOUT_MS)
        with contextlib.suppress(curses.error):
            curses.curs_set(0)
        self._init_colors()
        next_draw_s = 0.0
        while not self._quit.is_set():
            key = key_name(stdscr.getch())
            now = self._clock()
            if key is not None:
                self.on_key(key, now)
                if key == KEY_RESIZE or self._prompt is not None:
                    next_draw_s = now
            if now >= next_draw_s and not self._quit.is_set():
                try:
                    self._draw(stdscr, now)
                except curses.error:  # a terminal that went away: the signal ends us
                    log.debug("drawing failed", exc_info=True)
                next_draw_s = now + self._draw_period_s

    # -- lifecycle -------------------------------------------------------------------------------

    def shutdown(self) -> None:
        """Stop the robot and release the drive: stop the threads, send zero, disarm, close."""
        with self._lock:
            self._command.stop()
        self._sender.stop()
        # Zero and disarm first: the status thread may be waiting up to a second for telemetry.
        for _ in range(EXIT_ZERO_SENDS):
            self._sender.send(Twist.zero())
        if self._cfg.jog.disarm_on_exit:
            self._sender.run_command("disarm", self._session.disarm)
        self._poller.stop()
        self._session.close()

    def run(self) -> int:
        """Run until quit or a signal; always stop the robot first.  Return the exit status:
        0, or 130 after SIGINT."""
        with self._quit.capture():
            try:
                self._sender.start()
                self._poller.start()
                try:
                    curses.wrapper(self._ui)
                except curses.error:
                    if not self._quit.is_set():
                        raise
            finally:
                self.shutdown()
        return 130 if self._quit.first_signal == signal.SIGINT else 0
