# A helix of 4 turns about the shaft axis: radius 12 mm, climbing from z = 44 to 48 mm,
# T = 240 s (the 15 mm circle's pace), quintic law on the phase. Four turns need about
# 4 × 188.5 rad of roll if the tool follows them by rolling (bound ±280 rad): the run's
# pre-check warns where a motor nears its bound (run.motor_limit_share). Not a paper path.
defaults:
  - path_schema
  - _self_

shape: helix
center: [0.0, 0.0]     # x, y [m]
size: 0.012            # radius [m]
z: 0.044               # height of the first point [m]
rise: 0.004            # climb over the whole path [m]
turns: 4.0             # turns about the centre [-]
duration: 240.0        # T [s]
start: on_path         # on_path (approach first) or home (start from θ = 0)
start_angle: 0.0       # angle of the first point from +x [rad]
direction: 1           # +1 counter-clockwise about +z, -1 clockwise
