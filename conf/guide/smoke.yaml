# Tiny rounds for tests and smoke runs.
defaults:
  - default
  - _self_

rounds: 1
samples_per_round: 120
centres: 3
