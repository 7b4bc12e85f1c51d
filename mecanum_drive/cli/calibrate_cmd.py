"""``mecanum-drive calibrate``: drive a short sequence, fit the geometry, print a config patch.

The sequence (straight forward and back, strafe left and right, rotate in place both ways) runs
through the same drive wiring as ``run`` (:func:`~mecanum_drive.runtime.drive.build_drive` on
the configured bus, or on a private python-can ``virtual`` bus with the simulated boards), so
only one program may own the bus: it is refused while a daemon answers on the configured
socket.  Each leg's true displacement comes from ``--source``:

* ``sim`` (the default): the simulator's ground truth.  The simulated robot's *true* geometry is
  ``--sim-truth-config FILE`` (default: the configuration itself) changed by ``--sim-radius-scale
  WHEEL=S``, ``--sim-lx-ly M`` and ``--sim-lateral-skid F``, so a test can make the host's
  geometry wrong on purpose.
* ``measured``: the user's measurement of each leg, asked on stdin after the leg (the drive is
  disarmed while it waits), or read from ``--measured FILE`` (YAML; docs/calibration.md).
* ``imu``: the chassis IMU's yaw rate, integrated (yaw only: the rotation legs, lx + ly only).

``measured`` and ``imu`` drive the configured bus, or with ``--simulate`` the simulated boards.
The fit, each leg's residual, the fit's residual and condition, and the patch (YAML of the
changed keys) go to stdout; progress per leg to stderr.  A file is written only with
``--write PATH`` (the input configuration only if PATH names it; its comments are kept).
Exit status: 0 after a fit, 1 when the fit is refused (ill-conditioned, a leg had a fault) or
on a bus fault, 2 on a bad option, 78 on a configuration error, 130 after Ctrl-C, SIGTERM or
SIGHUP (zero twist and DISARM sent first).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import re
import signal
import sys
import uuid
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mecanum_drive.cli.common import (
    add_bus_options,
    add_config_option,
    finite_float,
    given_bus_options,
    load_with_overrides,
    positive_float,
    refuse_unconfigurable_bus_options,
)
from mecanum_drive.cli.shell import EXIT_OK
from mecanum_drive.core.calibration import (
    DEFAULT_MAX_CONDITION,
    CalibrationError,
    CalibrationFit,
    FitParameter,
    LegMotion,
)
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel
from mecanum_drive.errors import ConfigError, UsageError

if TYPE_CHECKING:
    from mecanum_drive.bus.can_port import CanDriveHardware
    from mecanum_drive.config import RobotConfig
    from mecanum_drive.core.calibration import Leg
    from mecanum_drive.runtime.calibration import LegPlan
    from mecanum_drive.runtime.drive import Drive
    from mecanum_drive.sim.runner import SimRunner

SOURCES = ("sim", "measured", "imu")
#: Defaults of the sequence: well inside the default limits (1 m/s, 2 rad/s).
DEFAULT_DISTANCE_M = 1.0
DEFAULT_SPEED_MPS = 0.3
DEFAULT_ANGLE_DEG = 180.0
DEFAULT_ANGULAR_SPEED_RADPS = 0.8
#: A rotation leg of more than this cannot tell its translation from the path (a whole turn).
MAX_ANGLE_DEG = 270.0
MAX_DISTANCE_M = 5.0
#: The GIL switch interval while the drive runs, s (the daemon's).
SWITCH_INTERVAL_S = 0.0005


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "calibrate",
        help="drive a calibration sequence and fit radius scales, lx + ly and lateral scale",
        description="Drive straight forward and back, strafe left and right and rotate in "
        "place both ways; fit each wheel's radius_scale, the effective lx + ly (lx : ly kept) "
        "and geometry.lateral_scale by least squares; print the fit and a config patch "
        "(docs/calibration.md).  Writes nothing unless --write is given.",
    )
    add_config_option(parser)
    add_bus_options(parser, unconfigurable=False)
    parser.add_argument(
        "--source",
        choices=SOURCES,
        default=None,
        help="where each leg's true displacement comes from: the simulator's truth (default), "
        "the user's measurement, or the IMU's yaw (rotation legs and lx + ly only)",
    )
    parser.add_argument(
        "--measured",
        type=Path,
        metavar="FILE",
        help="with --source measured: the measurements as YAML instead of asking on stdin",
    )
    parser.add_argument(
        "--simulate",
        action="store_true",
        help="with --source measured or imu: drive the simulated boards (no hardware); "
        "--source sim always does",
    )
    sim = parser.add_argument_group("the simulated robot's true geometry (simulated boards only)")
    sim.add_argument(
        "--sim-truth-config",
        type=Path,
        metavar="FILE",
        help="a configuration whose geometry and wheels are the simulated robot's "
        "(default: --config's)",
    )
    sim.add_argument(
        "--sim-radius-scale",
        type=_wheel_scale,
        action="append",
        default=[],
        metavar="WHEEL=S",
        help="the true radius_scale of WHEEL (repeatable), e.g. front_left=1.03",
    )
    sim.add_argument(
        "--sim-lx-ly",
        type=positive_float,
        metavar="M",
        help="the true lx + ly, m (lx : ly as configured)",
    )
    sim.add_argument(
        "--sim-lateral-skid",
        type=finite_float,
        metavar="F",
        help="the simulator's sim.lateral_skid (strafing F short)",
    )
    sim.add_argument("--seed", type=int, help="random seed (overrides sim.seed)")
    seq = parser.add_argument_group("the sequence")
    seq.add_argument(
        "--distance",
        type=positive_float,
        default=DEFAULT_DISTANCE_M,
        metavar="M",
        help=f"length of each straight and strafe leg, m (default {DEFAULT_DISTANCE_M:g}, "
        f"at most {MAX_DISTANCE_M:g})",
    )
    seq.add_argument(
        "--speed",
        type=positive_float,
        default=DEFAULT_SPEED_MPS,
        metavar="M_S",
        help=f"speed of the straight and strafe legs, m/s (default {DEFAULT_SPEED_MPS:g}; at "
        "most limits.vx/vy.velocity_mps)",
    )
    seq.add_argument(
        "--angle",
        type=positive_float,
        default=DEFAULT_ANGLE_DEG,
        metavar="DEG",
        help=f"angle of each rotation leg, degrees (default {DEFAULT_ANGLE_DEG:g}, at most "
        f"{MAX_ANGLE_DEG:g})",
    )
    seq.add_argument(
        "--angular-speed",
        type=positive_float,
        default=DEFAULT_ANGULAR_SPEED_RADPS,
        metavar="RAD_S",
        help=f"yaw rate of the rotation legs, rad/s (default {DEFAULT_ANGULAR_SPEED_RADPS:g}; "
        "at most limits.wz.velocity_radps)",
    )
    parser.add_argument(
        "--max-condition",
        type=positive_float,
        default=DEFAULT_MAX_CONDITION,
        metavar="C",
        help=f"refuse a fit worse conditioned than C (default {DEFAULT_MAX_CONDITION:g})",
    )
    parser.add_argument(
        "--write",
        type=Path,
        metavar="PATH",
        help="write the configuration with the patch applied to PATH (the input "
        "configuration only if PATH is it; comments kept)",
    )
    parser.set_defaults(handler=_run)


def _wheel_scale(text: str) -> tuple[Wheel, float]:
    name, sep, value = text.partition("=")
    names = ", ".join(w.value for w in WHEEL_ORDER)
    try:
        wheel = Wheel(name.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"got {text!r}, expected WHEEL=S with WHEEL one of {names}"
        ) from None
    if not sep:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected WHEEL=S")
    return wheel, positive_float(value)


# ------------------------------------------------------------------------------------------------
# The options, checked before anything moves
# ------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, slots=True)
class _Options:
    source: str
    simulate: bool
    measured: dict[str, LegMotion] | None
    plans: list[LegPlan]
    parameters: frozenset[FitParameter]


def _check_options(args: argparse.Namespace, cfg: RobotConfig) -> _Options:
    """Every option, validated (each error names it).

    :raises UsageError: a bad or contradictory option.
    """
    from mecanum_drive.runtime.calibration import LEG_NAMES, ROTATION_LEGS, plan_sequence

    source = args.source or ("measured" if args.measured is not None else "sim")
    if args.measured is not None and source != "measured":
        raise UsageError(f"--measured: only with --source measured (got --source {source})")
    simulate = source == "sim" or bool(args.simulate)
    sim_options = [
        option
        for option, given in (
            ("--sim-truth-config", args.sim_truth_config is not None),
            ("--sim-radius-scale", bool(args.sim_radius_scale)),
            ("--sim-lx-ly", args.sim_lx_ly is not None),
            ("--sim-lateral-skid", args.sim_lateral_skid is not None),
            ("--seed", args.seed is not None),
        )
        if given
    ]
    if sim_options and not simulate:
        raise UsageError(
            f"{', '.join(sim_options)}: only with the simulated boards (--source sim or --simulate)"
        )
    if simulate and given_bus_options(args):
        raise UsageError(
            f"{', '.join(given_bus_options(args))}: the simulated boards run on a private "
            "virtual bus; bus options are for --source measured or imu on hardware"
        )
    refuse_unconfigurable_bus_options(args, "calibrate")
    if args.distance > MAX_DISTANCE_M:
        raise UsageError(f"--distance: got {args.distance:g} m, at most {MAX_DISTANCE_M:g}")
    if args.angle > MAX_ANGLE_DEG:
        raise UsageError(
            f"--angle: got {args.angle:g} deg, at most {MAX_ANGLE_DEG:g} (a whole turn hides "
            "the translation)"
        )
    if args.write is not None:
        _check_writable(args.write)
    legs = ROTATION_LEGS if source == "imu" else LEG_NAMES
    if source == "imu" and cfg.firmware.imu_period_s is None:
        raise UsageError(
            "--source imu: the configuration has no IMU (firmware.imu_period_s is null)"
        )
    try:
        plans = plan_sequence(
            cfg,
            distance_m=args.distance,
            speed_mps=args.speed,
            angle_rad=math.radians(args.angle),
            angular_speed_radps=args.angular_speed,
            legs=legs,
        )
    except CalibrationError as exc:
        raise UsageError(str(exc)) from exc
    measured = None
    if args.measured is not None:
        measured = load_measurements(args.measured, legs)
    parameters = (
        frozenset({FitParameter.LX_PLUS_LY}) if source == "imu" else frozenset(FitParameter)
    )
    return _Options(source, simulate, measured, plans, parameters)


def _check_writable(path: Path) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise UsageError(f"--write: {str(path)!r} is a directory")
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise UsageError(f"--write: cannot write in {str(parent)!r}")


def load_measurements(path: Path, legs: tuple[str, ...]) -> dict[str, LegMotion]:
    """``--measured FILE``: a YAML mapping of each leg's name to ``{dx_m, dy_m, dtheta_deg}``
    (``dx_m`` and ``dy_m`` together or not at all).

    :raises UsageError: unreadable, not YAML, a leg missing or unknown, a bad value (named).
    """
    from mecanum_drive.config import load_yaml_file

    try:
        data = load_yaml_file(path)
    except ConfigError as exc:
        raise UsageError(f"--measured: {exc}") from exc
    if not isinstance(data, dict):
        raise UsageError(f"--measured: {path}: expected a mapping of leg names")
    unknown = sorted(set(map(str, data)) - set(legs))
    missing = [leg for leg in legs if leg not in data]
    if unknown or missing:
        raise UsageError(
            f"--measured: {path}: "
            + "; ".join(
                ([f"unknown leg(s) {', '.join(unknown)}"] if unknown else [])
                + ([f"missing leg(s) {', '.join(missing)}"] if missing else [])
            )
            + f" (the legs: {', '.join(legs)})"
        )
    out = {}
    for leg in legs:
        entry = data[leg]
        if not isinstance(entry, dict) or set(entry) - {"dx_m", "dy_m", "dtheta_deg"}:
            raise UsageError(
                f"--measured: {path}: {leg}: expected a mapping with dtheta_deg and optionally "
                f"dx_m, dy_m, got {entry!r}"
            )
        values: dict[str, float | None] = {}
        for key in ("dx_m", "dy_m", "dtheta_deg"):
            value = entry.get(key)
            if value is None:
                values[key] = None
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise UsageError(
                    f"--measured: {path}: {leg}.{key}: got {value!r}, expected a number"
                )
            if not math.isfinite(value):
                raise UsageError(
                    f"--measured: {path}: {leg}.{key}: got {value!r}, expected a finite number"
                )
            values[key] = float(value)
        theta = values["dtheta_deg"]
        if theta is None:
            raise UsageError(f"--measured: {path}: {leg}.dtheta_deg: missing")
        if (values["dx_m"] is None) != (values["dy_m"] is None):
            raise UsageError(f"--measured: {path}: {leg}: give dx_m and dy_m together")
        out[leg] = LegMotion(math.radians(theta), values["dx_m"], values["dy_m"])
    return out


# ------------------------------------------------------------------------------------------------
# Truth sources
# ------------------------------------------------------------------------------------------------


class SimTruth:
    """The simulator's ground truth: the displacement in the leg's start frame, the heading
    unwrapped over the leg's polls; a board fault during the leg refuses it."""

    asks_user = False

    def __init__(self, runner: SimRunner) -> None:
        self._runner = runner
        self._x0 = self._y0 = self._th0 = self._last_th = self._turned = 0.0

    def begin(self, leg: LegPlan) -> None:
        pose = self._runner.truth().pose
        self._x0, self._y0, self._th0 = pose.x, pose.y, pose.theta
        self._last_th = pose.theta
        self._turned = 0.0

    def poll(self) -> None:
        from mecanum_drive.core.se2 import wrap_angle

        self._runner.check()
        truth = self._runner.truth()
        self._turned += wrap_angle(truth.pose.theta - self._last_th)
        self._last_th = truth.pose.theta
        faulty = [w.wheel.value for w in truth.wheels if int(w.faults) or w.down]
        if faulty:
            raise CalibrationError(f"the simulator reports a fault on {', '.join(faulty)}")

    def end(self, leg: LegPlan) -> LegMotion:
        self.poll()
        pose = self._runner.truth().pose
        c, s = math.cos(self._th0), math.sin(self._th0)
        ex, ey = pose.x - self._x0, pose.y - self._y0
        return LegMotion(self._turned, c * ex + s * ey, -s * ex + c * ey)


