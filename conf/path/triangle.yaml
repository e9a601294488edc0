# Equilateral triangle inscribed in the paper's 15 mm circle at z = 45 mm, T = 60 s (T/3
# per side: equal sides), quintic law per side; the first corner is the circle's first
# point, so the robot approaches it from home as for the circle. Not a paper path: its
# runs go into compare's "Other paths" table.
defaults:
  - path_schema
  - _self_

shape: polygon
vertices:              # corners in visiting order, [x, y] at z [m]
  - [0.015, 0.0]
  - [-0.0075, 0.012990381]
  - [-0.0075, -0.012990381]
side_timing: length    # time per side by its length (equal here) or equal
z: 0.045               # height of the corners given as [x, y] [m]
duration: 60.0         # T [s]
start: on_path         # on_path (approach first) or home (start from θ = 0)
