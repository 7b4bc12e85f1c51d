"""The jog tool's key bindings, and the speed keys' scaling, as pure data and functions.

The motion keys are those of ROS teleop_twist_keyboard, so its users feel at home::

    u    i    o          U    I    O
    j    k    l          J    K    L
    m    ,    .          M    <    >
    (turn and drive)     (Shift: strafe, holonomic)

``q``/``z`` scale both speeds by 1.1/0.9, ``w``/``x`` the linear speed only, ``e``/``c`` the
angular speed only.  Differences from teleop_twist_keyboard, and why (docs/jog.md):

* ``q`` is a speed key there and here, so quitting is Esc (with a confirmation) or Ctrl-C.
* A diagonal strafe (U O M >) moves at the set linear speed, not sqrt(2) times it.
* ``!`` (and ``E``) trigger the e-stop; ``r`` clears faults and arms; ``d`` disarms.
* Any key without a binding stops, as in teleop_twist_keyboard.

Keys are strings: the character typed, or a curses key name such as ``KEY_UP``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from mecanum_drive.config import JogConfig, LimitsConfig
from mecanum_drive.core.se2 import Twist

#: Key names for the keys that are not printable characters.
KEY_ESC = "ESC"
KEY_CTRL_C = "CTRL_C"
KEY_RESIZE = "KEY_RESIZE"


class Command(enum.Enum):
    """A key that does something other than move or scale the speeds."""

    #: Command zero at once (space, k).
    STOP = "stop"
    #: Latched emergency stop: the drive goes to ESTOP until faults are cleared.
    ESTOP = "estop"
    #: Clear faults (and a latched e-stop, after a confirmation), then arm.
    REARM = "rearm"
    DISARM = "disarm"
    #: Reset the odometry pose to the origin.
    RESET_ODOMETRY = "reset_odometry"
    #: Show or hide the key help.
    HELP = "help"
    #: Quit after a confirmation (Esc).
    QUIT = "quit"
    #: Quit at once (Ctrl-C); the robot is stopped first, as always.
    QUIT_NOW = "quit_now"


@dataclass(frozen=True, slots=True)
class Move:
    """A motion key: the direction of each axis (-1, 0 or +1) in the REP-103 body frame.

    :param x: forward (+1) or back (-1).
    :param y: left (+1) or right (-1).
    :param yaw: counter-clockwise (+1) or clockwise (-1).
    """

    x: int
    y: int
    yaw: int


@dataclass(frozen=True, slots=True)
class Scale:
    """A speed key: factors on the linear and the angular speed."""

    linear: float
    angular: float


Binding = Move | Scale | Command

#: Every binding, key -> (binding, help text).  The order is the order of the on-screen help.
BINDINGS: dict[str, tuple[Binding, str]] = {
    "i": (Move(1, 0, 0), "forward"),
    ",": (Move(-1, 0, 0), "back"),
    "j": (Move(0, 0, 1), "turn left"),
    "l": (Move(0, 0, -1), "turn right"),
    "u": (Move(1, 0, 1), "forward, turning left"),
    "o": (Move(1, 0, -1), "forward, turning right"),
    "m": (Move(-1, 0, -1), "back, turning right"),
    ".": (Move(-1, 0, 1), "back, turning left"),
    "I": (Move(1, 0, 0), "forward"),
    "<": (Move(-1, 0, 0), "back"),
    "J": (Move(0, 1, 0), "strafe left"),
    "L": (Move(0, -1, 0), "strafe right"),
    "U": (Move(1, 1, 0), "diagonal forward left"),
    "O": (Move(1, -1, 0), "diagonal forward right"),
    "M": (Move(-1, 1, 0), "diagonal back left"),
    ">": (Move(-1, -1, 0), "diagonal back right"),
    "KEY_UP": (Move(1, 0, 0), "forward"),
    "KEY_DOWN": (Move(-1, 0, 0), "back"),
    "KEY_LEFT": (Move(0, 0, 1), "turn left"),
    "KEY_RIGHT": (Move(0, 0, -1), "turn right"),
    "q": (Scale(1.1, 1.1), "all speeds x1.1"),
    "z": (Scale(0.9, 0.9), "all speeds x0.9"),
    "w": (Scale(1.1, 1.0), "linear speed x1.1"),
    "x": (Scale(0.9, 1.0), "linear speed x0.9"),
    "e": (Scale(1.0, 1.1), "angular speed x1.1"),
    "c": (Scale(1.0, 0.9), "angular speed x0.9"),
    " ": (Command.STOP, "stop"),
    "k": (Command.STOP, "stop"),
    "K": (Command.STOP, "stop"),
    "!": (Command.ESTOP, "E-STOP (latched)"),
    "E": (Command.ESTOP, "E-STOP (latched)"),
    "r": (Command.REARM, "clear faults and arm"),
    "d": (Command.DISARM, "disarm"),
    "0": (Command.RESET_ODOMETRY, "reset the pose to the origin"),
    "h": (Command.HELP, "show/hide this help"),
    "?": (Command.HELP, "show/hide this help"),
    KEY_ESC: (Command.QUIT, "quit (asks to confirm)"),
    KEY_CTRL_C: (Command.QUIT_NOW, "quit now"),
}

#: Keys that are neither bindings nor "unknown" (must not stop the robot).
IGNORED_KEYS = frozenset({KEY_RESIZE})


def binding_of(key: str) -> Binding | None:
    """The binding of ``key``; None for an unbound key (which stops, like teleop's)."""
    entry = BINDINGS.get(key)
    return entry[0] if entry is not None else None


def help_lines() -> list[str]:
    """The key help, grouped as on the screen (one string per line)."""
    return [
        "move:   u i o   strafe: U I O   (arrows: i , j l)",
        "        j k l           J K L   hold the key: the robot moves while keys repeat",
        "        m , .           M < >   release: it stops",
        "speed:  q/z all x1.1/x0.9   w/x linear   e/c angular",
        "stop:   space or k   E-STOP: ! or E   r: clear faults + arm   d: disarm",
        "pose:   0 reset   help: h or ?   quit: Esc (confirm) or Ctrl-C",
    ]


# --------------------------------------------------------------------------------------------
# Speeds
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Speeds:
    """The jog speeds: ``linear_mps`` (m/s) for x and y, ``angular_radps`` (rad/s) for yaw."""

    linear_mps: float
    angular_radps: float


@dataclass(frozen=True, slots=True)
class SpeedRange:
    """Bounds of the speed keys: m/s for linear, rad/s for angular."""

    min_linear_mps: float
    max_linear_mps: float
    min_angular_radps: float
    max_angular_radps: float


#: The speed keys never go below this fraction of the ceiling (a zero speed looks like a fault).
MIN_SPEED_FRACTION = 0.01


def speed_range(jog: JogConfig, limits: LimitsConfig) -> SpeedRange:
    """The speed keys' bounds: the jog's ceilings, capped by the configured twist limits."""
    linear = [jog.max_linear_speed_mps, limits.vx.velocity_mps, limits.vy.velocity_mps]
    angular = [jog.max_angular_speed_radps, limits.wz.velocity_radps]
    max_linear = min(v for v in linear if v is not None)
    max_angular = min(v for v in angular if v is not None)
    return SpeedRange(
        min_linear_mps=MIN_SPEED_FRACTION * max_linear,
        max_linear_mps=max_linear,
        min_angular_radps=MIN_SPEED_FRACTION * max_angular,
        max_angular_radps=max_angular,
    )


def initial_speeds(jog: JogConfig, limits: LimitsConfig) -> Speeds:
    """The starting speeds of the configuration, within :func:`speed_range`."""
    return clamp_speeds(
        Speeds(jog.linear_speed_mps, jog.angular_speed_radps), speed_range(jog, limits)
    )


def clamp_speeds(speeds: Speeds, bounds: SpeedRange) -> Speeds:
    """``speeds`` with each component clamped into ``bounds``."""
    return Speeds(
        min(max(speeds.linear_mps, bounds.min_linear_mps), bounds.max_linear_mps),
        min(max(speeds.angular_radps, bounds.min_angular_radps), bounds.max_angular_radps),
    )


def scale_speeds(speeds: Speeds, scale: Scale, bounds: SpeedRange) -> Speeds:
    """Apply a speed key, staying within ``bounds``."""
    return clamp_speeds(
        Speeds(speeds.linear_mps * scale.linear, speeds.angular_radps * scale.angular), bounds
    )


def twist_of(move: Move, speeds: Speeds) -> Twist:
    """The body twist of a motion key at ``speeds``.

    The linear part has magnitude ``speeds.linear_mps`` whatever the direction (a diagonal is
    not faster than a straight line); yaw is ``speeds.angular_radps`` in its own unit.
    """
    norm = math.hypot(move.x, move.y)
    k = speeds.linear_mps / norm if norm > 0.0 else 0.0
    return Twist(k * move.x, k * move.y, speeds.angular_radps * move.yaw)
