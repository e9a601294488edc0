# The real robot's 20 mm square (paper IV-B-2): z fixed at 52 mm, T = 75 s (T/4 per side,
# quintic law per side), started from the straight home configuration.
defaults:
  - path_schema
  - _self_

shape: square
center: [0.0, 0.0]
size: 0.020
z: 0.052
duration: 75.0
start: home
start_angle: 0.0
direction: 1
