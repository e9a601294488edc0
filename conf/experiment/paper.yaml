# The paper's study (Section IV-A) at the default sizes: the circles collection, the
# default BNNs, and the three controllers on the 15 mm circle, the 20 mm square and the
# 10 mm circle from home.
defaults:
  - experiment_schema
  - _self_

name: paper
collect: []
train_bnn: []
evaluate_model: []
track: []
controllers: [primary, himpc, pinv]
tracks: [circle, square, circle10]
path_overrides: {}
