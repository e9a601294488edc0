# The paper's study on data that cover the task: collection=cover (the tracking paths with
# pilot-corrected targets and self-motion excitation) instead of the paper's circles.
defaults:
  - experiment_schema
  - _self_

name: cover
collect: [collection=cover]
train_bnn: []
evaluate_model: []
track: []
controllers: [primary, himpc, pinv]
tracks: [circle, square, circle10]
path_overrides: {}
