# Bus-side trouble: the host must tolerate a few bad frames, notice a silent board and a board
# that reboots under it.
name: bus-trouble
description: corrupted feedback, added latency, a silent heartbeat and a reboot
events:
  - at_s: 1.0
    fault: corrupt
    wheel: front_right
    corruption: crc        # crc: one bit flipped; length: one byte short
    frames: feedback       # feedback, status or all
    count: 5               # stop after 5 frames (or give duration_s)
  - at_s: 2.0
    fault: corrupt
    wheel: rear_left
    corruption: length
    frames: all
    duration_s: 0.2
  - at_s: 3.0
    fault: latency
    wheel: rear_right
    latency_s: 0.02
    direction: both        # rx (to the board), tx (from the board) or both
    duration_s: 2.0
  - at_s: 4.0
    fault: silence
    wheel: front_left
    frames: status
    duration_s: 0.5
  - at_s: 6.0
    fault: reboot
    wheel: rear_right
    downtime_s: 0.3
