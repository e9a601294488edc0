# Pseudo-inverse kinematic controller θ̇ = J⁺ (Ṗ_d + K (P_d − P̃)) (paper IV-B-3), with
# damped least squares and its commands saturated into the bounds like a classical
# controller's (clip: false sends them raw; the backend's check then rejects them).
defaults:
  - himpc
  - _self_

kind: pinv
pinv:
  gain: [2.0, 2.0, 2.0]   # K [1/s]
  dt: 0.2                 # control period [s]
  damping: 5.0e-5         # damped least squares λ [m/rad] (0: Moore-Penrose pseudo-inverse)
  clip: true              # saturate commands into the position/velocity bounds
