# Primary config of `himpc evaluate-model` (schema: EvaluateModelStageConfig in
# himpc_cli/config/schema.py; the test options: himpc_cli/evaluation/config.py).
defaults:
  - evaluate_model_schema
  - paths: default
  - _himpc_hydra
  - _self_

model: latest     # model id, unique id prefix, or latest
dataset: null     # null: the model's training dataset (lineage)
paper_tests: auto # held-out curve and self-motion: auto (on for collected data, off for imported) | on | off
heldout:
  trajectory: 2   # collection circle of the model's dataset held out (column `trajectory`); null: no test
selfmotion:
  enabled: true   # null-space scans of the true kinematics away from the data
  n_postures: 20  # start postures, a seeded sample of the train split
  length: 10.0    # arc length per direction [data stds of θ]
  step: 0.25      # arc length per step [data stds of θ]
  seed: 0         # seed of the start postures and scan directions
  bin_edges: [0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0]  # distance bins [data stds]
runs: []          # stored track runs (ids, prefixes, latest) for the closed-loop test
targets:
  off_data_distance: 3.0  # distance above which a posture is off the data [data stds]
gp:                       # ARD Gaussian-process baseline rows (scikit-learn)
  enabled: null           # null: on for collected data, off for imported data | true | false
  groups: [kinematic]     # model groups with a baseline
  max_train_rows: 2000    # posterior on at most this many training rows (seeded subset)
  all_rows: null          # every training row (sparse GP beyond max_train_rows); null: imported data only
  hyper_rows: 400         # hyper-parameters fitted on this many of them
  restarts: 0             # extra restarts of the marginal-likelihood optimiser
  seed: 0
mlp:                      # MLP-ensemble baseline rows (scikit-learn)
  enabled: null           # null: on for imported data, off for collected data | true | false
  members: 5              # networks in the ensemble
  hidden: [64, 64]        # hidden layer widths
  holdout_fraction: 0.15  # training rows each member leaves out for its noise variance
  max_iter: 500           # epoch cap per member (early stopping ends sooner)
  seed: 0                 # member k: seed + k
