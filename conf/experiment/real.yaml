# The real-robot study of Section IV-B on the emulated real robot: the 4-motor tool
# (robot=micro_iges_real) through the hardware backend (backend=hardware: CiA 402 drives
# over CANopen and the EM tracker) played by the in-process emulator (emulate=true) with
# the real robot's defects (defects.enabled=true: the sizes of backend=dart_real, the
# tracker at 5 Hz; errors are the tracker's readings); the free-z training circles at
# the tracker's 5 Hz (collection=real, 2700 samples), the IV-B-1 BNNs
# (bnn=micro_iges_real), then Hi-MPC (IV-B-2 weights) and the pseudo-inverse on the
# 15 mm circle and the 20 mm square at z = 52 mm, and Tables III, IV, V and Figs. 6, 7.
# The tracking runs are a new homing session (session 1) and use the Laplace posterior
# (with mean-field σ_P at the noise floor everywhere, the secondary cannot keep the
# posture in the data: circle mean |e| x 10.6 mm instead of 2.3 mm). experiment=real_dart
# runs the same study on the DART backend directly (backend=dart_real, true-tip errors).
# The in-process emulator shares the host's CPU: on a loaded machine its PDOs came later
# than a real drive's 0.1 s (measured: a collect stopped by a missing tracker frame),
# so the emulated sessions wait up to 1 s for them and 2 s for a heartbeat.
defaults:
  - experiment_schema
  - _self_

name: real
collect: [robot=micro_iges_real, collection=real, noise=real, backend=hardware,
          backend.emulate=true, backend.defects.enabled=true,
          backend.drives.pdo_timeout=1.0, backend.drives.heartbeat_timeout=2.0]
train_bnn: [bnn=micro_iges_real]
evaluate_model: []
track: [backend=hardware, backend.emulate=true, backend.defects.enabled=true,
        backend.drives.pdo_timeout=1.0, backend.drives.heartbeat_timeout=2.0,
        backend.defects.session=1, posterior=laplace]
controllers: [himpc_real, pinv_real]
tracks: [circle_real, square_real]
path_overrides: {}
controller_overrides: {}
