# Primary config of `himpc reproduce` (schema: ReproduceStageConfig in
# himpc_cli/config/schema.py): collect -> train-bnn -> evaluate-model -> track (every
# controller x path) -> compare, one Markdown report. Each stage's config is composed
# from this conf/ tree with the experiment's overrides; existing artifacts are reused.
#   himpc reproduce                       # the paper's sizes (experiment=paper)
#   himpc reproduce experiment=smoke      # tiny sizes, < 2 min
defaults:
  - reproduce_schema
  - experiment: paper
  - paths: default
  - _himpc_hydra
  - _self_

results_dir: null   # null: <paths.root>/results/<experiment.name>
workers: 0          # processes running evaluate-model and the track runs side by side (0: one per CPU; 1: in turn) [-]
