# Uncertainty-guided data rounds (GuideConfig, himpc_cli/config/guide.py).
defaults:
  - guide_schema
  - _self_

rounds: 2                    # K data rounds after the starting model (round 0)
samples_per_round: 600       # recorded excitation samples per round
centres: 6                   # high-σ_P postures excited per round
share: 0.25                  # centres picked among this share of the run's highest-‖σ_P‖ steps
amplitude: 0.3               # peak self-motion / perturbation, in data posture stds per motor [-]
periods: [1.0, 2.0, 3.0]     # sine periods per centre: self-motions, then the perturbation [-]
sample_period: 0.1           # command and recording period of the excitation [s]
transition_speed: 0.05       # moves between centres: peak speed / velocity bound [-] (slow: in the
                             # dynamic data, so the torque check holds)
test_fraction: 0.3           # share of the new samples in the test split [-]
dry_run: false               # plan round 1 and list its postures; nothing moves or is stored
run: null                    # dry run: a stored run of the model to plan from (null: round 0's)
