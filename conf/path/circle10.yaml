# 10 mm circle at z = 45 mm started from the straight home configuration (paper Fig. 4);
# T is not given in the paper: 60 s here.
defaults:
  - path_schema
  - _self_

shape: circle
center: [0.0, 0.0]
size: 0.010
z: 0.045
duration: 60.0
start: home
start_angle: 0.0
direction: 1
