# The DART robot with the real robot's sources of error (DartRealBackendConfig,
# himpc_cli/backends/config.py; the model in himpc_cli/backends/defects.py). Motor lists:
# one entry per motor (roll, elbow1, elbow2, pitch, yaw); 0 switches a defect off,
# defects.enabled=false all of them.
defaults:
  - dart_real_schema
  - _self_

kind: dart
time_step: 0.001                 # internal forward-dynamics step [s], at most 1 ms
servo_stiffness: [50000.0, 50000.0, 50000.0, 50000.0, 50000.0, 50000.0, 50000.0]  # per joint [N·m/rad]
servo_damping: [300.0, 300.0, 300.0, 300.0, 300.0, 300.0, 300.0]        # per joint [N·m·s/rad]
defects:
  enabled: true
  backlash: [0.0, 0.6, 0.6, 0.6, 0.6]            # total gearbox/capstan play b [rad]
  hysteresis: [0.0, 0.4, 0.4, 0.4, 0.4]          # tendon-friction lag saturation h [rad]
  hysteresis_length: [1.0, 1.5, 1.5, 1.5, 1.5]   # travel κ building the lag up [rad]
  position_lag: 0.03                             # drive position-loop time constant τ [s]
  position_deadband: [0.0, 0.1, 0.1, 0.1, 0.1]   # drive stops within δ of the command [rad]
  home_offset_std: [0.0, 0.3, 0.3, 0.3, 0.3]     # manual homing offset θ_0 std [rad]
  session: 0                                     # homing session: θ_0 drawn from (seed, session)
  tracker_rate: 5.0                              # EM tracker frames [Hz] (0: every sample)
