# Primary config of `himpc import-data` (schema: ImportStageConfig in
# himpc_cli/config/schema.py). Example:
#   himpc import-data file=log.csv robot_name=my_snake 'columns.motors=[m1,m2,m3]'
#       'columns.tip=[x,y,z]' units.tip=0.001 noise.tip_position_std=2e-4
defaults:
  - import_data_schema
  - paths: default
  - _himpc_hydra
  - _self_

file: ???                # CSV or Parquet file (required)
robot_name: user_robot
test_fraction: 0.3
seed: 0
