# Gaussian measurement noise (NoiseConfig, himpc_cli/backends/config.py), paper Table I scale.
defaults:
  - noise_schema
  - _self_

tip_position_std: 1.0e-4         # per tip coordinate [m] (0.1 mm)
motor_torque_std: 3.0e-2         # per motor torque [N·m]
