"""Reading configuration files: bytes to YAML data to a validated :class:`RobotConfig`.

Every way a file can be wrong (unreadable, not UTF-8, not YAML, a duplicate key, a bad value)
ends as one :class:`~mecanum_drive.errors.ConfigError` naming the file and where in it.  Scenario
files (:mod:`mecanum_drive.sim.scenario`) are read the same way.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from mecanum_drive.config.rules import RULES
from mecanum_drive.config.sections import RobotConfig
from mecanum_drive.errors import ConfigError, ConfigIssue, IssueKind
from mecanum_drive.schema import parse

_PACKAGE_DIR = Path(__file__).resolve().parent.parent
#: Where the documented default configuration lives (a copy is shipped inside the package).
_PACKAGED_DEFAULT = _PACKAGE_DIR / "data" / "robot.yaml"
_REPO_DEFAULT = _PACKAGE_DIR.parent / "config" / "robot.yaml"


def default_config_path() -> Path:
    """``config/robot.yaml`` of the source tree, or the copy installed with the package."""
    return _REPO_DEFAULT if _REPO_DEFAULT.is_file() else _PACKAGED_DEFAULT


def parse_config(data: object, source: str = "configuration") -> RobotConfig:
    """Validate already-loaded YAML data into a :class:`RobotConfig`.

    :raises ConfigError: listing every problem found, cross-field rules included.
    """
    return parse(RobotConfig, data, rules=RULES).unwrap(source)


class _UniqueKeyLoader(yaml.SafeLoader):
    """A SafeLoader that rejects duplicate keys (PyYAML silently keeps the last one)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(key)
    return dict(loader.construct_pairs(node))


_UniqueKeyLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
    _construct_mapping,
)


def load_yaml_text(text: str, source: str) -> object:
    """Parse YAML text, wrapping syntax errors and duplicate keys into :class:`ConfigError`."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "<yaml>"
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError([ConfigIssue(where, f"invalid YAML: {problem}")], source) from exc


def load_yaml_file(path: str | Path) -> object:
    """The YAML data of a UTF-8 file.

    :raises ConfigError: the file is missing or unreadable, not UTF-8 (naming the byte offset
        and its line), or not YAML.
    """
    file = Path(path)
    try:
        data = file.read_bytes()
    except OSError as exc:
        raise ConfigError(
            [ConfigIssue("", f"cannot read: {exc.strerror or exc}", IssueKind.UNAVAILABLE)],
            str(file),
        ) from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        issue = ConfigIssue(
            f"byte {exc.start} (line {line})",
            f"not UTF-8 ({exc.reason}: {data[exc.start : exc.end]!r}); save the file as UTF-8",
            IssueKind.WRONG_TYPE,
            data[exc.start : exc.end],
            "UTF-8 text",
        )
        raise ConfigError([issue], str(file)) from exc
    return load_yaml_text(text, str(file))


def load_config(path: str | Path | None = None) -> RobotConfig:
    """Load and validate a configuration file (default: :func:`default_config_path`).

    :raises ConfigError: the file is missing, unreadable, not UTF-8, not YAML, or invalid.
    """
    file = Path(path) if path is not None else default_config_path()
    return parse_config(load_yaml_file(file), str(file))
