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
