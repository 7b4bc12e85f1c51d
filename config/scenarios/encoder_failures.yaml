# Encoder trouble on the front-left wheel: first a silent freeze the board does not notice (the
# host must see it from the slip residual), then a detected encoder fault whose cause persists
# for a second (a ClearFaults during that second latches it again).
#
#     mecanum-drive sim --config config/robot.yaml --scenario config/scenarios/encoder_failures.yaml
name: encoder-failures
description: frozen encoder on front_left, then a latched encoder fault that persists 1 s
events:
  - at_s: 2.0
    fault: freeze_encoder
    wheel: front_left
    duration_s: 1.0
  - at_s: 5.0
    fault: latch_fault
    wheel: front_left
    flag: encoder_fault
    duration_s: 1.0
