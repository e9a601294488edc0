# The paper's study (experiment=paper) at five study seeds: one study per seed (each seed
# seeds collect, train-bnn and every track run), run side by side through the Hydra
# launcher (default joblib, 2 jobs; hydra/launcher=submitit_slurm on a cluster), then a
# cross-seed report (median, worst and spread per path and controller; each trend as
# "holds at k of K seeds") in <paths.root>/results/seeds, each seed's own in seed-S/.
defaults:
  - paper
  - _self_

name: seeds
seeds: [0, 1, 2, 3, 4]
