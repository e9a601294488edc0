# @package _global_
# Hydra settings shared by every stage (included from each primary config's defaults).
# Single runs record their config under <paths.root>/hydra/runs/, multiruns under
# <paths.root>/sweeps/<time>/<job number>/; nothing is written to the working directory.
# The bridge (himpc_cli/hydra_bridge.py) stages a single run's record in a temp folder and
# moves it here only after the job succeeded and only if the store can be written; a
# sweep goes to a temp folder instead when the store cannot be written.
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
