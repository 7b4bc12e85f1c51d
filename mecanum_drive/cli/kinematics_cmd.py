"""``mecanum-drive kinematics inverse|forward``: the kinematic model at the command line."""

from __future__ import annotations

import argparse
import json
from typing import Any

from mecanum_drive.cli.common import add_config_option, finite_float
from mecanum_drive.cli.shell import EXIT_OK
from mecanum_drive.config import load_config
from mecanum_drive.core.kinematics import kinematics_from_config
from mecanum_drive.core.se2 import Twist
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel, WheelSpeeds

__all__ = ["kinematics_from_config", "register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "kinematics", help="inverse (twist -> wheel speeds) and forward (wheel speeds -> twist)"
    )
    sub = parser.add_subparsers(dest="kinematics_command", metavar="DIRECTION")
    sub.required = True

    inv = sub.add_parser("inverse", help="body twist -> four wheel speeds in rad/s")
    inv.add_argument("--vx", type=finite_float, required=True, help="m/s, forward")
    inv.add_argument("--vy", type=finite_float, default=0.0, help="m/s, left (default 0)")
    inv.add_argument("--wz", type=finite_float, default=0.0, help="rad/s, CCW (default 0)")
    add_config_option(inv)
    inv.add_argument("--json", action="store_true", help="print JSON")
    inv.set_defaults(handler=_inverse)

    fwd = sub.add_parser("forward", help="four wheel speeds in rad/s -> body twist")
    for flag, wheel in (
        ("--fl", "front_left"),
        ("--fr", "front_right"),
        ("--rl", "rear_left"),
        ("--rr", "rear_right"),
    ):
        fwd.add_argument(
            flag,
            dest=wheel,
            type=finite_float,
            required=True,
            help=f"{wheel} speed, rad/s, positive rolls forward",
        )
    add_config_option(fwd)
    fwd.add_argument("--json", action="store_true", help="print JSON")
    fwd.set_defaults(handler=_forward)


def _inverse(args: argparse.Namespace) -> int:
    kin = kinematics_from_config(load_config(args.config))
    speeds = kin.inverse(Twist(args.vx, args.vy, args.wz))
    if args.json:
        print(json.dumps(speeds.as_dict()))
    else:
        for wheel in WHEEL_ORDER:
            print(f"{wheel.value:<12} {speeds[wheel]:+10.4f} rad/s")
    return EXIT_OK


def _forward(args: argparse.Namespace) -> int:
    kin = kinematics_from_config(load_config(args.config))
    speeds = WheelSpeeds.from_mapping({w: getattr(args, w.value) for w in Wheel})
    twist = kin.forward(speeds)
    residual = kin.slip_residual(speeds.as_array())
    result = {"vx": twist.vx, "vy": twist.vy, "wz": twist.wz, "slip_residual": residual}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"vx            {twist.vx:+10.4f} m/s")
        print(f"vy            {twist.vy:+10.4f} m/s")
        print(f"wz            {twist.wz:+10.4f} rad/s")
        print(f"slip_residual {residual:10.4f} rad/s")
    return EXIT_OK
