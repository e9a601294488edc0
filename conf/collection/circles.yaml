# Training trajectories of paper IV-A-1 (CollectionConfig, himpc_cli/config/collection.py):
# three circles in x-y, one after the other, with z oscillating sinusoidally.
defaults:
  - collection_schema
  - _self_

source: simulation
n_samples: 11500                 # samples in total, split evenly over the circles
sample_period: 0.02              # command and recording period [s]
radii: [0.013, 0.015, 0.017]     # circle radii [m]
center: [0.0, 0.0, 0.045]        # circle centre in the base frame [m]
z_amplitude: 0.003               # z oscillation amplitude [m]
z_periods_per_circle: 5.0        # z periods per circle [-]
approach_duration: 3.0           # unrecorded moves home->first point and between circles [s]
test_fraction: 0.3               # point-wise share of the test split [-]
