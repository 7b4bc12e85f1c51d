"""Cross-field rules of the robot configuration, and the bus load one of them checks.

Each rule is declared on the section whose fields it reads and names them as its parameters
(:class:`~mecanum_drive.schema.Rules`): it runs whenever those parsed, so a typo elsewhere in the
file never hides, say, a node id used twice.  Paths are relative to the section the rule is on.
"""

from __future__ import annotations

from collections.abc import Iterator

from firmware_proto.busload import MAX_FRACTION, BusLoad, worst_case_bus_load
from mecanum_drive.config.sections import (
    AngularAxisLimits,
    CanConfig,
    ControlConfig,
    FirmwareConfig,
    HealthConfig,
    JogConfig,
    LinearAxisLimits,
    OdometryConfig,
    RobotConfig,
    StatusSupervisionConfig,
    StreamSupervisionConfig,
    SupervisionConfig,
    WheelsConfig,
)
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import ConfigIssue, IssueKind
from mecanum_drive.schema import Rules

#: The rules of :class:`RobotConfig` and its sections (``parse_config`` runs them).
RULES = Rules()


def _conflict(path: str, message: str) -> ConfigIssue:
    return ConfigIssue(path, message, IssueKind.CONFLICT)


@RULES.on(RobotConfig)
def _unique_node_ids(wheels: WheelsConfig) -> Iterator[ConfigIssue]:
    seen: dict[int, Wheel] = {}
    for wheel, wcfg in wheels.items():
        if wcfg.node_id in seen:
            yield _conflict(
                f"wheels.{wheel.value}.node_id",
                f"got {wcfg.node_id}, already used by wheels.{seen[wcfg.node_id].value}; "
                "expected a node id unique to each board",
            )
        else:
            seen[wcfg.node_id] = wheel


@RULES.on(RobotConfig)
def _timeouts(
    control: ControlConfig, firmware: FirmwareConfig, health: HealthConfig
) -> Iterator[ConfigIssue]:
    period = 1.0 / control.loop_hz
    if health.status_timeout_s <= firmware.status_period_s:
        yield _conflict(
            "health.status_timeout_s",
            f"got {health.status_timeout_s:g}, expected more than firmware.status_period_s "
            f"({firmware.status_period_s:g}); 2-3 periods is usual",
        )
    if health.feedback_timeout_s <= firmware.feedback_period_s:
        yield _conflict(
            "health.feedback_timeout_s",
            f"got {health.feedback_timeout_s:g}, expected more than "
            f"firmware.feedback_period_s ({firmware.feedback_period_s:g})",
        )
    if firmware.command_timeout_s <= 2.0 * period:
        yield _conflict(
            "firmware.command_timeout_s",
            f"got {firmware.command_timeout_s:g}, expected more than two control periods "
            f"({2.0 * period:g} s at control.loop_hz = {control.loop_hz:g})",
        )
    if control.cmd_timeout_s <= period:
        yield _conflict(
            "control.cmd_timeout_s",
            f"got {control.cmd_timeout_s:g}, expected more than one control period ({period:g} s)",
        )


@RULES.on(RobotConfig)
def _supervision(
    supervision: SupervisionConfig,
    firmware: FirmwareConfig,
    health: HealthConfig,
    control: ControlConfig,
) -> Iterator[ConfigIssue]:
    streams: tuple[tuple[str, StreamSupervisionConfig, float, str, float], ...] = (
        (
            "feedback",
            supervision.feedback,
            firmware.feedback_period_s,
            "health.feedback_timeout_s",
            health.feedback_timeout_s,
        ),
        (
            "status",
            supervision.status,
            firmware.status_period_s,
            "health.status_timeout_s",
            health.status_timeout_s,
        ),
    )
    for name, stream, firmware_period_s, limit_key, limit_s in streams:
        period_s = stream.period_s if stream.period_s is not None else firmware_period_s
        detection_s = (1.0 + stream.tolerance + stream.miss_budget) * period_s
        if detection_s >= limit_s:
            yield _conflict(
                f"supervision.{name}.miss_budget",
                f"got {stream.miss_budget}: a silent board is declared after (1 + tolerance "
                f"+ miss_budget) periods = {detection_s:g} s, expected less than {limit_key} "
                f"({limit_s:g}), the absolute limit behind it",
            )
    if supervision.imu.period_s is not None and firmware.imu_period_s is None:
        yield _conflict(
            "supervision.imu.period_s",
            f"got {supervision.imu.period_s:g} with firmware.imu_period_s null; expected null "
            "unless an IMU is on the bus",
        )
    window_s = supervision.transmit_window_s
    period_s = 1.0 / control.loop_hz
    if window_s is not None and window_s < 2.0 * period_s:
        yield _conflict(
            "supervision.transmit_window_s",
            f"got {window_s:g}, expected at least two control periods ({2.0 * period_s:g} s)",
        )


