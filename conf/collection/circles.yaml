# Training trajectories of paper IV-A-1 (CollectionConfig, himpc_cli/config/collection.py):
# three circles in x-y, one after the other, with z oscillating sinusoidally.
defaults:
  - collection_schema
  - _self_

source: simulation
n_samples: 11500                 # samples in total, split evenly over the circles
sample_period: 0.02              # command and recording period [s]
radii: [0.013, 0.015, 0.017]     # circle radii [m]
# Circle centre in the base frame [m]. The paper gives no height for its training circles;
# they are commanded through the approximate model midway between its two task heights
# (circle z = 45 mm, square z = 50 mm). Measured (himpc reproduce, Hi-MPC mean |e| x/y/z
# in mm): centre z = 45 mm: square 3.08/2.17/1.76, 10 mm circle 1.30/0.23/0.11;
# 47.5 mm: 1.85/2.21/1.86 and 0.89/0.21/0.10; 49.5 mm: 0.84/1.21/1.74 and 1.72/1.92/1.29
# (the 15 mm circle ≤ 0.05 mm in all three). The true tips lie ~2 mm lower (the
# approximate tool is 3.3 mm longer): z 42.0-48.1 mm, radius 11.3-15.6 mm at 47.5.
center: [0.0, 0.0, 0.0475]
z_amplitude: 0.003               # z oscillation amplitude [m]
z_periods_per_circle: 5.0        # z periods per circle [-]
approach_duration: 3.0           # unrecorded moves home->first point and between circles [s]
test_fraction: 0.3               # point-wise share of the test split [-]
