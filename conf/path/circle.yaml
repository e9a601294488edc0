# 15 mm circle in x-y at z = 45 mm, T = 60 s, quintic time law; the robot is first
# brought from home to the first point (approach, not in the metrics). Paper IV-A-2.
defaults:
  - path_schema
  - _self_

shape: circle          # circle or square
center: [0.0, 0.0]     # x, y [m]
size: 0.015            # radius (circle) or side (square) [m]
z: 0.045               # height of the path plane [m]
duration: 60.0         # T [s]
start: on_path         # on_path (approach first) or home (start from θ = 0)
start_angle: 0.0       # circle: angle of the first point from +x [rad]
direction: 1           # +1 counter-clockwise about +z, -1 clockwise
# keys of the other shapes (conf/path/polygon.yaml, lemniscate.yaml, waypoints.yaml);
# unused by a circle and not part of its run id
vertices: []           # polygon: corners [[x, y], ...] or [[x, y, z], ...] [m]
side_timing: length    # polygon: time per side by its length, or equal
file: null             # waypoints: CSV with columns t [s], x, y, z [file units]
interpolation: cubic   # waypoints: cubic (zero end velocity), pchip or linear
length_to_m: 1.0       # waypoints: file length unit to m [m/unit]
