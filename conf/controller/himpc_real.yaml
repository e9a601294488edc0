# Hi-MPC on the real robot (paper IV-B-2): N = 10, Δt = 0.2 s, W_P = 1e7 I₃, W_s = 1e1,
# W_t = W_v = 1e0 I₄, W_ρ = 1e8 I₄, W_σP = 1e10 I₃ for both paths (positions in mm,
# see himpc_cli/control/units.py). Everything else as in himpc.yaml.
defaults:
  - himpc
  - _self_

# velocity_envelope off: the real collection moves slowly (velocity std 0.03-0.28 rad/s)
# while tracking needs up to ~6 rad/s (paper Table IV); k = 3 held the motors below
# 0.8 rad/s and stalled both paths (measured), and without it the true torques stay
# within the bounds (max 3.6e-3 of 4.3e-3 N·m on the square).
primary:
  weights:
    torque: [1.0]                     # W_t [1/(N·m)²]
    velocity: [1.0]                   # W_v [s²/rad²]
  velocity_envelope: 0.0
secondary:
  weights:
    torque: [1.0]
    velocity: [1.0]
  velocity_envelope: 0.0
# Tip feedback (controller.feedback=tip, experiment=real_tip): the observer's settings of
# himpc.yaml (one frame of the 5 Hz tracker per 0.2 s control period) and the frame's age
# at the step that receives it, 0 for the emulated tracker (its frame is taken at the
# SYNC that closes the period); a real tracker's latency goes here.
observer:
  latency: 0.0                 # λ [s]: P̃ taken at the step's time − λ for the residual
