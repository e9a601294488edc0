# The "why" of each default beyond the paper (docs/explanation.md, "Defaults beyond the
# paper, and why"): the paper's study (experiment=paper: its dataset, model, paths) with
# MPC 1 and Hi-MPC run once per variant, each variant switching ONE such default back to
# the paper's choice, plus `paper` with all of them off at once and `baseline` with all
# on (the pseudo-inverse in the baseline only: these keys do not reach it but the home
# start). Every variant reuses the baseline's dataset and model; its track overrides come
# after the path's. Results: <paths.root>/results/ablation/ (one folder per variant, the
# tables across them beside). One variant alone: experiment.only_variants=[paper].
# The tool geometry is not a variant: it changes the robot, hence the collection and the
# model (docs/ablation.md says why).
defaults:
  - paper
  - _self_

name: ablation
controllers: [primary, himpc]
variant_controllers:
  baseline: [primary, himpc, pinv]
variants:
  baseline: []
  # the paper's mean-field posterior for both BNNs (σ_P and σ_τ)
  meanfield: [posterior=meanfield]
  # the mean-field σ_τ alone (Laplace σ_P kept)
  meanfield_torque: [dynamic_posterior=meanfield]
  # torque tightening uncapped: min(3σ_τ, κ τ_M) -> 3σ_τ
  no_tightening_cap: [controller.primary.tightening_cap=null,
                      controller.secondary.tightening_cap=null]
  # the predicted torque unscaled: (1 + m) Γ̃ -> Γ̃
  no_torque_margin: [controller.primary.torque_model_margin=0.0,
                     controller.secondary.torque_model_margin=0.0]
  # no first-stage acceleration bound
  no_acceleration_bound: [controller.primary.max_acceleration=0.0,
                          controller.secondary.max_acceleration=0.0]
  # no velocity envelope of the dynamic data
  no_velocity_envelope: [controller.primary.velocity_envelope=0.0,
                         controller.secondary.velocity_envelope=0.0]
  # the paper's quadratic slack cost alone (no exact ℓ1 penalty)
  no_slack_linear: ["controller.primary.weights.slack_linear=[0.0]",
                    "controller.secondary.weights.slack_linear=[0.0]"]
  # commands up to the bounds themselves
  no_command_margin: [controller.command_margin=0.0]
  # home-start paths from θ = 0 (not rolled towards the data's bend)
  home_roll_zero: [run.home_roll=zero]
  # home-start paths moved out of the straight posture by the controllers
  no_home_positioning: [run.home_branch=none]
  # the secondary's trust region without step extrapolation
  no_step_extrapolation: [controller.secondary.solver.trust_extrapolation=0]
  # the paper's method: every default above off at once
  paper: [posterior=meanfield,
          controller.primary.tightening_cap=null, controller.secondary.tightening_cap=null,
          controller.primary.torque_model_margin=0.0, controller.secondary.torque_model_margin=0.0,
          controller.primary.max_acceleration=0.0, controller.secondary.max_acceleration=0.0,
          controller.primary.velocity_envelope=0.0, controller.secondary.velocity_envelope=0.0,
          "controller.primary.weights.slack_linear=[0.0]",
          "controller.secondary.weights.slack_linear=[0.0]",
          controller.command_margin=0.0, run.home_roll=zero, run.home_branch=none,
          controller.secondary.solver.trust_extrapolation=0]
only_variants: null
