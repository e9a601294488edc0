# A path through the waypoints of a CSV file (header t,x,y,z), interpolated; the example
# file is in mm (length_to_m = 0.001). Times are mapped linearly onto [0, duration].
# Your own: himpc track path=waypoints path.file=/abs/or/relative/my_path.csv
defaults:
  - path_schema
  - _self_

shape: waypoints
file: ${himpc_conf_dir:}/path/waypoints_example.csv  # CSV: t [s], x, y, z [file units]
interpolation: cubic   # cubic (spline, zero velocity at both ends), pchip or linear
length_to_m: 0.001     # file length unit to m [m/unit]: the example is in mm
duration: 60.0         # T [s]; the file's times are scaled onto [0, T]
start: on_path         # on_path (approach first) or home (start from θ = 0)
