# A closed polygon through your corners with a quintic law per side (the tip stops at
# every corner). Example: a regular pentagon of 15 mm circumradius at z = 45 mm, T = 75 s.
# Set your own: himpc track path=polygon 'path.vertices=[[0.015,0],[0,0.01],[-0.01,0]]'
defaults:
  - path_schema
  - _self_

shape: polygon
vertices:              # corners in visiting order, [x, y] at z or [x, y, z] [m]
  - [0.015, 0.0]
  - [0.004635255, 0.014265848]
  - [-0.012135255, 0.008816779]
  - [-0.012135255, -0.008816779]
  - [0.004635255, -0.014265848]
side_timing: length    # time per side by its length, or equal (T / number of sides)
z: 0.045               # height of the corners given as [x, y] [m]
duration: 75.0         # T [s]
start: on_path         # on_path (approach first) or home (start from θ = 0)
