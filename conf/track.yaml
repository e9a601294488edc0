# Primary config of `himpc track` (schema: TrackStageConfig in himpc_cli/config/schema.py).
# The robot and the measurement noise come from the model's lineage (the config its
# training data was collected with), not from this file.
defaults:
  - track_schema
  - controller: himpc
  - path: circle
  - backend: dart
  - paths: default
  - _himpc_hydra
  - _self_

model: latest     # model id, unique id prefix, or latest
posterior: laplace       # meanfield | laplace for both BNN groups; null: the model's default
dynamic_posterior: null  # the dynamic group's alone (σ_τ); null: as posterior
seed: 0           # backend measurement noise
run:
  approach_speed: 0.2         # approach home -> first point: peak speed / velocity bound [-]
  max_time_factor: 3.0        # safety cap: stop after 3 T of control time [-]
  settle_tolerance: 0.001     # home-start paths: metrics start once |e| <= 1 mm [m] ...
  settle_time: 5.0            # ... or after 5 s, whichever comes first [s]
  start_tolerance: 1.0e-6     # on_path start: corrected-model tip within 1 µm of P_d(0) [m] ...
  start_iterations: 20        # ... in at most 20 corrected-target IK solves [-]
  workspace_check_step: 0.5   # IK reachability check of the path every 0.5 s [s] (0: off)
  reach_tolerance: 1.0e-4     # ... warn where the BNN-corrected model misses it by > 0.1 mm [m]
  motor_limit_share: 0.98     # ... warn where a planned motor position passes 98 % of its bound [-] (0: off)
  motor_limit_strict: false   # ... and stop before the run instead of warning
  home_roll: data             # home-start paths: data (the straight tool rolled so the data mean bend
                              # points at P_d(0); the tip does not move) or zero (θ = 0)
  home_branch: data           # home-start paths: positioned first in the data's posture family at
                              # P_d(0) (data) or moved by the controllers from straight (none)
  blas_threads: 1             # numpy's BLAS threads in the closed loop (0: library default) [-]
