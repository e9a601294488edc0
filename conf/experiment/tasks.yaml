# The task suite: six paths none of which is the paper's, run with the default workflow
# for a new task: data that cover the suite's paths (collection=cover), the default BNNs,
# then MPC 1, Hi-MPC and the pseudo-inverse on each path. The paths are options of the
# path group (conf/path/): add your own by name to both lists (with --config-dir for a
# path config of your own).
defaults:
  - experiment_schema
  - _self_

name: tasks
collect: [collection=cover, "collection.paths=[star,triangle,lemniscate,helix,contour,square_tilted]"]
train_bnn: []
evaluate_model: []
track: []
controllers: [primary, himpc, pinv]
tracks: [star, triangle, lemniscate, helix, contour, square_tilted]
path_overrides: {}
controller_overrides: {}
