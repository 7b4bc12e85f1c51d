# mecanum-drive robot configuration: the documented default for a typical 30 kg mecanum base.
#
# Units are in the key names (SI: m, s, rad, rad/s, m/s, m/s^2).  Axes follow REP-103: x forward,
# y left, z up, counter-clockwise positive.  Every key below shows its default; keys not listed
# in the schema are rejected (typos are errors).  Validate a file with:
#
#     mecanum-drive config check config/robot.yaml

robot_name: mecanum-demo

# Chassis geometry of the four-wheel X layout (docs/kinematics.md).  Required.
geometry:
  wheel_radius_m: 0.0762      # 6-inch mecanum wheel
  half_wheelbase_m: 0.25      # lx: body centre to the axle line, along x
  half_track_m: 0.22          # ly: body centre to the wheel's mid-plane, along y
  lateral_scale: 1.0          # true strafe over the wheels' estimate, 0.5-1.2 (rollers skid
                              # sideways: often 0.88); fitted by mecanum-drive calibrate

# One board per wheel.  Required: all four wheels, each with a unique node_id.
#   node_id                 CAN node id of the wheel's board (0..15); frame ids derive from it
#   direction               +1 if the board's positive speed rolls the robot forward, -1 if the
#                           motor is mounted mirrored (usual for the left side)
#   gear_ratio              motor revolutions per wheel revolution
#   encoder_counts_per_rev  counts per motor revolution, after quadrature decoding
#   radius_scale            calibration factor on wheel_radius_m (1.0 = nominal)
wheels:
  front_left:  {node_id: 0, direction: -1, gear_ratio: 14.0, encoder_counts_per_rev: 4096, radius_scale: 1.0}
  front_right: {node_id: 1, direction: 1, gear_ratio: 14.0, encoder_counts_per_rev: 4096, radius_scale: 1.0}
  rear_left:   {node_id: 2, direction: -1, gear_ratio: 14.0, encoder_counts_per_rev: 4096, radius_scale: 1.0}
  rear_right:  {node_id: 3, direction: 1, gear_ratio: 14.0, encoder_counts_per_rev: 4096, radius_scale: 1.0}

# The bus, in python-can's terms.  `--interface` / `--channel` on the command line override these.
can:
  interface: socketcan        # python-can interface name (socketcan, virtual, pcan, ...)
  channel: can0
  bitrate: 500000             # bit/s; `config check` prints the worst-case bus load

# The host's fixed-rate control loop.
control:
  loop_hz: 100.0              # 10..1000
  cmd_timeout_s: 0.5          # setpoint older than this -> zero twist
  timeout_stop: ramp          # ramp: decelerate through the limiter; hard: zero at once
  out_of_range_setpoint: reject  # reject or clamp setpoints beyond limits.*.velocity (NaN/inf: always rejected)
  max_wheel_speed_radps: 20.0 # wheel desaturation limit
  shutdown_zero_cycles: 5     # zero commands sent on shutdown before disarming
  realtime_priority: null     # SCHED_FIFO priority 1..99 when permitted; null leaves it alone
  lock_memory: false          # mlockall() when permitted
  gc_freeze: true             # gc.freeze() after start-up (a full collection costs ~24 ms)

# Body-twist limits per axis, applied before inverse kinematics.  null turns a limit off.
limits:
  vx: {velocity_mps: 1.0, acceleration_mps2: 1.0, deceleration_mps2: 2.0, jerk_mps3: null}
  vy: {velocity_mps: 1.0, acceleration_mps2: 1.0, deceleration_mps2: 2.0, jerk_mps3: null}
  wz: {velocity_radps: 2.0, acceleration_radps2: 3.0, deceleration_radps2: 6.0, jerk_radps3: null}

