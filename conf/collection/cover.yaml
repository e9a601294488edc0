# Data that cover the tracking task (CoverCollectionConfig, himpc_cli/config/collection.py;
# the method in himpc_cli/collection/cover.py): the paper's tracking paths with commands
# corrected from pilot passes on the backend (measured tip), each path once on the
# posture-optimal postures and twice moved along the self-motions (null space of the
# approximate model's tip Jacobian). Budget: 6000 samples, 40 % coverage (incl. the
# ways from home) / 60 % self-motion, 120 s recorded per backend run plus the unrecorded
# moves, 4 runs (3 pilots + the recorded one), about 1 min wall.
defaults:
  - cover_schema
  - _self_

source: simulation
n_samples: 6000                  # recorded samples in total
sample_period: 0.02              # command and recording period [s]
radii: [0.013, 0.015, 0.017]     # unused by cover (inherited circle fields)
center: [0.0, 0.0, 0.0475]       # unused by cover
z_amplitude: 0.003               # unused by cover
z_periods_per_circle: 5.0        # unused by cover
approach_duration: 3.0           # unused by cover (moves between passes: transition_speed)
test_fraction: 0.3               # point-wise share of the test split [-]
paths: [circle, square, circle10]   # path configs covered, any that track takes (home-start: also the way from home)
home_share: 0.15                 # home-start paths: share of the coverage pass on the way from home [-]
coverage_share: 0.4              # share of n_samples on the posture-optimal passes [-]
excitation_passes: 2             # self-motion passes per path [-]
excitation_amplitude: 3.0        # peak per null-space component [std of coverage postures]
excitation_periods: [3.0, 4.0]   # periods of the two null-space components per pass [-]
excitation_ramp: 0.1             # sin² ramp in/out, share of a pass [-]
pilot_iterations: 3              # target corrections from measured pilot passes [-]
transition_speed: 0.3            # moves between passes: peak speed / velocity bound [-]
record_bridges: false            # also record the moves across IK branch jumps (beyond n_samples)
