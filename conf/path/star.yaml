# A five-pointed star: 10 vertices alternating between 14 mm and 6 mm from the axis, at
# z = 45 mm, T = 60 s, quintic law per side (the tip stops at every vertex). Not a paper
# path: one of the task suite's (experiment=tasks).
defaults:
  - path_schema
  - _self_

shape: polygon
vertices:              # corners in visiting order, [x, y] at z [m]
  - [0.0, 0.014]
  - [-0.003526712, 0.004854102]
  - [-0.013314791, 0.004326238]
  - [-0.005706339, -0.001854102]
  - [-0.008228994, -0.011326238]
  - [0.0, -0.006]
  - [0.008228994, -0.011326238]
  - [0.005706339, -0.001854102]
  - [0.013314791, 0.004326238]
  - [0.003526712, 0.004854102]
side_timing: length    # time per side by its length
z: 0.045               # height of the corners [m]
duration: 60.0         # T [s]
start: on_path         # on_path (approach first) or home (start from θ = 0)
