"""Why the drive faults: one format for every reason, naming where, the rule and the message.

A :class:`Reason` is what the supervision (:mod:`mecanum_drive.command.supervision`), the host
checks (:mod:`mecanum_drive.command.host_monitor`) and the state machine
(:mod:`mecanum_drive.command.drive_state`) find; its text is the health's ``reason``::

    <source>: <rule> (<message>: <detail>)
    rear_left: deadline missed (WheelFeedback: no frame for 3 periods of 10 ms, miss budget 1)
    host: cannot transmit (WheelCommand: 12 frames failed to send within 0.1 s > ...)

* ``source``: a wheel (``front_left`` ...), ``imu``, ``host`` (this computer: its control
  cycle, receive and transmit paths), ``bus`` (the CAN controller and the bus as a whole) or
  ``drive`` (the state machine itself, e.g. an arming that timed out);
* ``rule``: which check tripped, one of :data:`RULES` (``fault`` is followed by the latched
  fault bits' names: ``fault OVER_TEMPERATURE``);
* ``message``: the CAN message (DBC name) or the part of the host the rule looked at;
* ``detail``: the numbers and the configuration keys behind the verdict.

docs/control.md, "Fault reasons", lists every rule.  :func:`parse_reason` reads a text back
(the campaign and fuzz tools tabulate them).  Pure: no clock, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

# -- sources that are not a wheel ----------------------------------------------------------------
HOST = "host"
BUS = "bus"
DRIVE = "drive"
IMU = "imu"

# -- rules ---------------------------------------------------------------------------------------
#: A cyclic frame missed more deadlines in a row than its miss budget (windowed supervision).
DEADLINE_MISSED = "deadline missed"
#: Frames arrive with their alive counter repeated (a stuck sender): they count as missing.
COUNTER_STUCK = "counter stuck"
#: Too many alive-counter sequence errors within the supervision window.
COUNTER_JUMPS = "counter jumps"
#: Frames of the stream arrive but the codec refuses them (CRC, length, range).
FRAMES_CORRUPT = "frames corrupt"
#: Older than the absolute staleness limit (``health.*_timeout_s``).
STALE = "stale"
#: No frame of the stream since start.
NEVER_RECEIVED = "never received"
#: A stream still proving itself after (re)start (INIT: not enough frames in sequence yet).
STARTING = "starting"
#: The board reports latched fault bits (the rule text is followed by their names).
FAULT = "fault"
#: The board reports its state FAULT (or its feedback's FAULT flag).
IN_FAULT = "in FAULT"
#: The board is not (no longer) armed while the drive needs it armed.
NOT_ARMED = "not armed"
#: An arm request waits: the board still reports ARMED from before the drive's DISARM took
#: effect (arming on that report would go ACTIVE on a stale frame and fault on the next one).
STILL_ARMED = "still armed"
#: An arm request waits: the board's frames were all on the bus before the drive's last
#: CLEAR_FAULTS (read late, from a backlog), so they are not its answer to it yet.
NOT_ANSWERED = "no answer yet"
#: The board implements another protocol major than the DBC's ProtocolVersion.
FIRMWARE_MISMATCH = "firmware mismatch"
#: The control loop did not run for longer than the boards' command watchdog.
STALLED = "stalled"
#: The receive thread stopped waking up.
RECEIVE_PATH_DEAD = "receive path dead"
#: Sends fail beyond the budget of the window: the host cannot transmit.
CANNOT_TRANSMIT = "cannot transmit"
#: The CAN controller went bus-off.
BUS_OFF = "bus-off"
#: No frame from any board, the receive path alive.
SILENT = "silent"
#: An exception in the control cycle.
CYCLE_FAILED = "control cycle failed"
#: ARMING did not see every board armed in time.
ARMING_TIMED_OUT = "arming timed out"

#: Every rule, in the order of docs/control.md's table.
RULES = (
    STALLED,
    CYCLE_FAILED,
    RECEIVE_PATH_DEAD,
    CANNOT_TRANSMIT,
    BUS_OFF,
    SILENT,
    FIRMWARE_MISMATCH,
    FRAMES_CORRUPT,
    COUNTER_STUCK,
    COUNTER_JUMPS,
    DEADLINE_MISSED,
    NEVER_RECEIVED,
    STARTING,
    STALE,
    FAULT,
    IN_FAULT,
    NOT_ARMED,
    STILL_ARMED,
    NOT_ANSWERED,
    ARMING_TIMED_OUT,
)


@dataclass(frozen=True, slots=True)
class Reason:
    """One verdict: where, which rule, on which message, with the numbers.

    :param source: a wheel name, or :data:`HOST`, :data:`BUS`, :data:`DRIVE`, :data:`IMU`.
    :param rule: one of :data:`RULES` (``fault`` may carry the fault bits: ``fault ESTOP``).
    :param message: the CAN message's DBC name, or the host part checked.
    :param detail: the numbers and configuration keys (may be empty).
    """

    source: str
    rule: str
    message: str
    detail: str = ""

    @property
    def text(self) -> str:
        """The one-line form, ``<source>: <rule> (<message>: <detail>)``."""
        inner = f"{self.message}: {self.detail}" if self.detail else self.message
        return f"{self.source}: {self.rule} ({inner})"

    def __str__(self) -> str:
        return self.text


def parse_reason(text: str) -> Reason | None:
    """Read a :attr:`Reason.text` back (also inside ``arm refused: ...``); None if it is none.

    >>> parse_reason("rear_left: deadline missed (WheelFeedback: 3 periods)").rule
    'deadline missed'
    """
    for prefix in ("arm refused in FAULT: clear faults first (", "arm refused: ", "arm pending: "):
        if text.startswith(prefix):
            text = text[len(prefix) :]
            if prefix.endswith("("):
                text = text[:-1]
            break
    source, sep, rest = text.partition(": ")
    open_at = rest.find(" (")
    if not sep or open_at < 0 or not rest.endswith(")"):
        return None
    rule = rest[:open_at]
    if not any(rule == r or rule.startswith(r + " ") for r in RULES):
        return None
    message, _, detail = rest[open_at + 2 : -1].partition(": ")
    return Reason(source, rule, message, detail)
