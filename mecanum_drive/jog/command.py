"""Keys in, twist out: the jog tool's command state (pure, explicit time, one owner at a time).

:meth:`JogCommand.key` applies one key at a time ``now_s`` and returns what the shell must do
besides moving (e-stop, arm, quit...).  :meth:`JogCommand.twist` is the twist to send at
``now_s``: the held motion key at the current speeds, or zero once the deadman lapses.  The
ramp to zero is the drive's job (its limiter); the jog only ever sends the target.
"""

from __future__ import annotations

from dataclasses import dataclass

from mecanum_drive.core.se2 import Twist
from mecanum_drive.jog.deadman import Deadman, DeadmanView
from mecanum_drive.jog.keymap import (
    IGNORED_KEYS,
    Command,
    Move,
    Scale,
    SpeedRange,
    Speeds,
    binding_of,
    scale_speeds,
    twist_of,
)

#: Commands that also drop the held motion.
_STOPPING = frozenset(
    {
        Command.STOP,
        Command.ESTOP,
        Command.REARM,
        Command.DISARM,
        Command.QUIT,
        Command.QUIT_NOW,
    }
)


@dataclass(frozen=True, slots=True)
class JogView:
    """The jog command at one instant, for the screen.

    :param twist: the twist being sent (m/s, m/s, rad/s).
    :param move: the held motion key's direction (None: stopped).
    :param speeds: the current jog speeds.
    :param deadman: the deadman's state.
    :param last_key: the last key received, for feedback on the screen.
    """

    twist: Twist
    move: Move | None
    speeds: Speeds
    deadman: DeadmanView
    last_key: str | None


class JogCommand:
    """The jog's state: speeds, the held motion and its deadman.

    :param speeds: the starting speeds (within ``bounds``).
    :param bounds: what the speed keys may reach.
    :param deadman: the key timeout.
    """

    def __init__(self, speeds: Speeds, bounds: SpeedRange, deadman: Deadman) -> None:
        self._speeds = speeds
        self._bounds = bounds
        self._deadman = deadman
        self._move: Move | None = None
        self._last_key: str | None = None

    @property
    def speeds(self) -> Speeds:
        """The current speeds."""
        return self._speeds

    def key(self, key: str, now_s: float) -> Command | None:
        """Apply ``key`` at ``now_s``; return the command the shell must carry out, if any.

        A motion key holds its motion (refreshing the deadman); a speed key scales the speeds
        and leaves the motion as it is; an unbound key stops, as in teleop_twist_keyboard.
        """
        if key in IGNORED_KEYS:
            return None
        self._last_key = key
        binding = binding_of(key)
        if isinstance(binding, Move):
            self._move = binding
            self._deadman.press(key, now_s)
            return None
        if isinstance(binding, Scale):
            self._speeds = scale_speeds(self._speeds, binding, self._bounds)
            return None
        if binding is None or binding in _STOPPING:
            self.stop()
        return binding

    def stop(self) -> None:
        """Drop the held motion at once."""
        self._move = None
        self._deadman.release()

    def twist(self, now_s: float) -> Twist:
        """The twist to send at ``now_s``: zero unless a motion key is held."""
        if self._move is None or not self._deadman.held(now_s):
            return Twist.zero()
        return twist_of(self._move, self._speeds)

    def expires_s(self) -> float | None:
        """When the held motion lapses (None: nothing held)."""
        return self._deadman.expires_s() if self._move is not None else None

    def view(self, now_s: float) -> JogView:
        """The state at ``now_s``."""
        twist = self.twist(now_s)
        held = self._move is not None and self._deadman.held(now_s)
        return JogView(
            twist=twist,
            move=self._move if held else None,
            speeds=self._speeds,
            deadman=self._deadman.view(now_s),
            last_key=self._last_key,
        )
