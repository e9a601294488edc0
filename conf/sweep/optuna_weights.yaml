# @package _global_
# Weight tuning as a study (the paper tuned its MPC weights by hand): Hydra's Optuna
# sweeper minimises the value `himpc track` returns, the objective J [mm]: the mean tip
# error norm over the error window plus penalties for an incomplete run, bound
# violations, fallbacks and rejected commands (himpc_cli/stages/track.py), on a short
# circle. Run:
#   himpc track -m +sweep=optuna_weights paths.root=...            (6 trials, TPE, seed 0)
#   himpc track -m +sweep=optuna_weights hydra.sweeper.n_trials=20 controller=primary
# Weight lists are swept as quoted list literals (Optuna's categorical values must be
# scalars; the sweeper's override `key=[0.1]` is then parsed as a list). The best
# parameters are written to <sweep dir>/optimization_results.yaml; every trial is a run
# artifact, so `himpc compare sweep_dir=<sweep dir>` tabulates them.
defaults:
  - override /hydra/sweeper: optuna

path:
  duration: 6.0          # a short circle: ~30-60 control steps per trial

hydra:
  sweeper:
    direction: minimize
    study_name: himpc_weights
    storage: null
    n_trials: 6
    n_jobs: 1
    sampler:
      seed: 0
    params:
      controller.primary.weights.scaling: tag(log, interval(1.0, 100.0))
      controller.primary.weights.velocity: choice('[0.01]', '[0.1]', '[1.0]')
      controller.primary.weights.torque: choice('[1.0]', '[10.0]', '[100.0]')