# ------------------------------------------------------------------------------------------------
# The command
# ------------------------------------------------------------------------------------------------


def _progress(line: str) -> None:
    print(f"calibrate: {line}", file=sys.stderr, flush=True)


def true_config(cfg: RobotConfig, args: argparse.Namespace) -> RobotConfig:
    """The simulated robot's configuration: ``--sim-truth-config`` (or ``cfg``) with the
    ``--sim-*`` options applied, on ``cfg``'s bus.

    :raises UsageError: the truth configuration has other boards than ``cfg``.
    :raises ConfigError: it, or an option applied to it, is invalid.
    """
    from mecanum_drive.config import load_config, parse_config

    base = load_config(args.sim_truth_config) if args.sim_truth_config is not None else cfg
    for wheel, wcfg in cfg.wheels.items():
        other = base.wheels[wheel]
        if (other.node_id, other.direction, other.gear_ratio, other.encoder_counts_per_rev) != (
            wcfg.node_id,
            wcfg.direction,
            wcfg.gear_ratio,
            wcfg.encoder_counts_per_rev,
        ):
            raise UsageError(
                f"--sim-truth-config: wheels.{wheel.value}: node_id, direction, gear_ratio and "
                "encoder_counts_per_rev must be those of --config (the same boards)"
            )
    data = base.to_dict()
    data["can"] = dataclasses.asdict(cfg.can)
    geo = data["geometry"]
    # The simulator ignores geometry.lateral_scale (the host's model); its skid is its own key.
    if args.sim_lx_ly is not None:
        ratio = args.sim_lx_ly / (geo["half_wheelbase_m"] + geo["half_track_m"])
        geo["half_wheelbase_m"] *= ratio
        geo["half_track_m"] *= ratio
    for wheel, scale in args.sim_radius_scale:
        data["wheels"][wheel.value]["radius_scale"] = scale
    if args.sim_lateral_skid is not None:
        data["sim"]["lateral_skid"] = args.sim_lateral_skid
    return parse_config(data, "the simulated robot (--sim-* options)")


