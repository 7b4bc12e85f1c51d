"""The README's main job: a kinematics round trip on the default configuration.

For each twist of a short list it prints the four wheel speeds (inverse kinematics, then
desaturation to ``control.max_wheel_speed_radps``) and the twist recovered from them (forward
kinematics), with the slip residual.  The daemon-based demo replaces this once it lands.
"""

from __future__ import annotations

import sys

from mecanum_drive.config import load_config
from mecanum_drive.kinematics import desaturate, kinematics_from_config
from mecanum_drive.se2 import Twist
from mecanum_drive.wheels import WheelSpeeds

_COURSE = (
    ("forward", Twist(0.5, 0.0, 0.0)),
    ("strafe left", Twist(0.0, 0.5, 0.0)),
    ("rotate ccw", Twist(0.0, 0.0, 1.0)),
    ("diagonal", Twist(0.4, -0.4, 0.0)),
    ("arc", Twist(0.6, 0.2, 0.8)),
    ("too fast", Twist(1.5, 1.0, 2.0)),
)


def main() -> int:
    cfg = load_config()
    kin = kinematics_from_config(cfg)
    limit = cfg.control.max_wheel_speed_radps
    print(
        f"robot {cfg.robot_name!r}: r = {cfg.geometry.wheel_radius_m} m, "
        f"lx = {cfg.geometry.half_wheelbase_m} m, ly = {cfg.geometry.half_track_m} m, "
        f"wheel limit {limit} rad/s"
    )
    header = (
        f"{'case':<12} {'vx':>6} {'vy':>6} {'wz':>6} | {'FL':>7} {'FR':>7} {'RL':>7} "
        f"{'RR':>7} {'scale':>5} | {'vx':>6} {'vy':>6} {'wz':>6} {'resid':>7}"
    )
    print(header)
    print("-" * len(header))
    worst = 0.0
    for name, twist in _COURSE:
        wheels, scale = desaturate(kin.inverse_array(*twist.as_tuple()), limit)
        back = kin.forward(WheelSpeeds.from_array(wheels))
        resid = kin.slip_residual(wheels)
        expect = (twist.vx * scale, twist.vy * scale, twist.wz * scale)
        worst = max(worst, *(abs(a - b) for a, b in zip(back.as_tuple(), expect, strict=True)))
        print(
            f"{name:<12} {twist.vx:6.2f} {twist.vy:6.2f} {twist.wz:6.2f} | "
            + " ".join(f"{w:7.3f}" for w in wheels)
            + f" {scale:5.3f} | {back.vx:6.3f} {back.vy:6.3f} {back.wz:6.3f} {resid:7.1e}"
        )
    print(f"round trip: worst |forward(inverse(t)) - scale * t| = {worst:.2e}")
    return 0 if worst < 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
