"""Send a given list of CAN frames on a socketcan channel, from a separate process.

Usage: ``python tests/hil/frame_sender.py CHANNEL FRAMES_JSON``

``FRAMES_JSON`` is a JSON list of ``[arbitration_id, is_extended_id, data_hex]``. Frames are
sent in order; the process prints ``sent N`` and exits 0, or dies with python-can's error (for a
missing channel: ``OSError: [Errno 19] No such device``) and a non-zero status.
"""

from __future__ import annotations

import json
import sys

import can

#: Seconds one send may wait for room in the socket's transmit buffer.
SEND_TIMEOUT_S = 5.0


def main(argv: list[str]) -> int:
    """Send the frames named in ``argv`` and return the exit status."""
    channel, frames_json = argv
    frames = json.loads(frames_json)
    with can.Bus(interface="socketcan", channel=channel) as bus:
        for arbitration_id, is_extended_id, data_hex in frames:
            bus.send(
                can.Message(
                    arbitration_id=arbitration_id,
                    is_extended_id=is_extended_id,
                    data=bytes.fromhex(data_hex),
                ),
                timeout=SEND_TIMEOUT_S,
            )
    print(f"sent {len(frames)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
