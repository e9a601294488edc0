# A tiny cover collection for tests: 360 samples at 0.2 s, two pilot corrections.
defaults:
  - cover
  - _self_

n_samples: 360
sample_period: 0.2
pilot_iterations: 2
