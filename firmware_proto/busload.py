"""Worst-case CAN bus load of the protocol: frame lengths with bit stuffing, and the budget.

Frame length (Linux ``include/linux/can/length.h``, ``can_frame_bits()`` for a Classical CAN
standard frame)::

    stuffed  = 19 (SOF, id, RTR, IDE, FDF, DLC) + 8 * dlc + 16 (CRC15, CRC delimiter)
    worst    = stuffed + (stuffed - 1) // 4   # one stuff bit per 4 bits after the first
             + 9 (ACK slot, ACK delimiter, EOF) + 3 (intermission)
    nominal  = stuffed + 9 + 3                # no stuff bits

An 8-byte frame is 135 bits worst case and 111 bits without stuffing: 3,704 / 4,505 frames/s
at 500 kbit/s.  The load counts every cyclic message at its rate, with its real DLC from the
DBC; the event-driven EStop and BoardControl count at their DBC cycle time (the rate at which
they repeat while active) unless ``include_event_frames`` is False.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

#: `config check` warns above this worst-case load ...
WARN_FRACTION = 0.5
#: ... and rejects a configuration above this one.
MAX_FRACTION = 0.8

_HEADER_SFF_BITS = 19  # SOF 1, base id 11, RTR 1, IDE 1, FDF 1, DLC 4
_CRC_FIELD_BITS = 16  # CRC15 15, CRC delimiter 1
_FOOTER_BITS = 9  # ACK slot 1, ACK delimiter 1, EOF 7
_INTERMISSION_BITS = 3


def frame_bits(dlc: int, *, worst_case: bool = True, intermission: bool = True) -> int:
    """Bits on the wire of a Classical CAN standard (11-bit) data frame.

    :param dlc: data bytes (0..8).
    :param worst_case: include the maximum number of stuff bits.
    :param intermission: include the 3-bit intermission before the next frame.
    """
    if not 0 <= dlc <= 8:
        raise ValueError(f"dlc: got {dlc}, expected 0..8")
    stuffed = _HEADER_SFF_BITS + 8 * dlc + _CRC_FIELD_BITS
    if worst_case:
        stuffed += (stuffed - 1) // 4
    return stuffed + _FOOTER_BITS + (_INTERMISSION_BITS if intermission else 0)


def max_frames_per_s(bitrate: float, dlc: int = 8, *, worst_case: bool = True) -> float:
    """Frames per second that fill the bus completely (back to back, intermission included)."""
    return bitrate / frame_bits(dlc, worst_case=worst_case)


@dataclass(frozen=True, slots=True)
class BusLoadItem:
    """One message's share of the bus.

    :param frames_per_s: all boards together.
    :param frame_bits: worst-case bits per frame (stuffing and intermission included).
    """

    message: str
    dlc: int
    frames_per_s: float
    frame_bits: int
    bits_per_s: float
    fraction: float


@dataclass(frozen=True, slots=True)
class BusLoad:
    """The worst-case load of a configuration.

    :param bitrate: bit/s.
    :param fraction: worst-case share of the bus used, 0..1 (may exceed 1).
    """

    bitrate: float
    bits_per_s: float
    fraction: float
    items: tuple[BusLoadItem, ...]

    @property
    def percent(self) -> float:
        return 100.0 * self.fraction

    def describe(self) -> str:
        """One line: ``23.5 % of 500 kbit/s worst case (117.4 kbit/s)``."""
        return (
            f"{self.percent:.1f} % of {self.bitrate / 1000:g} kbit/s worst case "
            f"({self.bits_per_s / 1000:.1f} kbit/s)"
        )


def worst_case_bus_load(
    bitrate: float,
    loop_hz: float,
    feedback_hz: float,
    status_hz: float,
    boards: int = 4,
    imu_hz: float | None = None,
    *,
    include_event_frames: bool = True,
    dlc: Mapping[str, int] | None = None,
    event_hz: Mapping[str, float] | None = None,
) -> BusLoad:
    """Worst-case bus load of the protocol for one configuration.

    :param bitrate: bus bitrate in bit/s.
    :param loop_hz: control loop rate: one WheelCommand per board per cycle.
    :param feedback_hz: WheelFeedback rate of each board.
    :param status_hz: WheelStatus rate of each board.
    :param boards: number of wheel boards.
    :param imu_hz: ImuYawRate rate, or None without an IMU.
    :param include_event_frames: count EStop and BoardControl at their repeat rate.
    :param dlc: DLC per DBC message name; default read from the packaged DBC.
    :param event_hz: repeat rate of EStop and BoardControl; default 1 / their DBC cycle time.
    """
    if bitrate <= 0:
        raise ValueError(f"bitrate: got {bitrate}, expected > 0")
    if dlc is None or (include_event_frames and event_hz is None):
        from firmware_proto.codec import default_codec

        frames = {f.name: f for f in default_codec().frames}
        dlc = dlc if dlc is not None else {name: f.dlc for name, f in frames.items()}
        if event_hz is None:
            periods = {name: frames[name].cycle_time_s for name in ("EStop", "BoardControl")}
            event_hz = {name: 1.0 / period for name, period in periods.items() if period}
    rates: list[tuple[str, float]] = [
        ("WheelCommand", boards * loop_hz),
        ("WheelFeedback", boards * feedback_hz),
        ("WheelStatus", boards * status_hz),
    ]
    if imu_hz is not None:
        rates.append(("ImuYawRate", imu_hz))
    if include_event_frames and event_hz is not None:
        rates += [(name, hz) for name, hz in event_hz.items()]
    items = []
    for name, frames_per_s in rates:
        bits = frame_bits(dlc[name])
        items.append(
            BusLoadItem(
                message=name,
                dlc=dlc[name],
                frames_per_s=frames_per_s,
                frame_bits=bits,
                bits_per_s=frames_per_s * bits,
                fraction=frames_per_s * bits / bitrate,
            )
        )
    total = sum(item.bits_per_s for item in items)
    return BusLoad(bitrate=bitrate, bits_per_s=total, fraction=total / bitrate, items=tuple(items))
