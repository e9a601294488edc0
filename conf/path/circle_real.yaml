# The real robot's 15 mm circle (paper IV-B-2): z fixed at 52 mm, T = 60 s, quintic time
# law, started on the path after the approach from home.
defaults:
  - path_schema
  - _self_

shape: circle          # circle or square
center: [0.0, 0.0]     # x, y [m]
size: 0.015            # radius [m]
z: 0.052               # height of the path plane [m] (IV-B-2)
duration: 60.0         # T [s]
start: on_path         # on_path (approach first) or home (start from θ = 0)
start_angle: 0.0       # angle of the first point from +x [rad]
direction: 1           # +1 counter-clockwise about +z, -1 clockwise
