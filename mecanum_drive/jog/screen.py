"""The jog tool's screen: the jog state and the drive's status dict rendered into styled lines.

Pure: no curses here.  :func:`render` takes the :class:`~mecanum_drive.jog.command.JogView`, the
latest status (``HealthSnapshot.to_dict()`` plus an ``odometry`` part, as the daemon publishes
it) and what the shell knows about its link, and returns :class:`Line` objects; the curses shell
maps each :class:`Style` to an attribute.  A status that lacks a field (an older daemon, a
session before the odometry's first estimate) shows ``-`` there: rendering never raises on its
content.
Angles are shown in degrees (the user-facing edge); everything else in SI units.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from mecanum_drive.jog.command import JogView
from mecanum_drive.jog.keymap import BINDINGS, SpeedRange, help_lines

#: A status older than this is shown as an alert (the drive or the link is gone).
STALE_STATUS_S = 1.0

_WHEELS = ("front_left", "front_right", "rear_left", "rear_right")


class Style(enum.Enum):
    """How a line is drawn."""

    NORMAL = "normal"
    TITLE = "title"
    DIM = "dim"
    OK = "ok"
    WARN = "warn"
    ALERT = "alert"


@dataclass(frozen=True, slots=True)
class Line:
    """One screen line and its style."""

    text: str
    style: Style = Style.NORMAL


@dataclass(frozen=True, slots=True)
class LinkView:
    """What the shell knows about its connection to the drive.

    :param source: where the drive is (``daemon /run/...sock`` or ``direct socketcan:can0``).
    :param status_age_s: age of the status shown (None: none received yet).
    :param status_error: why the last status request failed, if it did.
    :param sends: twists sent so far; :param send_errors: sends that failed.
    :param send_error: the last send failure.
    :param command_error: the last failed command (arm, e-stop, ...).
    """

    source: str
    status_age_s: float | None = None
    status_error: str | None = None
    sends: int = 0
    send_errors: int = 0
    send_error: str | None = None
    command_error: str | None = None


def lookup(data: Mapping[str, Any] | None, *path: str | int) -> Any:
    """``data[p0][p1]...``, or None where any step is missing or of the wrong kind."""
    value: Any = data
    for key in path:
        if isinstance(key, int):
            if not isinstance(value, Sequence) or isinstance(value, str) or key >= len(value):
                return None
        elif not isinstance(value, Mapping) or key not in value:
            return None
        value = value[key]
    return value


def fmt(value: Any, spec: str = "7.3f", scale: float = 1.0) -> str:
    """A number formatted with ``spec`` (after ``* scale``), or ``-`` right-aligned to it."""
    width = int("".join(c for c in spec.split(".", maxsplit=1)[0] if c.isdigit()) or "0")
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return "-".rjust(width)
    return format(value * scale, spec)


def _as_list(value: Any) -> list[Any]:
    return list(value) if isinstance(value, list | tuple) else []


def _ms(value: Any) -> str:
    return fmt(value, ".2f", 1e3).strip() + " ms" if isinstance(value, int | float) else "-"


def _twist_row(label: str, twist: Any) -> str:
    vx, vy, wz = (lookup(twist, k) for k in ("vx", "vy", "wz"))
    return f"  {label:<11}{fmt(vx, '8.3f')} {fmt(vy, '8.3f')} {fmt(wz, '9.3f')}"


def _state_line(status: Mapping[str, Any] | None) -> Line:
    state = lookup(status, "state")
    reason = lookup(status, "reason") or ""
    if state is None:
        return Line("drive: no status yet", Style.WARN)
    text = f"drive: {state}" + (f"  ({reason})" if reason else "")
    if state == "ACTIVE":
        return Line(text, Style.OK)
    if state in ("FAULT", "ESTOP"):
        return Line(text + "  -- press r to clear faults and arm", Style.ALERT)
    if state == "DISABLED":
        return Line(text + "  -- press r to arm", Style.WARN)
    return Line(text, Style.WARN)


def _motion_text(view: JogView) -> str:
    if view.move is None:
        return "motion: stopped"
    names = [BINDINGS[k][1] for k in BINDINGS if BINDINGS[k][0] == view.move]
    held = "repeating" if view.deadman.repeating else "first press"
    return (
        f"motion: {names[0] if names else '?'} (key {view.deadman.key!r}, {held}, "
        f"stops in {view.deadman.remaining_s:.2f} s without keys)"
    )


def _wheel_lines(status: Mapping[str, Any] | None) -> list[Line]:
    lines = [
        Line(
            "  wheel        node  cmd rad/s  meas rad/s  board  armed  status age  "
            "fb age   rejected  faults",
            Style.TITLE,
        )
    ]
    boards = lookup(status, "boards")
    by_name: dict[str, Mapping[str, Any]] = {}
    if isinstance(boards, list | tuple):
        for board in boards:
            name = lookup(board, "wheel")
            if isinstance(name, str):
                by_name[name] = board
    for wheel in _WHEELS:
        board = by_name.get(wheel)
        faults = _as_list(lookup(board, "faults"))
        armed = lookup(board, "armed")
        state = lookup(board, "state")
        node = lookup(board, "node_id")
        rejected = lookup(board, "rejected_frames")
        text = (
            f"  {wheel:<12} {node if node is not None else '-':>4} "
            f"{fmt(lookup(status, 'wheel_speeds', wheel), '10.3f')} "
            f"{fmt(lookup(board, 'measured_speed_radps'), '11.3f')}  "
            f"{state if state is not None else '-':<5}  "
            f"{'yes' if armed else 'no' if armed is not None else '-':<5} "
            f"{fmt(lookup(board, 'status_age_s'), '9.3f')} s "
            f"{fmt(lookup(board, 'feedback_age_s'), '6.3f')} s "
            f"{rejected if rejected is not None else '-':>9}  "
            f"{','.join(str(f) for f in faults) if faults else '-'}"
        )
        if board is None:
            style = Style.DIM
        elif faults or state == "FAULT":
            style = Style.ALERT
        else:
            style = Style.NORMAL
        lines.append(Line(text, style))
    return lines


def _loop_line(status: Mapping[str, Any] | None) -> Line:
    loop = lookup(status, "loop")
    if loop is None:
        return Line("loop: -", Style.DIM)
    missed = lookup(loop, "missed_cycles")
    errors = lookup(loop, "cycle_errors")
    text = (
        f"loop: {fmt(lookup(loop, 'loop_hz'), '.0f')} Hz  cycles {lookup(loop, 'cycles')}  "
        f"missed {missed}  errors {errors}  late p50 {_ms(lookup(loop, 'lateness_p50_s'))} "
        f"p99 {_ms(lookup(loop, 'lateness_p99_s'))} max {_ms(lookup(loop, 'lateness_max_s'))}  "
        f"cpu p99 {_ms(lookup(loop, 'cpu_p99_s'))}"
    )
    return Line(text, Style.WARN if errors else Style.NORMAL)


def _link_line(status: Mapping[str, Any] | None) -> Line:
    link = lookup(status, "link")
    if link is None:
        return Line("bus: -", Style.DIM)
    decode = lookup(link, "decode_errors")
    decode_total = (
        sum(v for v in decode.values() if isinstance(v, int) and not isinstance(v, bool))
        if isinstance(decode, Mapping)
        else 0
    )
    bus_off = lookup(link, "bus_off")
    alive = lookup(status, "receiver_alive")
    text = (
        f"bus: sent {lookup(link, 'frames_sent')} (errors {lookup(link, 'send_errors')})  "
        f"received {lookup(link, 'frames_received')}  bad frames {decode_total}  "
        f"counter repeats/skips {lookup(link, 'counter_repeats')}/"
        f"{lookup(link, 'counter_skips')}  error frames {lookup(link, 'error_frames')}"
        + ("  BUS-OFF" if bus_off else "")
        + ("  RECEIVER DEAD" if alive is False else "")
    )
    return Line(text, Style.ALERT if bus_off or alive is False else Style.NORMAL)


def _setpoint_line(status: Mapping[str, Any] | None) -> Line:
    sp = lookup(status, "setpoints")
    if sp is None:
        return Line("setpoints: -", Style.DIM)
    last = lookup(sp, "last_rejection")
    text = (
        f"setpoints: rejected {lookup(sp, 'rejected')}  clamped {lookup(sp, 'clamped')}  "
        f"timeouts {lookup(sp, 'timeouts')}  age {fmt(lookup(sp, 'age_s'), '.2f').strip()} s"
        + (f"  last rejection: {last}" if last else "")
    )
    return Line(text, Style.NORMAL)


def _link_view_lines(link: LinkView) -> list[Line]:
    lines: list[Line] = []
    age = link.status_age_s
    if link.status_error:
        lines.append(Line(f"status: {link.status_error}", Style.ALERT))
    elif age is None:
        lines.append(Line("status: waiting for the drive...", Style.WARN))
    elif age > STALE_STATUS_S:
        lines.append(Line(f"status: none for {age:.1f} s -- drive or link lost", Style.ALERT))
    sends = f"jog: {link.sends} twists sent, {link.send_errors} failed"
    if link.send_error:
        lines.append(Line(f"{sends}; last: {link.send_error}", Style.ALERT))
    else:
        lines.append(Line(sends, Style.DIM))
    if link.command_error:
        lines.append(Line(f"command failed: {link.command_error}", Style.ALERT))
    return lines


def render(
    view: JogView,
    status: Mapping[str, Any] | None,
    link: LinkView,
    bounds: SpeedRange,
    *,
    show_help: bool = True,
    prompt: str | None = None,
) -> list[Line]:
    """The whole screen, top to bottom (the shell crops it to the terminal)."""
    pose = lookup(status, "odometry", "pose")
    theta = lookup(pose, "theta")
    state = _state_line(status)
    stale = link.status_age_s is not None and link.status_age_s > STALE_STATUS_S
    if status is not None and (link.status_error or stale):
        state = Line(f"{state.text}  [last known: no fresh status]", Style.ALERT)
    lines = [
        Line(f"mecanum-drive jog -- {link.source}", Style.TITLE),
        state,
        Line(
            f"speeds: linear {view.speeds.linear_mps:.3f} m/s (max {bounds.max_linear_mps:g})  "
            f"angular {view.speeds.angular_radps:.3f} rad/s (max {bounds.max_angular_radps:g})"
        ),
        Line(_motion_text(view), Style.OK if view.move is not None else Style.NORMAL),
        Line(""),
        Line("  twist         vx m/s   vy m/s  wz rad/s", Style.TITLE),
        Line(_twist_row("jog", {"vx": view.twist.vx, "vy": view.twist.vy, "wz": view.twist.wz})),
        Line(_twist_row("target", lookup(status, "target"))),
        Line(_twist_row("commanded", lookup(status, "commanded"))),
        Line(_twist_row("measured", lookup(status, "odometry", "twist"))),
        Line(
            f"  pose       x {fmt(lookup(pose, 'x'), '.3f')} m  y {fmt(lookup(pose, 'y'), '.3f')} "
            f"m  theta {fmt(theta, '.1f', 180.0 / math.pi)} deg"
        ),
        Line(""),
        *_wheel_lines(status),
        Line(""),
        _loop_line(status),
        _link_line(status),
        _setpoint_line(status),
        *_link_view_lines(link),
    ]
    if show_help:
        lines.append(Line(""))
        lines.extend(Line(text, Style.DIM) for text in help_lines())
    if prompt:
        lines.append(Line(prompt, Style.ALERT))
    return lines