def _window_errors(window_frames: int, max_window_errors: int) -> Iterator[ConfigIssue]:
    if max_window_errors >= window_frames:
        yield _conflict(
            "max_window_errors",
            f"got {max_window_errors}, expected fewer than window_frames ({window_frames})",
        )


RULES.on(StreamSupervisionConfig)(_window_errors)
RULES.on(StatusSupervisionConfig)(_window_errors)


def _jerk_needs_acceleration(
    jerk_key: str, jerk: float | None, acceleration_key: str, acceleration: float | None
) -> Iterator[ConfigIssue]:
    if jerk is not None and acceleration is None:
        yield _conflict(
            jerk_key,
            f"got {jerk:g} with {acceleration_key} off; expected an acceleration limit "
            "whenever jerk is limited",
        )


@RULES.on(OdometryConfig)
def _odometry_rate(max_update_hz: float, max_sample_interval_s: float) -> Iterator[ConfigIssue]:
    # The feed hands the filter only the latest sample of each wheel at each update: a wheel
    # interval longer than max_sample_interval_s would re-synchronise it and lose its motion.
    if 1.0 / max_update_hz >= max_sample_interval_s:
        yield _conflict(
            "max_update_hz",
            f"got {max_update_hz:g}, expected more than 1 / max_sample_interval_s "
            f"({1.0 / max_sample_interval_s:g} Hz)",
        )


# The two axis classes differ only in their units, so each names its own keys.
@RULES.on(LinearAxisLimits)
def _linear_jerk(acceleration_mps2: float | None, jerk_mps3: float | None) -> Iterator[ConfigIssue]:
    return _jerk_needs_acceleration("jerk_mps3", jerk_mps3, "acceleration_mps2", acceleration_mps2)


@RULES.on(AngularAxisLimits)
def _angular_jerk(
    acceleration_radps2: float | None, jerk_radps3: float | None
) -> Iterator[ConfigIssue]:
    return _jerk_needs_acceleration(
        "jerk_radps3", jerk_radps3, "acceleration_radps2", acceleration_radps2
    )


@RULES.on(RobotConfig)
def _jog(jog: JogConfig, control: ControlConfig) -> Iterator[ConfigIssue]:
    if jog.linear_speed_mps > jog.max_linear_speed_mps:
        yield _conflict(
            "jog.linear_speed_mps",
            f"got {jog.linear_speed_mps:g}, expected at most jog.max_linear_speed_mps "
            f"({jog.max_linear_speed_mps:g})",
        )
    if jog.angular_speed_radps > jog.max_angular_speed_radps:
        yield _conflict(
            "jog.angular_speed_radps",
            f"got {jog.angular_speed_radps:g}, expected at most jog.max_angular_speed_radps "
            f"({jog.max_angular_speed_radps:g})",
        )
    if jog.repeat_timeout_s > jog.deadman_timeout_s:
        yield _conflict(
            "jog.repeat_timeout_s",
            f"got {jog.repeat_timeout_s:g}, expected at most jog.deadman_timeout_s "
            f"({jog.deadman_timeout_s:g})",
        )
    if 2.0 / jog.send_hz > control.cmd_timeout_s:
        yield _conflict(
            "jog.send_hz",
            f"got {jog.send_hz:g}, expected at least 2 / control.cmd_timeout_s "
            f"({2.0 / control.cmd_timeout_s:g} Hz), so a held key never times out",
        )


def bus_load(cfg: RobotConfig) -> BusLoad:
    """The worst-case CAN bus load of a configuration (``firmware_proto.busload``)."""
    return _bus_load(cfg.can, cfg.control, cfg.firmware)


def _bus_load(can: CanConfig, control: ControlConfig, firmware: FirmwareConfig) -> BusLoad:
    return worst_case_bus_load(
        bitrate=can.bitrate,
        loop_hz=control.loop_hz,
        feedback_hz=1.0 / firmware.feedback_period_s,
        status_hz=1.0 / firmware.status_period_s,
        boards=len(WHEEL_ORDER),
        imu_hz=None if firmware.imu_period_s is None else 1.0 / firmware.imu_period_s,
    )


@RULES.on(RobotConfig)
def _bus_budget(
    can: CanConfig, control: ControlConfig, firmware: FirmwareConfig
) -> Iterator[ConfigIssue]:
    load = _bus_load(can, control, firmware)
    if load.fraction > MAX_FRACTION:
        yield _conflict(
            "can.bitrate",
            f"got {can.bitrate} with control.loop_hz = {control.loop_hz:g} and "
            f"firmware.feedback_period_s = {firmware.feedback_period_s:g}: worst-case bus "
            f"load {load.percent:.1f} %, expected at most {100 * MAX_FRACTION:g} %; raise "
            "can.bitrate or lower control.loop_hz (or the feedback rate)",
        )
