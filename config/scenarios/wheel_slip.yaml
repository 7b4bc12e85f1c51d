# Traction loss: the rear-left wheel is on a slippery patch (a quarter of its traction) and
# spins up 30 % past its command while the three others grip and set the motion (the host's
# slip gate should name it), then the front-right motor trips on over-current.
name: wheel-slip
description: rear_left slips for 2 s, then front_right latches over-current
events:
  - at_s: 1.0
    fault: slip
    wheel: rear_left
    ground_fraction: 0.25
    spin: 0.3
    duration_s: 2.0
  - at_s: 4.0
    fault: latch_fault
    wheel: front_right
    flag: over_current     # also over_temperature, under_voltage, encoder_fault, ...
