# Primary config of `himpc train-bnn` (schema: TrainBNNStageConfig in
# himpc_cli/config/schema.py). Groups first, then this file's values (_self_ last).
defaults:
  - train_bnn_schema
  - bnn: micro_iges
  - paths: default
  - _himpc_hydra
  - _self_

dataset: latest          # dataset id, unique id prefix, or latest
drop_nonfinite: false    # drop rows with NaN/inf in the used columns instead of failing
seed: 0                  # initialisation, minibatch order, validation split, Flipout noise
own_data:                # defaults for data imported with import-data (himpc_cli/bnn/own_data.py)
  mode: auto             # auto: imported datasets only | on | off
  hidden_candidates: [[20], [64], [64, 64], [128, 128, 128]]  # where bnn.<group>.hidden_candidates is []
  max_epochs: 2000       # epoch cap where bnn.train.max_epochs is 300 (early stopping ends sooner)
  min_patterns: 3        # patterns needed for val_split=by_trajectory and refit=true
  seeds: 3               # seeds per group: the spread and the calibration rows
  calibrate: true        # scale σ per output on the seeds' validation rows
  calibration: total     # total: scale the whole σ | epistemic: its epistemic part first
  calibration_level: 2.0 # the ±kσ interval the scale makes cover its nominal share [σ]
  laplace_max_params: 2000  # Laplace posterior only for networks up to this size
