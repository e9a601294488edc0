# Tiny training budget for tests and smoke runs.
defaults:
  - micro_iges
  - _self_

train:
  max_epochs: 15
  lr_decay_epochs: 15
  patience: 5
