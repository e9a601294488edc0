# Primary config of `himpc guide` (schema: GuideStageConfig in himpc_cli/config/schema.py):
# uncertainty-guided data rounds. Every key of `himpc track` (each round's run is a track
# run of the round's model with these settings) plus the `guide` group.
defaults:
  - guide_schema
  - controller: himpc
  - path: circle
  - backend: dart
  - guide: default
  - paths: default
  - _himpc_hydra
  - _self_

model: latest     # the starting model (round 0): id, unique id prefix, or latest
posterior: laplace       # meanfield | laplace for both BNN groups; null: the model's default
dynamic_posterior: null  # the dynamic group's alone (σ_τ); null: as posterior
seed: 0           # backend measurement noise of the runs and the excitation, new samples' split
run:
  approach_speed: 0.2
  max_time_factor: 3.0
  settle_tolerance: 0.001
  settle_time: 5.0
  start_tolerance: 1.0e-6
  start_iterations: 20
  workspace_check_step: 0.5
  reach_tolerance: 1.0e-4
  motor_limit_share: 0.98
  motor_limit_strict: false
  home_roll: data
  home_branch: data
  blas_threads: 1
