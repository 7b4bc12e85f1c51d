"""``mecanum-drive config check FILE``: validate a configuration and print it resolved."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import yaml

from firmware_proto.busload import WARN_FRACTION
from mecanum_drive.cli.shell import EXIT_OK
from mecanum_drive.config import RobotConfig, bus_load, load_config


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("config", help="validate and print configurations")
    sub = parser.add_subparsers(dest="config_command", metavar="ACTION")
    sub.required = True
    check = sub.add_parser(
        "check", help="validate FILE; print the resolved configuration (exit 0) or every problem"
    )
    check.add_argument("file", type=Path, metavar="FILE")
    check.add_argument("--json", action="store_true", help="print the resolved config as JSON")
    check.set_defaults(handler=_check)


def _check(args: argparse.Namespace) -> int:
    from mecanum_drive.bus.can_port import restart_ms_warning  # python-can: not for --help

    cfg = load_config(args.file)
    resolved = cfg.to_dict()
    budget = _bus_load_lines(cfg)
    restart = restart_ms_warning(cfg.can)
    if restart is not None:
        budget.append(f"# WARNING: {restart}")
    if args.json:
        print(json.dumps(resolved, indent=2))
        print("\n".join(budget), file=sys.stderr)  # stdout stays pure JSON
    else:
        print(f"# {args.file}: valid")
        print("\n".join(budget))
        print(yaml.safe_dump(resolved, sort_keys=False), end="")
    return EXIT_OK


def _bus_load_lines(cfg: RobotConfig) -> list[str]:
    """The worst-case CAN bus budget as YAML comment lines, with a WARNING line above 50 %."""
    load = bus_load(cfg)
    lines = [f"# CAN bus load: {load.describe()}, bit stuffing included"]
    lines += [
        f"#   {item.message:<13} {item.frames_per_s:7.1f} frames/s x {item.frame_bits:3d} bits"
        f" = {100.0 * item.fraction:5.1f} %"
        for item in load.items
    ]
    if load.fraction > WARN_FRACTION:
        lines.append(
            f"# WARNING: worst-case bus load {load.percent:.1f} % is above "
            f"{100.0 * WARN_FRACTION:g} %; frames will queue behind each other: raise "
            "can.bitrate or lower control.loop_hz / the feedback rate"
        )
    return lines
