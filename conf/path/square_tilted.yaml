# A 16 mm square rotated by 30° about the shaft axis at z = 47 mm (the paper's square is
# 20 mm, axis-aligned, at z = 50 mm), T = 60 s, quintic law per side. Not a paper path:
# one of the task suite's (experiment=tasks); a polygon, so it stays out of Table II.
defaults:
  - path_schema
  - _self_

shape: polygon
vertices:              # corners in visiting order, [x, y] at z [m]
  - [0.002928203, 0.010928203]
  - [-0.010928203, 0.002928203]
  - [-0.002928203, -0.010928203]
  - [0.010928203, -0.002928203]
side_timing: length    # time per side by its length (equal here)
z: 0.047               # height of the corners [m]
duration: 60.0         # T [s]
start: on_path         # on_path (approach first) or home (start from θ = 0)