# How long the host waits for the boards before it declares a fault.
health:
  status_timeout_s: 0.35      # no WheelStatus within this -> board stale -> FAULT (behind supervision)
  feedback_timeout_s: 0.2     # no WheelFeedback within this while ACTIVE -> FAULT (behind supervision)
  arming_timeout_s: 1.0       # not all boards armed within this -> FAULT
  receiver_timeout_s: 0.25    # host receive thread silent this long (it wakes every 20 ms) -> FAULT

# What the wheel boards' firmware is configured to do (the simulator does the same).
firmware:
  command_timeout_s: 0.1      # no valid WheelCommand within this -> ramp to zero, fault bit
  feedback_period_s: 0.01     # WheelFeedback period (100 Hz; boards support up to 1 kHz)
  status_period_s: 0.1        # WheelStatus heartbeat period
  stop_deceleration_radps2: 100.0  # the board's own stop ramp
  imu_period_s: null          # ImuYawRate period if a chassis IMU is on the bus

# Windowed supervision of each board's cyclic frames (docs/control.md, "Supervision"): a frame
# is due (1 + tolerance) periods after the previous one, judged on the bus's time; more than
# miss_budget further periods without one, or more than max_window_errors sequence errors
# (repeated or jumping alive counters, frames the codec refuses) among the last window_frames,
# is a FAULT naming the board, the message and the rule.  A silent board is declared after
# (1 + tolerance + miss_budget) periods: 35 ms for the feedback, 0.25 s for the status.
supervision:
  feedback:                   # WheelFeedback of each board
    period_s: null            # expected period; null: firmware.feedback_period_s
    tolerance: 0.5            # a frame is late after (1 + tolerance) periods (CANopen: 1.5)
    miss_budget: 2            # further periods missed in a row still tolerated
    max_counter_delta: 2      # alive-counter step allowed beyond what the time gap explains
    window_frames: 16         # frames over which sequence errors count
    max_window_errors: 2      # more errors than this within the window -> FAULT
  status:                     # WheelStatus of each board (10 Hz: one miss fewer, shorter window)
    period_s: null            # null: firmware.status_period_s
    tolerance: 0.5
    miss_budget: 1
    max_counter_delta: 2
    window_frames: 8
    max_window_errors: 2
  imu:                        # ImuYawRate, only with firmware.imu_period_s: a warning, no FAULT
    period_s: null            # null: firmware.imu_period_s
    tolerance: 0.5
    miss_budget: 2
    max_counter_delta: 2
    window_frames: 16
    max_window_errors: 2
  transmit_window_s: null     # window of the send-failure budget; null: firmware.command_timeout_s
  transmit_error_budget: 8    # failed sends beyond this within the window -> FAULT "cannot transmit"

