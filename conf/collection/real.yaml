# Training data of the real robot (paper IV-B-1; CirclesXYCollectionConfig,
# himpc_cli/config/collection.py): the same circles as in simulation, commands from the
# approximate model with z not controlled, 2700 samples at the EM tracker's 5 Hz.
defaults:
  - circles_xy_schema
  - _self_

source: simulation
n_samples: 2700                  # samples in total, split evenly over the circles
sample_period: 0.2               # command and recording period [s]: the tracker's rate
radii: [0.013, 0.015, 0.017]     # circle radii [m]
center: [0.0, 0.0, 0.0475]       # circle centre [m] (z not imposed: controlled_axes)
z_amplitude: 0.003               # z oscillation of the targets [m] (not imposed)
z_periods_per_circle: 5.0        # [-]
approach_duration: 3.0           # unrecorded moves home->first point and between circles [s]
test_fraction: 0.3               # point-wise share of the test split [-]
controlled_axes: [0, 1]          # the IK imposes x and y; z is free
