# The real-robot study (experiment=real: the CANopen emulator with the defects) on tiny
# sizes for tests: 300 samples, smoke BNNs, 8 s paths.
defaults:
  - real
  - _self_

name: real_smoke
collect: [robot=micro_iges_real, collection=real, noise=real, backend=hardware,
          backend.emulate=true, backend.defects.enabled=true, collection.n_samples=300]
train_bnn: [bnn=micro_iges_real, bnn.train.max_epochs=30]
evaluate_model: [heldout.trajectory=null, selfmotion.enabled=false]
track: [backend=hardware, backend.emulate=true, backend.defects.enabled=true,
        backend.defects.session=1, posterior=laplace, path.duration=8.0]
