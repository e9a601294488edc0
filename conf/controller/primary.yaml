# The primary MPC alone (the paper's "MPC 1"): the Hi-MPC settings without the secondary.
defaults:
  - himpc
  - _self_

kind: primary