@contextlib.contextmanager
def simulated_drive(
    cfg: RobotConfig, truth_cfg: RobotConfig, *, seed: int | None = None
) -> Iterator[tuple[Drive[CanDriveHardware], SimRunner]]:
    """The drive of ``cfg`` (started, through :func:`~mecanum_drive.runtime.drive.build_drive`)
    on a private virtual bus with the simulated boards of ``truth_cfg``; stopped (zero, DISARM,
    bus closed) and the simulator stopped on exit."""
    from mecanum_drive.bus.can_port import open_drive_bus
    from mecanum_drive.runtime.drive import build_drive
    from mecanum_drive.sim.robot import SimulatedRobot
    from mecanum_drive.sim.runner import SimRunner

    channel = f"mecanum-calibrate-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    bus = dataclasses.replace(cfg.can, interface="virtual", channel=channel)
    robot = SimulatedRobot(truth_cfg.replace(can=bus), seed=seed)
    with (
        _gil_switch_interval(),
        SimRunner.open(robot, interface="virtual", channel=channel) as runner,
    ):
        drive = build_drive(
            cfg.replace(can=bus), open_drive_bus(cfg.replace(can=bus)), realtime=False
        )
        try:
            drive.start()
            yield drive, runner
        finally:
            drive.stop()


