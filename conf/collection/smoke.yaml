# A tiny collection for tests and smoke runs: 300 samples, 20 s per circle.
defaults:
  - circles
  - _self_

n_samples: 300
sample_period: 0.2
