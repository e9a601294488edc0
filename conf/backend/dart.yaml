# DART simulation of the true robot (DartBackendConfig, himpc_cli/backends/config.py).
defaults:
  - backend_schema
  - _self_

kind: dart
time_step: 0.001                 # internal forward-dynamics step [s], at most 1 ms
servo_stiffness: [50000.0, 50000.0, 50000.0, 50000.0, 50000.0, 50000.0, 50000.0]  # per joint [N·m/rad]
servo_damping: [300.0, 300.0, 300.0, 300.0, 300.0, 300.0, 300.0]        # per joint [N·m·s/rad]