@contextlib.contextmanager
def hardware_drive(cfg: RobotConfig) -> Iterator[Drive[CanDriveHardware]]:
    """The drive of ``cfg`` on its configured bus (started); stopped on exit.

    :raises UsageError: a daemon answers on the configured socket (it owns the bus).
    """
    from mecanum_drive.bus.can_port import open_drive_bus
    from mecanum_drive.jog.session import daemon_answers
    from mecanum_drive.runtime.drive import build_drive

    if daemon_answers(Path(cfg.daemon.socket_path)):
        raise UsageError(
            f"a daemon answers on {cfg.daemon.socket_path}: it owns the bus; stop it first"
        )
    with _gil_switch_interval():
        drive = build_drive(cfg, open_drive_bus(cfg), realtime=False)
        try:
            drive.start()
            yield drive
        finally:
            drive.stop()


@contextlib.contextmanager
def _gil_switch_interval() -> Iterator[None]:
    """As the daemon does: the control and simulator threads get the GIL within 0.5 ms, not
    Python's 5 ms (half a control period), whatever the main thread does."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        yield
    finally:
        sys.setswitchinterval(before)


def _run(args: argparse.Namespace) -> int:
    from mecanum_drive.runtime.calibration import (
        CalibrationRun,
        ImuTruth,
        MeasuredTruth,
        TruthSource,
    )
    from mecanum_drive.runtime.signals import ExitRequest

    cfg = load_with_overrides(args)
    options = _check_options(args, cfg)
    with contextlib.ExitStack() as stack:
        runner: SimRunner | None = None
        if options.simulate:
            drive, runner = stack.enter_context(
                simulated_drive(cfg, true_config(cfg, args), seed=args.seed)
            )
            where = "simulated boards"
        else:
            drive = stack.enter_context(hardware_drive(cfg))
            where = f"{cfg.can.interface}:{cfg.can.channel}"
        truth: TruthSource
        if options.source == "sim":
            assert runner is not None
            truth = SimTruth(runner)
        elif options.source == "imu":
            truth = ImuTruth(drive.hardware)
        else:
            truth = MeasuredTruth(options.measured, sys.stdin, _progress)
        _progress(
            f"{len(options.plans)} legs on {where}, truth from {options.source}; "
            "Ctrl-C stops at zero speed and disarms"
        )
        # SIGTERM and SIGHUP stop the sequence at its next poll; SIGINT stays Python's
        # KeyboardInterrupt, which also interrupts a prompt waiting on stdin.
        stop = stack.enter_context(ExitRequest((signal.SIGTERM, signal.SIGHUP)).capture())
        legs = CalibrationRun(drive, truth, progress=_progress, stop_requested=stop.is_set).run(
            options.plans
        )
    fit = _fit(cfg, legs, options, args.max_condition)
    patch = _patch(cfg, fit)
    _check_patch(args, patch)
    sys.stdout.write(format_report(cfg, fit, legs, options.source, patch))
    if args.write is not None:
        write_patched(args, patch)
        _progress(f"wrote {args.write}")
    return EXIT_OK


def _fit(
    cfg: RobotConfig, legs: list[Leg], options: _Options, max_condition: float
) -> CalibrationFit:
    from mecanum_drive.core.calibration import fit_geometry
    from mecanum_drive.runtime.calibration import prior_geometry

    prior = prior_geometry(cfg)
    return fit_geometry(legs, prior, options.parameters, max_condition=max_condition)


def _current_values(cfg: RobotConfig) -> dict[str, float]:
    values = {
        "geometry.half_wheelbase_m": cfg.geometry.half_wheelbase_m,
        "geometry.half_track_m": cfg.geometry.half_track_m,
        "geometry.lateral_scale": cfg.geometry.lateral_scale,
    }
    for wheel, wcfg in cfg.wheels.items():
        values[f"wheels.{wheel.value}.radius_scale"] = wcfg.radius_scale
    return values


def _patch(cfg: RobotConfig, fit: CalibrationFit) -> dict[str, dict[str, object]]:
    from mecanum_drive.core.calibration import geometry_patch

    return geometry_patch(
        fit, cfg.geometry.half_wheelbase_m, cfg.geometry.half_track_m, _current_values(cfg)
    )


def _input_path(args: argparse.Namespace) -> Path:
    from mecanum_drive.config import default_config_path

    return Path(args.config) if args.config is not None else default_config_path()


def _merged(data: object, patch: Mapping[str, Any]) -> Any:
    if not isinstance(data, dict) or not isinstance(patch, dict):
        return patch
    out = dict(data)
    for key, value in patch.items():
        out[key] = _merged(out.get(key), value) if isinstance(value, dict) else value
    return out


def _check_patch(args: argparse.Namespace, patch: Mapping[str, Any]) -> None:
    """The patched input configuration must load (the fitted values within their bounds).

    :raises CalibrationError: it does not (each out-of-bounds key named).
    """
    from mecanum_drive.config import load_yaml_file, parse_config

    path = _input_path(args)
    try:
        parse_config(_merged(load_yaml_file(path), patch), f"{path} with the patch")
    except ConfigError as exc:
        problems = "; ".join(str(issue) for issue in exc.issues)
        raise CalibrationError(
            f"the fitted values do not make a valid configuration ({problems}); check the "
            "measurements, the sequence and the wheels' directions"
        ) from exc


def _yaml(value: object) -> str:
    import yaml

    return yaml.safe_dump(value, sort_keys=False, default_flow_style=False)


def format_report(
    cfg: RobotConfig,
    fit: CalibrationFit,
    legs: list[Leg],
    source: str,
    patch: Mapping[str, Any],
) -> str:
    """The fit as text: the legs, the parameters, the residual and condition, the patch."""
    lines = [
        f"calibration fit: {len(legs)} legs, truth from {source}, "
        f"fitted {', '.join(sorted(p.value for p in fit.fitted))}",
        "",
        f"{'leg':<14}{'dx_m':>9}{'dy_m':>9}{'dtheta_deg':>12}{'residual_mm':>13}",
    ]
    for leg, res in zip(legs, fit.leg_residuals_m, strict=True):
        m = leg.motion
        dx = "?" if m.dx_m is None else f"{m.dx_m:.4f}"
        dy = "?" if m.dy_m is None else f"{m.dy_m:.4f}"
        lines.append(
            f"{leg.name:<14}{dx:>9}{dy:>9}{math.degrees(m.dtheta_rad):>12.2f}{res * 1e3:>13.3f}"
        )
    from mecanum_drive.runtime.calibration import prior_geometry

    prior = prior_geometry(cfg)
    geo = fit.geometry
    rows: list[tuple[str, float, float]] = [
        (f"wheels.{w.value}.radius_scale", prior.radius_scales[i], geo.radius_scales[i])
        for i, w in enumerate(WHEEL_ORDER)
    ]
    rows.append(("lx + ly (m)", prior.lx_plus_ly_m, geo.lx_plus_ly_m))
    rows.append(("geometry.lateral_scale", prior.lateral_scale, geo.lateral_scale))
    lines += ["", f"{'parameter':<34}{'config':>10}{'fitted':>10}{'change':>10}"]
    for name, before, after in rows:
        lines.append(
            f"{name:<34}{before:>10.4f}{after:>10.4f}{(after / before - 1.0) * 100:>+9.2f}%"
        )
    share = fit.residual_m / fit.path_m * 100.0 if fit.path_m > 0.0 else math.nan
    lines += [
        "",
        f"residual {fit.residual_m * 1e3:.3f} mm RMS per wheel and leg ({share:.4f} % of the "
        f"wheels' {fit.path_m:.2f} m path), condition {fit.condition:.1f}",
        "lx + ly is split in the configured ratio lx : ly (the legs observe only the sum)",
        "",
        "# config patch: the keys the fit changes"
        + (" (none: the configuration already fits)" if not patch else ""),
    ]
    text = "\n".join(lines) + "\n"
    if patch:
        text += _yaml(dict(patch))
    return text


# ------------------------------------------------------------------------------------------------
# --write: the input configuration with the patch applied, comments kept
# ------------------------------------------------------------------------------------------------


def write_patched(args: argparse.Namespace, patch: Mapping[str, Any]) -> None:
    """Write the input configuration with ``patch`` applied to ``--write``'s path.

    The keys are edited in the text, so comments and layout stay; if the result does not read
    back as the patched data (an unusual layout), the patched data is written as plain YAML
    instead (comments lost; said on stderr).  Written atomically (a temporary file renamed).

    :raises UsageError: the path cannot be written.
    """
    import yaml

    from mecanum_drive.config import load_yaml_text

    source = _input_path(args)
    text = source.read_text(encoding="utf-8")
    expected = _merged(load_yaml_text(text, str(source)), patch)
    edited = patch_yaml_text(text, patch)
    if edited is None or yaml.safe_load(edited) != expected:
        _progress(f"{source}: its layout could not be edited in place; writing plain YAML")
        edited = _yaml(expected)
    target: Path = args.write
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(edited, encoding="utf-8")
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UsageError(f"--write: cannot write {str(target)!r}: {exc.strerror or exc}") from exc


_KEY_LINE = re.compile(r"^(?P<indent> *)(?P<key>[A-Za-z_][\w-]*):(?P<rest>.*)$")


def patch_yaml_text(text: str, patch: Mapping[str, Any]) -> str | None:
    """``text`` (block-style YAML) with each leaf of ``patch`` set in place: the value replaced
    on its line (a trailing comment kept), or a line added at the end of its parent block.
    None when a parent mapping is not found as a block."""
    lines = text.splitlines(keepends=True)

    def leaves(node: Mapping[str, Any], path: tuple[str, ...]) -> list[tuple[tuple[str, ...], Any]]:
        out: list[tuple[tuple[str, ...], Any]] = []
        for key, value in node.items():
            if isinstance(value, dict):
                out += leaves(value, (*path, key))
            else:
                out.append(((*path, key), value))
        return out

    for path, value in leaves(patch, ()):
        if not _set_leaf(lines, path, value):
            return None
    return "".join(lines)


def _set_leaf(lines: list[str], path: tuple[str, ...], value: object) -> bool:
    start, end = 0, len(lines)
    for depth, key in enumerate(path):
        keyed = [
            (i, m)
            for i in range(start, end)
            if (m := _KEY_LINE.match(lines[i].rstrip("\n"))) is not None
        ]
        if not keyed:
            return False
        # The block's own keys sit at the indentation of its first key.
        child_indent = 0 if depth == 0 else len(keyed[0][1]["indent"])
        found = next(
            ((i, m) for i, m in keyed if len(m["indent"]) == child_indent and m["key"] == key),
            None,
        )
        last = depth == len(path) - 1
        if found is None:
            if not last or depth == 0:
                return False
            # Add the key at the end of the parent block, at its keys' indentation.
            insert_at = end
            while insert_at > start and not lines[insert_at - 1].strip():
                insert_at -= 1
            lines.insert(insert_at, f"{' ' * child_indent}{key}: {value!r}\n")
            return True
        i, m = found
        if last:
            body, hash_, comment = m["rest"].partition(" #")
            old = body.strip()
            if not old or old.startswith(("{", "[", "|", ">", "&", "*", "!")):
                return False
            new = repr(value)
            if hash_:
                # Keep the comment's column where the new value leaves room.
                room = len(body) - 1  # after the one space following the colon
                new_body = " " + new + " " * max(0, room - len(new))
            else:
                new_body = " " + new
            lines[i] = f"{m['indent']}{key}:{new_body}{hash_}{comment}\n"
            return True
        if m["rest"].strip().startswith("{"):
            # A one-line flow mapping (``front_left: {node_id: 0, ..., radius_scale: 1.0}``).
            return depth == len(path) - 2 and _set_flow_leaf(lines, i, path[-1], value)
        # Descend: the block is the following lines indented deeper than this key.
        width = len(m["indent"])
        block_end = i + 1
        while block_end < end:
            line = lines[block_end]
            stripped = line.strip()
            indent_of = len(line) - len(line.lstrip(" "))
            if stripped and not stripped.startswith("#") and indent_of <= width:
                break
            block_end += 1
        start, end = i + 1, block_end
    return False


def _set_flow_leaf(lines: list[str], index: int, key: str, value: object) -> bool:
    """Set ``key`` inside the one-line flow mapping on ``lines[index]``."""
    line = lines[index]
    open_at, close_at = line.find("{"), line.rfind("}")
    if open_at < 0 or close_at < open_at or "{" in line[open_at + 1 : close_at]:
        return False
    inner = line[open_at + 1 : close_at]
    entry = re.compile(rf"(^|,)(\s*){re.escape(key)}(\s*):(\s*)[^,]*")
    if entry.search(inner):
        inner = entry.sub(
            lambda m: f"{m[1]}{m[2]}{key}{m[3]}:{m[4] or ' '}{value!r}", inner, count=1
        )
    else:
        inner = f"{inner.rstrip()}, {key}: {value!r}"
    lines[index] = line[: open_at + 1] + inner + line[close_at:]
    return True
