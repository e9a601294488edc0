# experiment=real_cover with tracker feedback (beyond the paper): the cover data's
# models, paths and controllers, every track run with controller.feedback=tip (the
# output-disturbance observer on the 5 Hz EM tracker's reading, one frame per 0.2 s
# control period, observer settings of conf/controller/himpc_real.yaml). Collection and
# training are those of experiment=real_cover (reused from the store when it ran before).
defaults:
  - real_cover
  - _self_

name: real_cover_tip
track: [backend=hardware, backend.emulate=true, backend.defects.enabled=true,
        backend.drives.pdo_timeout=1.0, backend.drives.heartbeat_timeout=2.0,
        backend.defects.session=1, posterior=laplace, controller.feedback=tip]
