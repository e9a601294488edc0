# Figure-eight (lemniscate of Gerono) at z = 45 mm: x = c_x + a sin φ,
# y = c_y + a sin φ cos φ with a = 12 mm (±12 mm in x, ±6 mm in y) about c = (0, 12) mm,
# φ = φ0 + 2π q(t/T) with the quintic law q; φ0 = 0 starts at the crossing (0, 12) mm.
# T = 60 s. About the origin it would cross the tool axis, which the approximate model
# cannot reach at z = 45 mm within the motor bounds (pitch beyond ±74 rad): the workspace
# check stops such a run before it starts. Not a paper path: its runs go into compare's
# "Other paths" table.
defaults:
  - path_schema
  - _self_

shape: lemniscate
center: [0.0, 0.012]   # x, y of the crossing [m]
size: 0.012            # half-length a along x [m]
z: 0.045               # height of the path plane [m]
duration: 60.0         # T [s]
start: on_path         # on_path (approach first) or home (start from θ = 0)
start_angle: 0.0       # phase φ0 of the first point [rad] (0: the crossing)
direction: 1           # +1: phase increasing, -1: the other way round
