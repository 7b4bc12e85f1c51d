"""Argument types and options shared by several subcommands: numbers, ``--config``, the bus.

The bus options are python-can's own (:func:`can.cli.add_bus_arguments`, the options of
``can.logger`` and ``can.viewer``): ``-i/--interface``, ``-c/--channel``, ``-b/--bitrate``,
``--fd``, ``--data-bitrate``, ``--timing``, ``--bus-kwargs``.  The first three override the
configuration's ``can:`` section; ``--bitrate`` is checked at parse time against the range the
configuration allows for ``can.bitrate``.  The others have no key in the configuration: the
commands that open the bus here (monitor, sim: :func:`open_bus`, through
:func:`can.cli.create_bus_from_namespace`) pass them to ``can.Bus``; run and jog, whose bus is
opened from the ``can:`` section, refuse them (:func:`refuse_unconfigurable_bus_options`).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mecanum_drive.config import CanConfig, RobotConfig, load_config
from mecanum_drive.errors import DriveError, UsageError
from mecanum_drive.schema import field_spec

if TYPE_CHECKING:
    import can

#: The log level of the long-running commands (run, sim, monitor, jog): their startup line and
#: lifecycle lines (ready, signal received, zero commands and DISARM sent, stopped) are what an
#: operator reads to know that the command runs, where, and that it stopped safely; they are a
#: handful per run, so info is their default (``parser.set_defaults(default_log_level=...)``).
LONG_RUNNING_LOG_LEVEL = "info"

#: Bus options with a key in the ``can:`` section: argparse dest -> the key they override.
CONFIG_BUS_OPTIONS: dict[str, str] = {
    "interface": "can.interface",
    "channel": "can.channel",
    "bitrate": "can.bitrate",
}
#: Bus options without one: argparse dest -> option.
UNCONFIGURABLE_BUS_OPTIONS: dict[str, str] = {
    "fd": "--fd",
    "data_bitrate": "--data-bitrate",
    "timing": "--timing",
    "bus_kwargs": "--bus-kwargs",
}
#: Interfaces whose bitrate is not the program's to set (SocketCAN: ``ip link``; virtual: none).
_NO_BITRATE_INTERFACES = ("socketcan", "virtual")


def finite_float(text: str) -> float:
    """argparse type: a finite float (NaN and infinities are rejected)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite float > 0."""
    value = finite_float(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def bitrate_range() -> tuple[int, int]:
    """The lowest and highest ``can.bitrate`` the configuration accepts, bit/s."""
    bounds = field_spec(CanConfig, "bitrate").bounds
    assert bounds.ge is not None  # the schema gives both bounds
    assert bounds.le is not None
    return int(bounds.ge), int(bounds.le)


def bitrate(text: str) -> int:
    """argparse type: a bit rate within the configuration's ``can.bitrate`` range."""
    low, high = bitrate_range()
    try:
        value = int(text, 10)
    except ValueError:
        value = None
    if value is None or not low <= value <= high:
        raise argparse.ArgumentTypeError(
            f"got {text!r}, expected an integer from {low} to {high} bit/s (the range of "
            "can.bitrate)"
        )
    return value


