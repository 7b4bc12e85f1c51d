"""The robot configuration: typed, immutable sections loaded and validated once from YAML.

Every section is a frozen dataclass; its fields, their types, defaults and bounds *are* the
schema (:mod:`mecanum_drive.schema` walks it).  :func:`parse_config` rejects unknown keys (with a
"did you mean"), checks every value, runs the cross-field rules (unique node ids, timeouts longer
than periods, ...) on every section that parsed, and reports *all* problems together in one
:class:`~mecanum_drive.errors.ConfigError`, each naming the YAML key path, the bad value and what
was expected.

- :mod:`.sections`: the dataclasses, and the checks of single values;
- :mod:`.rules`: the cross-field rules and :func:`bus_load`;
- :mod:`.loader`: files and YAML text to a :class:`RobotConfig`.

``config/robot.yaml`` documents every key with its default.
"""

from __future__ import annotations

from mecanum_drive.config.loader import (
    default_config_path,
    load_config,
    load_yaml_file,
    load_yaml_text,
    parse_config,
)
from mecanum_drive.config.rules import RULES, bus_load
from mecanum_drive.config.sections import (
    MAX_SOCKET_PATH_BYTES,
    AngularAxisLimits,
    CanConfig,
    ControlConfig,
    DaemonConfig,
    FirmwareConfig,
    GeometryConfig,
    HealthConfig,
    JogConfig,
    LimitsConfig,
    LinearAxisLimits,
    OdometryConfig,
    RobotConfig,
    SimConfig,
    StatusSupervisionConfig,
    StreamSupervisionConfig,
    SupervisionConfig,
    WheelConfig,
    WheelsConfig,
)
from mecanum_drive.schema import Bounds, bounded

__all__ = [
    "MAX_SOCKET_PATH_BYTES",
    "RULES",
    "AngularAxisLimits",
    "Bounds",
    "CanConfig",
    "ControlConfig",
    "DaemonConfig",
    "FirmwareConfig",
    "GeometryConfig",
    "HealthConfig",
    "JogConfig",
    "LimitsConfig",
    "LinearAxisLimits",
    "OdometryConfig",
    "RobotConfig",
    "SimConfig",
    "StatusSupervisionConfig",
    "StreamSupervisionConfig",
    "SupervisionConfig",
    "WheelConfig",
    "WheelsConfig",
    "bounded",
    "bus_load",
    "default_config_path",
    "load_config",
    "load_yaml_file",
    "load_yaml_text",
    "parse_config",
]
