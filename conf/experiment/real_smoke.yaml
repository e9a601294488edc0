# The real-robot study (experiment=real: the CANopen emulator with the defects) on tiny
# sizes for tests: 300 samples, smoke BNNs, 8 s paths.
# The emulator timeouts as in experiment=real.
defaults:
  - real
  - _self_

name: real_smoke
collect: [robot=micro_iges_real, collection=real, noise=real, backend=hardware,
          backend.emulate=true, backend.defects.enabled=true, collection.n_samples=300,
          backend.drives.pdo_timeout=1.0, backend.drives.heartbeat_timeout=2.0]
train_bnn: [bnn=micro_iges_real, bnn.train.max_epochs=30]
evaluate_model: [heldout.trajectory=null, selfmotion.enabled=false]
track: [backend=hardware, backend.emulate=true, backend.defects.enabled=true,
        backend.drives.pdo_timeout=1.0, backend.drives.heartbeat_timeout=2.0,
        backend.defects.session=1, posterior=laplace, path.duration=8.0]
