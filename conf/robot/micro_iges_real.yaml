# The real Micro-IGES robot of paper IV-B: the roll is fixed, 4 active motors, and the
# real motors' torque bounds. Everything else as in micro_iges.yaml.
defaults:
  - micro_iges
  - _self_

name: micro_iges_real
active_motors: [1, 2, 3, 4]      # θ = [θ_e1, θ_e2, θ_W, θ_j1]; the roll is held at 0
motor_torque_bounds: [0.0043, 0.0043, 0.0043, 0.0043, 0.0043]  # ±τ_M [N·m]
