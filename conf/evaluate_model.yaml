# Primary config of `himpc evaluate-model` (schema: EvaluateModelStageConfig in
# himpc_cli/config/schema.py).
defaults:
  - evaluate_model_schema
  - paths: default
  - _himpc_hydra
  - _self_

model: latest     # model id, unique id prefix, or latest
dataset: null     # null: the model's training dataset (lineage)
