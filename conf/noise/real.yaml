# Measurement noise of the real setup (paper IV-B): an EM tracker (Aurora-class, ~0.3 mm
# per coordinate) and the drives' torque readings (NoiseConfig, himpc_cli/backends/config.py).
defaults:
  - noise_schema
  - _self_

tip_position_std: 3.0e-4         # per tip coordinate [m] (0.3 mm)
motor_torque_std: 5.0e-5         # per motor torque [N·m]
