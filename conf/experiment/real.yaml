# The real-robot study of Section IV-B on the emulated real robot: the 4-motor tool
# (robot=micro_iges_real), the DART backend with the real robot's defects (backend=
# dart_real; a later backend=hardware on the emulator replaces it in `collect` and
# `track`), the free-z training circles at the tracker's 5 Hz (collection=real, 2700
# samples), the IV-B-1 BNNs (bnn=micro_iges_real), then Hi-MPC (IV-B-2 weights) and the
# pseudo-inverse on the 15 mm circle and the 20 mm square at z = 52 mm, and Tables III,
# IV, V and Figs. 6, 7. The tracking runs are a new homing session (session 1) and use
# the Laplace posterior (with mean-field σ_P at the noise floor everywhere, the secondary
# cannot keep the posture in the data: circle mean |e| x 10.6 mm instead of 2.3 mm).
defaults:
  - experiment_schema
  - _self_

name: real
collect: [robot=micro_iges_real, collection=real, backend=dart_real, noise=real]
train_bnn: [bnn=micro_iges_real]
evaluate_model: []
track: [backend=dart_real, backend.defects.session=1, posterior=laplace]
controllers: [himpc_real, pinv_real]
tracks: [circle_real, square_real]
path_overrides: {}
controller_overrides: {}
