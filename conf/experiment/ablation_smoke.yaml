# experiment=ablation on the smoke sizes (tests): 300 samples, 15 epochs, 5-6 s paths,
# the baseline and the paper-faithful variant only (any of experiment=ablation's with
# experiment.only_variants=[...]).
defaults:
  - ablation
  - _self_

name: ablation_smoke
collect: [collection=smoke]
train_bnn: [bnn=smoke]
track: [run.settle_time=1.0]
path_overrides:
  circle: [path.duration=6]
  square: [path.duration=6]
  circle10: [path.duration=5]
only_variants: [baseline, paper]
