# Hi-MPC on the real robot (paper IV-B-2): N = 10, Δt = 0.2 s, W_P = 1e7 I₃, W_s = 1e1,
# W_t = W_v = 1e0 I₄, W_ρ = 1e8 I₄, W_σP = 1e10 I₃ for both paths (positions in mm,
# see himpc_cli/control/units.py). Everything else as in himpc.yaml.
defaults:
  - himpc
  - _self_

primary:
  weights:
    torque: [1.0]                     # W_t [1/(N·m)²]
    velocity: [1.0]                   # W_v [s²/rad²]
secondary:
  weights:
    torque: [1.0]
    velocity: [1.0]
