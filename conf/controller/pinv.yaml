# Pseudo-inverse kinematic controller θ̇ = J⁺ (Ṗ_d + K (P_d − P̃)) (paper IV-B-3): no
# bounds; the backend's command check is the only safety layer.
defaults:
  - himpc
  - _self_

kind: pinv
pinv:
  gain: [2.0, 2.0, 2.0]   # K [1/s]
  dt: 0.2                 # control period [s]
  damping: 0.0            # damped least squares λ (0: Moore-Penrose pseudo-inverse)
