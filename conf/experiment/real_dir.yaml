# experiment=real with the hysteresis-aware kinematic model (beyond the paper):
# bnn=micro_iges_real_dir takes each motor's last command direction among its inputs,
# and the controllers hold it at the measured one over the horizon
# (himpc_cli/tracking/direction.py).
defaults:
  - real
  - _self_

name: real_dir
train_bnn: [bnn=micro_iges_real_dir]
evaluate_model: [selfmotion.enabled=false]   # the self-motion test needs θ-only inputs
