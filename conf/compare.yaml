# Primary config of `himpc compare` (schema: CompareStageConfig in
# himpc_cli/config/schema.py). Examples:
#   himpc compare                                   # latest run per controller x path x backend
#   himpc compare 'runs=[run-1a2b,run-3c4d]'
#   himpc compare sweep_dir=data/sweeps/20250101-120000-000000
defaults:
  - compare_schema
  - paths: default
  - _himpc_hydra
  - _self_

runs: []                # run ids or unique prefixes
sweep_dir: null         # a `himpc track -m ...` sweep folder
model: null             # default selection: runs of this model (null: the newest run's model)
evaluate_missing: true  # run evaluate-model when a model has no evaluation (Table I)
strict: false           # fail on any bad run/job instead of warning and comparing the rest
