# The seeded fault campaign of tools/campaign (docs/campaign.md): one scenario file for both
# modes, in process (python-can's virtual bus, simulator and drive in one process) and with
# processes (`mecanum-drive run` + `mecanum-drive sim` on a bus such as vcan0).
#
# Each scenario: the drive is ACTIVE at `drive` (re-armed before each one), the fault is applied,
# and the row passes when the drive ends in `expect.state` with a reason matching `expect.reason`
# (a Python regular expression, searched in the reason `<source>: <rule> (<message>: <detail>)`,
# command/reasons.py) and every wheel's true speed (the simulator's ground truth) is below
# 0.1 rad/s within `bound` of the fault.  `bound` (and `detect`, the bound on the detection that
# the table shows next to it) is a sum of named terms that tools/campaign computes from the
# configuration in use (docs/campaign.md, "Bounds"), so this file holds for the default config and
# the HIL guest's slower one alike.  A duration may be given as {feedback_periods: N},
# {status_periods: N} or {command_timeouts: N} of that configuration.
#
# `modes` (default both): `in_process` only where the fault needs this process's hands on the
# drive's threads or its bus port; `processes` only where it needs the daemon as a process.
# `interfaces` (processes only): the python-can interfaces where the fault can be made.
# `hil: true` marks the scenarios tests/hil/test_campaign_vcan.py runs in the VM (their state and
# reason; the emulated guest cannot keep the bounds' real time, so there they are shown, not checked).
# `wheel: random` draws a wheel from `seed` (overridden by `tools/campaign --seed`).
name: fault-campaign
seed: 14
drive: {vx: 0.4, vy: 0.0, wz: 0.0}
scenarios:
  - name: front_left silent
    fault: {sim: {fault: silence, wheel: front_left, frames: all, duration_s: {feedback_periods: 40}}}
    expect: {state: FAULT, reason: '^front_left: deadline missed \(WheelFeedback: '}
    detect: [feedback_deadline]
    bound: [feedback_deadline, stop_ramp]
    hil: false  # timing only in the VM: a guest too slow for its bound (docs/campaign.md)
  - name: front_right silent
    fault: {sim: {fault: silence, wheel: front_right, frames: all, duration_s: {feedback_periods: 40}}}
    expect: {state: FAULT, reason: '^front_right: deadline missed \(WheelFeedback: '}
    detect: [feedback_deadline]
    bound: [feedback_deadline, stop_ramp]
  - name: rear_left silent
    fault: {sim: {fault: silence, wheel: rear_left, frames: all, duration_s: {feedback_periods: 40}}}
    expect: {state: FAULT, reason: '^rear_left: deadline missed \(WheelFeedback: '}
    detect: [feedback_deadline]
    bound: [feedback_deadline, stop_ramp]
  - name: rear_right silent
    fault: {sim: {fault: silence, wheel: rear_right, frames: all, duration_s: {feedback_periods: 40}}}
    expect: {state: FAULT, reason: '^rear_right: deadline missed \(WheelFeedback: '}
    detect: [feedback_deadline]
    bound: [feedback_deadline, stop_ramp]
  - name: feedback-only silent
    fault: {sim: {fault: silence, wheel: random, frames: feedback, duration_s: {feedback_periods: 40}}}
    expect: {state: FAULT, reason: '^{wheel}: deadline missed \(WheelFeedback: '}
    detect: [feedback_deadline]
    bound: [feedback_deadline, stop_ramp]
  - name: status-only silent
    fault: {sim: {fault: silence, wheel: random, frames: status, duration_s: {status_periods: 8}}}
    expect: {state: FAULT, reason: '^{wheel}: deadline missed \(WheelStatus: '}
    detect: [status_deadline]
    bound: [status_deadline, stop_ramp]
  - name: latched over-current
    fault: {sim: {fault: latch_fault, wheel: random, flag: over_current}}
    expect: {state: FAULT, reason: '^{wheel}: (fault OVER_CURRENT|in FAULT) \(Wheel(Status|Feedback): '}
    detect: [feedback_flag]
    bound: [feedback_flag, stop_ramp]
  - name: latched encoder fault
    fault: {sim: {fault: latch_fault, wheel: random, flag: encoder_fault}}
    expect: {state: FAULT, reason: '^{wheel}: (fault ENCODER_FAULT|in FAULT) \(Wheel(Status|Feedback): '}
    detect: [feedback_flag]
    bound: [feedback_flag, stop_ramp]
  - name: latched over-temperature (cause persists)
    fault: {sim: {fault: latch_fault, wheel: random, flag: over_temperature, duration_s: {status_periods: 3}}}
    expect: {state: FAULT, reason: '^{wheel}: (fault OVER_TEMPERATURE|in FAULT) \(Wheel(Status|Feedback): '}
    detect: [feedback_flag]
    bound: [feedback_flag, stop_ramp]
  - name: stuck counter
    fault: {impostor: {wheel: random, counter: stuck}}
    expect: {state: FAULT, reason: '^{wheel}: counter stuck \(WheelFeedback: '}
    detect: [feedback_window]
    bound: [feedback_window, stop_ramp]
  - name: counter jump
    fault: {impostor: {wheel: random, counter: jump}}
    expect: {state: FAULT, reason: '^{wheel}: counter jumps \(WheelFeedback: '}
    detect: [feedback_window]
    bound: [feedback_window, stop_ramp]
  - name: CRC storm
    fault: {sim: {fault: corrupt, wheel: random, corruption: crc, frames: all, duration_s: {feedback_periods: 40}}}
    expect: {state: FAULT, reason: '^{wheel}: frames corrupt \(WheelFeedback: '}
    detect: [feedback_window]
    bound: [feedback_window, stop_ramp]
  - name: short-frame storm
    fault: {sim: {fault: corrupt, wheel: random, corruption: length, frames: all, duration_s: {feedback_periods: 40}}}
    expect: {state: FAULT, reason: '^{wheel}: frames corrupt \(WheelFeedback: '}
    detect: [feedback_window]
    bound: [feedback_window, stop_ramp]
  - name: board reboot
    fault: {sim: {fault: reboot, wheel: random, downtime_s: {feedback_periods: 20}}}
    expect: {state: FAULT, reason: '^{wheel}: deadline missed \(WheelFeedback: '}
    detect: [feedback_deadline]
    bound: [feedback_deadline, stop_ramp]
  - name: board latency
    fault: {sim: {fault: latency, wheel: random, latency_s: {feedback_periods: 6}, direction: tx, duration_s: {feedback_periods: 40}}}
    expect: {state: FAULT, reason: '^{wheel}: deadline missed \(WheelFeedback: '}
    detect: [feedback_deadline]
    bound: [feedback_deadline, stop_ramp]
  - name: setpoints stop
    fault: {setpoints_stop: {}}
    expect: {state: ACTIVE, reason: '^all boards armed$'}
    bound: [cmd_timeout, limiter_stop]
  - name: client killed mid-drive
    fault: {client_killed: {}}
    expect: {state: ACTIVE, reason: '^all boards armed$'}
    bound: [loop, limiter_stop]
    hil: false  # timing only in the VM: a guest too slow for its bound (docs/campaign.md)
  - name: e-stop via API
    fault: {api_estop: {}}
    expect: {state: ESTOP, reason: '^e-?stop'}
    detect: [loop]
    bound: [loop, hard_stop]
  - name: e-stop via bus
    fault: {bus_frame: {frame: estop}}
    expect: {state: FAULT, reason: '^\w+: (fault ESTOP|in FAULT) \(Wheel(Status|Feedback): '}
    detect: [feedback_flag]
    bound: [hard_stop]
    hil: true
  - name: host transmit dead
    modes: [in_process]  # on vcan: `ip link set down` (root), tests/hil/test_bus_faults.py
    fault: {host: {transmit_dead: {command_timeouts: 3}}}
    expect: {state: FAULT, reason: '^host: cannot transmit \(WheelCommand: '}
    detect: [transmit]
    bound: [board_watchdog, stop_ramp]
  - name: host receive thread hung
    modes: [in_process]  # a thread of another process cannot be hung from outside
    fault: {host: {receive_hung: {feedback_periods: 60}}}
    expect: {state: FAULT, reason: '^host: receive path dead \(receive thread: '}
    detect: [receiver_timeout]
    bound: [receiver_timeout, stop_ramp]
  - name: control cycle exception
    modes: [in_process]  # needs an exception raised inside the daemon's control cycle
    fault: {host: {cycle_exception: null}}
    expect: {state: FAULT, reason: '^host: control cycle failed \(control cycle: '}
    detect: [loop]
    bound: [loop, hard_stop]
  - name: wrong firmware major
    modes: [in_process]  # `mecanum-drive sim` reports the DBC's major; in process a robot of major 1
    fault: {firmware_major: {major: 1}}  # protocol 1: the WheelFeedback layout before SampleTime
    expect: {state: DISABLED, reason: '^arm refused: \w+: firmware mismatch \(WheelStatus: protocol major 1, expected 2'}
    bound: [none]
  - name: bus-off
    # With processes, socketcan only: its error filter delivers error frames whatever the id
    # filters; other interfaces filter them by id (udp_multicast drops the restart frame).
    interfaces: [socketcan]
    fault: {bus_frame: {frame: bus_off}}
    expect: {state: FAULT, reason: '^bus: bus-off \(CAN error frame: '}
    detect: [loop]
    bound: [loop, stop_ramp]
    hil: true
  - name: daemon SIGSTOP / SIGCONT
    modes: [processes]
    fault: {signal: {signal: SIGSTOP, cont_after: {command_timeouts: 2}}}
    expect: {state: FAULT, reason: '^host: stalled \(control cycle: '}
    bound: [board_watchdog, stop_ramp]
    hil: true
  - name: daemon SIGTERM
    modes: [processes]
    fault: {signal: {signal: SIGTERM}}
    expect: {state: EXITED, reason: '^exit 0: signal SIGTERM received: shutting down'}
    bound: [shutdown]
  - name: daemon SIGHUP
    modes: [processes]
    fault: {signal: {signal: SIGHUP}}
    expect: {state: EXITED, reason: '^exit 0: signal SIGHUP received: shutting down'}
    bound: [shutdown]
  - name: daemon SIGKILL
    modes: [processes]
    fault: {signal: {signal: SIGKILL}}
    expect: {state: EXITED, reason: '^exit -9: boards latched [A-Z_|]*COMMAND_TIMEOUT'}
    bound: [board_watchdog, stop_ramp]
    hil: true
