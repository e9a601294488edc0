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
# Per-path extra track overrides. The paper tuned the MPC weights for each test (the same
# for MPC 1 and Hi-MPC) but published only the circle's, which conf/controller/ holds, so
# the square and the 10 mm circle run with the circle's weights unless set here, e.g.
#   path_overrides: {square: [controller.primary.weights.scaling=5.0,
#                             controller.secondary.weights.scaling=5.0]}
# controller_overrides: the same per path AND controller option, applied after them, e.g.
#   controller_overrides: {square: {himpc: [controller.secondary.weights.variance=[1e12]]}}
path_overrides: {}
controller_overrides: {}