def add_config_option(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` (default: config/robot.yaml)."""
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help="robot configuration YAML (default: config/robot.yaml)",
    )


def add_bus_options(parser: argparse.ArgumentParser, *, unconfigurable: bool = True) -> None:
    """python-can's bus options (see the module docstring), with our help and validation.

    :param unconfigurable: the command passes ``--fd``, ``--timing``, ... to ``can.Bus``
        (:func:`open_bus`); False: it refuses them, and its help says so.
    """
    from can.cli import add_bus_arguments

    add_bus_arguments(
        parser, group_title="CAN bus (python-can's options; they override the can: section)"
    )
    low, high = bitrate_range()
    refused = "" if unconfigurable else " (monitor and sim only: no can: key carries it)"
    helps = {
        "interface": "python-can interface: socketcan, virtual, pcan, kvaser, slcan, ... "
        "(overrides can.interface)",
        "channel": "python-can channel: can0, vcan0, a virtual channel's name, ... "
        "(overrides can.channel)",
        "bitrate": f"bit/s, {low} to {high} (overrides can.bitrate; SocketCAN's is set with "
        "ip link instead)",
        "fd": "CAN FD" + refused,
        "data_bitrate": "CAN FD data-phase bit/s" + refused,
        "timing": "bit timing as KEY=VALUE pairs (python-can's BitTiming or BitTimingFd, e.g. "
        "f_clock=8000000 brp=1 tseg1=5 tseg2=2 sjw=1), instead of --bitrate" + refused,
        "bus_kwargs": "more keyword arguments of can.Bus, as KEY=VALUE pairs" + refused,
    }
    # argparse has no public way to reach an added action; python-can's are found by dest.
    for action in parser._actions:
        if action.dest in helps:
            action.help = helps[action.dest]
        if action.dest == "interface":
            action.metavar = "NAME"  # not the list of every interface python-can knows
        elif action.dest == "bitrate":
            action.type = bitrate
            action.metavar = "BIT_S"


def given_bus_options(args: argparse.Namespace) -> list[str]:
    """The bus options given on the command line, as option names (``--channel``, ...)."""
    names = {**{k: f"--{k}" for k in CONFIG_BUS_OPTIONS}, **UNCONFIGURABLE_BUS_OPTIONS}
    return [option for dest, option in names.items() if getattr(args, dest, None) is not None]


def refuse_unconfigurable_bus_options(args: argparse.Namespace, command: str) -> None:
    """For a command whose bus is opened from the ``can:`` section (run, jog --direct).

    :raises UsageError: ``--fd``, ``--data-bitrate``, ``--timing`` or ``--bus-kwargs`` given.
    """
    for dest, option in UNCONFIGURABLE_BUS_OPTIONS.items():
        if getattr(args, dest, None) is not None:
            raise UsageError(
                f"{option}: {command} opens its bus from the configuration's can: section "
                "(interface, channel, bitrate), which has no key for it; monitor and sim "
                "take it"
            )


def load_with_overrides(args: argparse.Namespace) -> RobotConfig:
    """Load ``args.config`` and apply the bus options of the ``can:`` section, if given."""
    cfg = load_config(args.config)
    overrides = {
        key: getattr(args, key)
        for key in CONFIG_BUS_OPTIONS
        if getattr(args, key, None) is not None
    }
    if overrides:
        cfg = cfg.replace(can=dataclasses.replace(cfg.can, **overrides))
    return cfg


def open_bus(cfg: RobotConfig, args: argparse.Namespace, **kwargs: Any) -> can.BusABC:
    """The bus of ``cfg.can`` (overrides applied) and the other bus options of ``args``, by
    :func:`can.cli.create_bus_from_namespace`.

    :param kwargs: more keyword arguments of ``can.Bus``.
    :raises DriveError: the bus cannot be opened.
    """
    from can.cli import create_bus_from_namespace

    can_cfg = cfg.can
    namespace = argparse.Namespace(interface=can_cfg.interface, channel=can_cfg.channel)
    if can_cfg.interface not in _NO_BITRATE_INTERFACES:
        namespace.bitrate = can_cfg.bitrate
    for dest in UNCONFIGURABLE_BUS_OPTIONS:
        if getattr(args, dest, None) is not None:
            setattr(namespace, dest, getattr(args, dest))
    try:
        return create_bus_from_namespace(namespace, **kwargs)
    except argparse.ArgumentError as exc:  # python-can wraps the bus's own error in it
        cause = exc.__cause__ or exc
        raise DriveError(
            f"cannot open CAN bus {can_cfg.interface}:{can_cfg.channel}: {cause}"
        ) from cause
