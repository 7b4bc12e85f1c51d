"""``mecanum-drive replay FILE``: re-run the odometry offline over a recorded CAN log.

Reads a ``run --record`` file (candump ``.log``, ``.asc``, ``.blf`` with python-can's
``can.LogReader``; the CAN frames of an ``.mcap`` recording with the MCAP reader, the ``mcap``
extra), feeds the received wheel feedback to the odometry as the live loop does, with the
frames' timestamps as time (:func:`mecanum_drive.runtime.replay.replay_odometry`), and writes
the track: CSV to stdout, or ``--output`` as ``.csv`` or ``.json``.  A summary goes to stderr.
Exit status 0; 2 when the file cannot be used (missing, not a recording python-can can read, no
frame of this robot's boards in it); 78 when the configuration or ``--output`` cannot be used.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import IO, Any

from mecanum_drive.cli.common import add_config_option, finite_float, load_with_overrides
from mecanum_drive.cli.shell import EXIT_OK
from mecanum_drive.errors import UsageError


def _non_negative(text: str) -> float:
    value = finite_float(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "replay",
        help="re-run the odometry offline over a recorded CAN log (run --record)",
        description="Re-run the odometry over the wheel feedback of a CAN recording (candump "
        ".log, .asc, .blf, or the frames of an .mcap recording), with the frames' timestamps "
        "as time, and print or write the track.",
    )
    parser.add_argument("file", type=Path, metavar="FILE", help="the recording")
    add_config_option(parser)
    parser.add_argument(
        "--output",
        "-o",
        type=Path,
        metavar="TRACK",
        help="write the track to TRACK (.csv or .json) instead of CSV on stdout",
    )
    parser.add_argument(
        "--every",
        type=_non_negative,
        default=0.05,
        metavar="S",
        help="one track point per S seconds at most (default: 0.05; 0: every update)",
    )
    parser.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from mecanum_drive.bus.recording import read_recording
    from mecanum_drive.core.wheels import WHEEL_ORDER
    from mecanum_drive.runtime.replay import TRACK_COLUMNS, replay_odometry

    cfg = load_with_overrides(args)
    output: Path | None = args.output
    if output is not None and output.suffix.lower() not in (".csv", ".json"):
        raise UsageError(f"--output: got {str(output)!r}, expected a .csv or .json file")
    result = replay_odometry(read_recording(args.file), cfg, every_s=args.every)
    stats = result.stats
    shown = repr(str(args.file))
    if stats.frames == 0:
        raise UsageError(f"FILE: {shown} holds no CAN frames")
    if stats.board_frames == 0:
        nodes = ", ".join(str(cfg.wheels[w].node_id) for w in WHEEL_ORDER)
        raise UsageError(
            f"FILE: {shown} holds {stats.frames} CAN frames, none that this robot's boards "
            f"(node ids {nodes}) or its IMU sent"
        )
    if output is None:
        _write_csv(sys.stdout, result.track, TRACK_COLUMNS)
    else:
        try:
            with output.open("w", encoding="utf-8", newline="") as fh:
                if output.suffix.lower() == ".csv":
                    _write_csv(fh, result.track, TRACK_COLUMNS)
                else:
                    json.dump(
                        {
                            "source": str(args.file),
                            "first_stamp_s": stats.first_stamp_s,
                            "frames": stats.frames,
                            "feedback_frames": stats.feedback_frames,
                            "decode_errors": stats.decode_errors,
                            "distance_m": result.distance_m,
                            "outcomes": stats.outcomes,
                            "final": None if result.final is None else result.final.as_dict(),
                            "track": [p.as_dict() for p in result.track],
                        },
                        fh,
                        indent=1,
                    )
                    fh.write("\n")
        except OSError as exc:
            raise UsageError(
                f"--output: cannot write {str(output)!r}: {exc.strerror or exc}"
            ) from exc
    duration = stats.last_stamp_s - stats.first_stamp_s if stats.frames else 0.0
    print(
        f"replayed {args.file}: {stats.frames} frames over {duration:.2f} s "
        f"({stats.feedback_frames} feedback, {stats.sent_frames} sent by the host, "
        f"{stats.decode_errors} refused by the codec); {len(result.track)} track points",
        file=sys.stderr,
    )
    if result.final is not None:
        f = result.final
        print(
            f"final pose x={f.x_m:.4f} m y={f.y_m:.4f} m theta={f.theta_rad:.4f} rad; "
            f"path {result.distance_m:.3f} m",
            file=sys.stderr,
        )
    else:
        print("no odometry update: the recording holds no usable wheel feedback", file=sys.stderr)
    return EXIT_OK


def _write_csv(fh: IO[str], track: Any, columns: tuple[str, ...]) -> None:
    writer = csv.writer(fh, lineterminator="\n")
    writer.writerow(columns)
    for point in track:
        row = point.as_dict()
        writer.writerow([f"{row[c]:.6f}" for c in columns])
