# Hysteresis-aware BNNs of the real robot (beyond the paper, its future work): as
# micro_iges_real, with each motor's last command direction theta_dir_i ∈ {−1, +1}
# (himpc_cli/collection/hysteresis.py) among the kinematic inputs: 8 → 20 → 1.
defaults:
  - micro_iges_real
  - _self_

kinematic:
  inputs: ['theta_\d+', 'theta_dir_\d+']
