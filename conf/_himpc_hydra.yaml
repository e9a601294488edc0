# @package _global_
# Hydra settings shared by every stage (included from each primary config's defaults).
# Single runs record their config under <paths.root>/hydra/runs/, multiruns under
# <paths.root>/sweeps/<time>/<job number>/; nothing is written to the working directory.
defaults:
  - override /hydra/job_logging: disabled
  - override /hydra/hydra_logging: disabled

hydra:
  run:
    dir: ${paths.root}/hydra/runs/${now:%Y%m%d-%H%M%S-%f}
  sweep:
    dir: ${paths.root}/sweeps/${now:%Y%m%d-%H%M%S-%f}
    subdir: ${hydra.job.num}
  job:
    chdir: false
