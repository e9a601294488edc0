# BNN models of the simulated Micro-IGES (paper IV-A-1). Validated against BNNConfig
# (himpc_cli/bnn/stage_config.py, where every field is documented). Column patterns are
# regular expressions over the dataset's columns: input and output sizes come from the data.
defaults:
  - bnn_schema
  - _self_

kinematic:                       # θ -> P_err = P - P_app, one network per axis
  inputs: ['theta_\d+']
  targets: ['p_[xyz]']
  baseline: ['p_app_[xyz]']      # no such columns in the data: learn P directly
  hidden: [20]
  hidden_candidates: []          # e.g. [[20],[64],[64,64]]: chosen by train.select_by
  noise_key: tip_position_std    # β⁻¹ = (dataset noise std)² [m²]
  noise_std: null
  learn_noise: false
  prior_precision: 1.0
  rho_init: -6.0
  required: true
dynamic:                         # [θ, θ̇] -> τ, one network per motor torque
  inputs: ['theta_\d+', 'theta_dot_\d+']
  targets: ['tau_\d+']
  baseline: []
  hidden: [20, 10]
  hidden_candidates: []
  noise_key: motor_torque_std    # β⁻¹ = (dataset noise std)² [(N·m)²]
  noise_std: null
  learn_noise: false
  prior_precision: 1.0
  rho_init: -6.0
  required: false                # data without torques: the group is skipped
train:
  max_epochs: 300
  batch_size: 512
  lr: 0.02
  lr_final: 0.0003
  lr_decay_epochs: 300           # decay lr -> lr_final over these epochs, then lr_final
  val_fraction: 0.15
  val_split: random              # random | by_trajectory (whole motion patterns)
  patience: 40
  min_delta: 0.001
  select_by: val_nll             # hidden_candidates score: val_nll | evidence
  refit: false                   # by_trajectory: retrain the choice on all rows
posterior: meanfield             # default posterior of the model: meanfield | laplace
laplace:                         # Laplace / GGN posterior, fitted after VI
  enabled: true                  # false: mean-field only (large networks: minutes)
  prior_precision_init: 1.0      # α start of MacKay's evidence fixed point [-]
  max_iterations: 500
  tolerance: 1.0e-08             # relative change of α [-]
  eig_rtol: 1.0e-10              # |GGN eigenvalue| below this · max: round-off, set to 0
  rank: null                     # truncated CasADi form for the MPC (null: automatic)
  rank_tolerance: 0.02           # automatic rank: max relative error of σ²_epistemic [-]
