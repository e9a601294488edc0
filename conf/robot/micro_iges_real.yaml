# The real Micro-IGES tool of paper IV-B: the roll fixed (4 active motors), the real
# motors' torque bounds, the simulated tool's geometry (the EM reference sensor sits on the
# shaft's end, 9 mm before elbow 1: tip at 56 mm straight; the free-z training circles
# then lie at z = 50-54 mm around the z = 52 mm paths), half the paper's simulated
# link-length errors with alternating signs, and
# the real tool's masses (grams) and friction: normal motions (3-7 rad/s) need
# 0.2-0.5e-3 N·m, as in Table IV, the ±4.3e-3 N·m bounds are reached near 50 rad/s.
# Everything else as in micro_iges.yaml.
defaults:
  - micro_iges
  - _self_

name: micro_iges_real
active_motors: [1, 2, 3, 4]      # θ = [θ_e1, θ_e2, θ_W, θ_j1]; the roll is held at 0
motor_torque_bounds: [0.0043, 0.0043, 0.0043, 0.0043, 0.0043]  # ±τ_M [N·m] (IV-B-2)
link_length_errors: [0.001, -0.001, 0.0015, -0.0015, 0.002, -0.0015, 0.00115]  # [m]
link_masses: [0.002, 0.0004, 0.0005, 0.0004, 0.0005, 0.0003, 0.0003]  # [kg]: steel links
link_radius: 0.0015              # [m]
joint_damping: [0.01, 0.05, 0.05, 0.05, 0.05, 0.15, 0.08]  # tendon/sheath friction [N·m·s/rad]
