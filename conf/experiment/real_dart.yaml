# The real-robot study (experiment=real) on the DART backend with the real robot's
# defects directly (backend=dart_real), without the CANopen drives and tracker: the same
# defects and sizes, errors of the true tip (known in simulation).
defaults:
  - real
  - _self_

name: real_dart
collect: [robot=micro_iges_real, collection=real, backend=dart_real, noise=real]
track: [backend=dart_real, backend.defects.session=1, posterior=laplace]
