# The real-robot study (experiment=real) on tiny sizes for tests: 300 samples, smoke
# BNNs, 8 s paths.
defaults:
  - real
  - _self_

name: real_smoke
collect: [robot=micro_iges_real, collection=real, backend=dart_real, noise=real,
          collection.n_samples=300]
train_bnn: [bnn=micro_iges_real, bnn.train.max_epochs=30]
evaluate_model: [heldout.trajectory=null, selfmotion.enabled=false]
track: [backend=dart_real, backend.defects.session=1, posterior=laplace, path.duration=8.0]
