# The same chain on tiny sizes (CI): 300 samples, 15 epochs, 5-6 s paths.
defaults:
  - experiment_schema
  - _self_

name: smoke
collect: [collection=smoke]
train_bnn: [bnn=smoke]
evaluate_model: []
track: [run.settle_time=1.0]
controllers: [primary, himpc, pinv]
tracks: [circle, square, circle10]
path_overrides:
  circle: [path.duration=6]
  square: [path.duration=6]
  circle10: [path.duration=5]
controller_overrides: {}
