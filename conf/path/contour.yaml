# An irregular closed contour through 24 waypoints (conf/path/contour.csv, mm): radius
# 11 mm + 2.5 sin 2φ + 1.5 cos 3φ about the axis, z = 45 ± 0.8 mm, back to the first point;
# cubic spline, T = 60 s. Not a paper path: one of the task suite's (experiment=tasks).
defaults:
  - path_schema
  - _self_

shape: waypoints
file: ${himpc_conf_dir:}/path/contour.csv  # CSV: t [s], x, y, z [mm]
interpolation: cubic   # cubic spline, zero velocity at both ends
length_to_m: 0.001     # the file is in mm
duration: 60.0         # T [s]; the file's times are scaled onto [0, T]
start: on_path         # on_path (approach first) or home (start from θ = 0)
