"""Argument types and options shared by several subcommands."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from mecanum_drive.config import RobotConfig, load_config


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


def add_config_option(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` (default: config/robot.yaml)."""
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help="robot configuration YAML (default: config/robot.yaml)",
    )


def add_bus_options(parser: argparse.ArgumentParser) -> None:
    """python-can's ``--interface`` / ``--channel`` / ``--bitrate``, overriding the config."""
    parser.add_argument("-i", "--interface", help="python-can interface (overrides can.interface)")
    parser.add_argument("-c", "--channel", help="python-can channel (overrides can.channel)")
    parser.add_argument("--bitrate", type=int, help="bit/s (overrides can.bitrate)")


def load_with_overrides(args: argparse.Namespace) -> RobotConfig:
    """Load ``args.config`` and apply the bus options, if the parser has them."""
    import dataclasses

    cfg = load_config(args.config)
    overrides = {
        key: getattr(args, key)
        for key in ("interface", "channel", "bitrate")
        if getattr(args, key, None) is not None
    }
    if overrides:
        cfg = cfg.replace(can=dataclasses.replace(cfg.can, **overrides))
    return cfg
