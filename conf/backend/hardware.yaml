# The real robot: CiA 402 drives over CANopen and an EM tracker (HardwareBackendConfig,
# himpc_cli/hardware/config.py). The DART fields and `defects` below describe the
# emulated robot (emulate=true, himpc emulate). See README "Hardware backend".
defaults:
  - hardware_schema
  - _self_

kind: hardware
time_step: 0.001                 # emulator: internal forward-dynamics step [s]
servo_stiffness: [50000.0, 50000.0, 50000.0, 50000.0, 50000.0, 50000.0, 50000.0]  # emulator [N·m/rad]
servo_damping: [300.0, 300.0, 300.0, 300.0, 300.0, 300.0, 300.0]        # emulator [N·m·s/rad]
defects:                         # the emulator's real-robot defects (as backend=dart_real)
  enabled: false                 # true: play them (one entry per motor of the full robot)
  backlash: [0.0, 0.6, 0.6, 0.6, 0.6]            # total gearbox/capstan play b [rad]
  hysteresis: [0.0, 0.4, 0.4, 0.4, 0.4]          # tendon-friction lag saturation h [rad]
  hysteresis_length: [1.0, 1.5, 1.5, 1.5, 1.5]   # travel κ building the lag up [rad]
  position_lag: 0.03                             # drive position-loop time constant τ [s]
  position_deadband: [0.0, 0.1, 0.1, 0.1, 0.1]   # drive stops within δ of the command [rad]
  home_offset_std: [0.0, 0.3, 0.3, 0.3, 0.3]     # manual homing offset θ_0 std [rad]
  session: 0                                     # homing session: θ_0 drawn from (seed, session)
  tracker_rate: 5.0                              # emulated tracker frames [Hz] (0: every SYNC)
bus:
  interface: virtual             # python-can: socketcan, pcan, kvaser, virtual, udp_multicast, ...
  channel: himpc                 # e.g. can0, PCAN_USBBUS1
  bitrate: 1000000               # [bit/s]
  options: {}                    # more python-can interface arguments, e.g. {port: 43113}
drives:
  node_ids: []                   # one per active motor; empty: 1..n
  mode: csp                      # csp (cyclic synchronous position) | pp (profile position)
  counts_per_revolution: [65536.0]  # encoder counts per motor revolution (1 entry or n)
  gear_ratio: [1.0]              # motor revolutions per revolution of θ (1 entry or n)
  rated_torque: []               # 0x6076 [N·m], whole mN·m (1 entry or n); empty: the torque bounds
  heartbeat_period: 0.05         # written to 0x1017 [s]
  heartbeat_timeout: 0.25        # older heartbeat: drive silent [s] (a host stall restarts the age)
  pdo_timeout: 0.1               # TPDOs due this long after a SYNC [s]; later: late (warning, the step waits)
  pdo_miss_limit: 3              # no TPDO within pdo_miss_limit × pdo_timeout: drive silent [-]
  sdo_timeout: 0.3               # [s]
  bringup_timeout: 2.0           # [s]
tracker:
  kind: emulated                 # emulated | ndi
  port: ""                       # NDI serial port, e.g. /dev/ttyUSB0; empty: probe
  reference_port: 0              # NDI tool index of the reference sensor
  tip_port: 1                    # NDI tool index of the tip sensor
  base_from_reference: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
  node_id: 100                   # emulated tracker's CANopen node id
  volume_min: [-0.25, -0.25, -0.25]  # emulated tracking volume [m]
  volume_max: [0.25, 0.25, 0.25]
  quality_limit: 0.001           # NDI: RMS error beyond it = out of volume [m]
  max_frame_age: 0.25            # pass on the last good frame this long without a new one [s]
emulate: false                   # start the emulator in-process on the bus
realtime: null                   # null: real time unless emulate
home_speed: 0.2                  # reset: fraction of the velocity bounds [-]
faults:                          # emulator fault injection (emulated time [s]; null = never)
  silent_motor: null
  silent_at: null
  emcy_motor: null
  emcy_at: null
  emcy_code: 8976                # 0x2310 continuous over-current
  tracker_dropout_at: null
  tracker_out_of_volume_at: null
  late_motor: null               # this drive answers one SYNC late (heartbeat goes on)
  late_at: null                  # the first SYNC at or after this time [s]
  late_by: 0.0                   # by this much [s]
log_dir: null                    # session logs; null: <paths.root>/logs/<stage>-<UTC time>-<pid>/ (kept on failure)
