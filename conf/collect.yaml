# Primary config of `himpc collect` (schema: CollectStageConfig in
# himpc_cli/config/schema.py). Groups first, then this file's own values (_self_ last),
# so the values below win over the groups and command-line overrides win over both.
defaults:
  - collect_schema
  - robot: micro_iges
  - backend: dart
  - collection: circles
  - noise: default
  - paths: default
  - _himpc_hydra
  - _self_

seed: 0                          # noise and train/test split seed [-]
# ik: inverse-kinematics settings (IKSettings, himpc_cli/robot/ik.py); defaults from the
# schema, e.g. override with ik.max_iterations=100. Print them with `himpc collect --cfg job`.
