# The real-robot study of Section IV-B (experiment=real) through the hardware backend:
# the CiA 402 drives and the EM tracker over CANopen (backend=hardware), played by the
# in-process emulator (backend.emulate=true) with the real robot's defects switched on
# (backend.defects.enabled=true: the sizes of backend=dart_real, the tracker at 5 Hz).
# Errors are those of the emulated tracker's readings (no ground truth on hardware).
defaults:
  - real
  - _self_

name: real_hardware
collect: [robot=micro_iges_real, collection=real, noise=real, backend=hardware,
          backend.emulate=true, backend.defects.enabled=true]
track: [backend=hardware, backend.emulate=true, backend.defects.enabled=true,
        backend.defects.session=1, posterior=laplace]