# Odometry filter (docs/odometry.md).  A "density" q grows a variance by q^2 * dt; the per-distance
# and per-angle terms by q^2 * |v| dt and q^2 * |wz| dt.
odometry:
  frame_id: odom
  child_frame_id: base_link
  wheel_speed_noise_radps: 0.05   # 1-sigma of a wheel's mean speed over one feedback period
  stamp_noise_s: 2.0e-5           # 1-sigma of a feedback sample's timestamp
  twist_variance_floor: 1.0e-8    # added to each variance of the measured twist
  linear_accel_noise_mps2: 0.1    # twist random walk density, m/s^2/sqrt(Hz)
  angular_accel_noise_radps2: 0.3 # twist random walk density, rad/s^2/sqrt(Hz)
  accel_noise_gain: 1.0           # the twist may also change by gain * |measured accel| * dt
  position_noise_floor_m: 1.0e-4  # drift at standstill, m/sqrt(s) (never zero)
  position_noise_per_sqrt_m: 0.002  # m per sqrt(m travelled)
  heading_noise_floor_rad: 1.0e-4 # drift at standstill, rad/sqrt(s) (never zero)
  heading_noise_per_sqrt_rad: 0.002 # rad per sqrt(rad turned)
  heading_noise_per_sqrt_m: 0.001 # rad per sqrt(m travelled)
  slip_gate_chi2: 10.83           # kinematic slip residual (1 dof, 99.9 %): suspect a wheel above
  innovation_gate_chi2: 16.27     # innovation (3 dof, 99.9 %): down-weight above
  reject_gate_chi2: 400.0         # innovation: reject above
  max_consecutive_rejections: 10  # then take the next measurement anyway (down-weighted)
  encoder_jump_limit_radps: 60.0  # a position change faster than this is a reset (re-sync)
  max_sample_interval_s: 0.5      # a wheel silent longer than this is re-synced, not integrated
  imu_yaw_rate_noise_radps: 0.01  # 1-sigma of the IMU yaw rate (used when an IMU is on the bus)
  imu_gate_chi2: 10.83            # IMU yaw-rate innovation (1 dof): reject above
  gyro_bias_initial_radps: 0.01   # with an IMU: 1-sigma of the gyro bias at start
  gyro_bias_noise_radps: 1.0e-4   # with an IMU: gyro bias random walk, rad/s/sqrt(s)
  imu_override_samples: 5         # IMU wins on yaw rate after this many disagreeing samples
  imu_max_yaw_accel_radps2: 30.0  # a self-consistent IMU changes its rate by at most this
  pose_history_s: 1.0             # an absolute pose this old is still fused at its time
  pose_gate_chi2: 16.27           # absolute pose innovation (3 dof, 99.9 %): reject above
  unused_axis_variance: 1.0e+6    # published variance of z, roll, pitch (never 1e308)
  max_update_hz: 250.0            # wheel measurements fused per second at most (10..1000; docs/odometry.md)

# The keyboard jog tool (mecanum-drive jog, docs/jog.md).  Speeds are also capped by limits.*.
jog:
  linear_speed_mps: 0.2       # starting linear speed (q/z, w/x scale it by 1.1 / 0.9)
  angular_speed_radps: 0.5    # starting angular speed (q/z, e/c)
  max_linear_speed_mps: 0.5   # ceiling of the speed keys
  max_angular_speed_radps: 1.0
  deadman_timeout_s: 0.7      # stop this long after a new key: > the terminal's repeat delay
  repeat_timeout_s: 0.3       # stop this long after the last repeat of a held key
  send_hz: 20.0               # twist re-sent this often (>= 2 / control.cmd_timeout_s)
  status_hz: 10.0             # screen refresh
  disarm_on_exit: true        # disarm after commanding zero when the jog exits

# The daemon, mecanum-drive run (docs/api.md): a local Unix domain socket only, no network
# listener.  `--socket PATH` on the command line overrides socket_path.
daemon:
  socket_path: /run/mecanum-drive/drive.sock  # AF_UNIX SOCK_SEQPACKET; absolute, <= 107 bytes
  socket_mode: "0660"         # octal file mode, quoted; who may command the robot
  socket_group: null          # group owning the socket (e.g. robot); null: the daemon's group
  telemetry_hz: 20.0          # highest and default subscription rate (<= 200)
  max_clients: 16             # connected clients at most
  client_rate_hz: 200.0       # requests/s per client (token bucket); excess dropped and counted
  client_burst: 50            # requests a client may burst above client_rate_hz
  notify_status_period_s: 1.0 # STATUS= to systemd this often (Type=notify)

# The simulated wheel firmware (mecanum-drive sim, run --simulate).
sim:
  motor_time_constant_s: 0.03
  max_wheel_accel_radps2: 200.0
  max_wheel_speed_radps: 25.0
  velocity_noise_radps: 0.005
  feedback_jitter_s: 0.0002
  seed: 0
  imu_noise_radps: 0.002      # chassis IMU (only with firmware.imu_period_s): 1-sigma noise
  imu_bias_radps: 0.0         # and constant bias of its yaw rate
  truth_step_s: 0.001         # ground-truth step while a wheel changes speed (path accuracy vs CPU)
  lateral_skid: 0.0           # rollers' sideways skid: true vy = (1 - this) x the wheels' (0..0.5; ~0.12 real)
