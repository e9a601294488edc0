# Primary config of `himpc import-data` (schema: ImportStageConfig in
# himpc_cli/config/schema.py; columns, units, noise: himpc_cli/config/import_data.py).
# Example (tendon displacements and tip in mm, the rose pattern held out as the test split):
#   himpc import-data file=continuum_train.csv robot_name=my_continuum
#       'columns.motors=[servo_1_mm,servo_2_mm,servo_3_mm]'
#       'columns.tip=[tip_x_mm,tip_y_mm,tip_z_mm]' columns.time=time_s columns.pattern=pattern
#       units.motor=length units.length_to_m=0.001 split=by_trajectory 'test_patterns=[radial]'
# The tip noise is given (noise.tip_position_std_xyz=[...] in m), else estimated from repeated
# postures (noise.repeat_tolerance), else learned by train-bnn; the dataset records which.
# Column lists take names or regular expressions (full match), e.g. 'columns.motors=[servo_.*]'.
defaults:
  - import_data_schema
  - paths: default
  - _himpc_hydra
  - _self_

file: ???                # CSV or Parquet file (required)
robot_name: user_robot
split: random            # none | random | by_trajectory | by_column
test_fraction: 0.3       # random (and by_trajectory without test_patterns) [-]
test_patterns: []        # by_trajectory: values of columns.pattern forming the test split
seed: 0
