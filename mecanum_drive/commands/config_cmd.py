"""``mecanum-drive config check FILE``: validate a configuration and print it resolved."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import yaml

from mecanum_drive.cli import EXIT_OK
from mecanum_drive.config import load_config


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
    cfg = load_config(args.file)
    resolved = cfg.to_dict()
    if args.json:
        print(json.dumps(resolved, indent=2))
    else:
        print(f"# {args.file}: valid")
        print(yaml.safe_dump(resolved, sort_keys=False), end="")
    return EXIT_OK
