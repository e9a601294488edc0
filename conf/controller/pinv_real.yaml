# The classical pseudo-inverse controller of paper IV-B-3 on the real robot (as pinv.yaml;
# the MPC weights it inherits are those of himpc_real.yaml and are not used).
defaults:
  - himpc_real
  - _self_

kind: pinv
pinv:
  gain: [2.0, 2.0, 2.0]   # K [1/s]
  dt: 0.2                 # control period [s]
  damping: 5.0e-5         # damped least squares λ [m/rad] (0: Moore-Penrose pseudo-inverse)
  clip: true              # saturate commands into the position/velocity bounds
