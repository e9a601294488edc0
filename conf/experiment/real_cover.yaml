# The real-robot study (experiment=real: the 4-motor tool through the CANopen emulator
# with the real robot's defects, the same BNNs, controllers and paths) on data that
# cover the task instead of the paper's IV-B-1 circles: collection=cover (the tracking
# paths circle_real and square_real with commands corrected from measured pilot passes
# and self-motion excitation), at the EM tracker's 5 Hz and the paper's 2700 samples.
defaults:
  - real
  - _self_

name: real_cover
collect: [robot=micro_iges_real, collection=cover, "collection.paths=[circle_real,square_real]",
          collection.sample_period=0.2, collection.n_samples=2700, noise=real,
          backend=hardware, backend.emulate=true, backend.defects.enabled=true,
          backend.drives.pdo_timeout=1.0, backend.drives.heartbeat_timeout=2.0]
