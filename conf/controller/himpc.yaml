# Hi-MPC: primary MPC (eq. 5, tracking) then secondary MPC (eq. 6, kinematic uncertainty).
# Paper IV-A-2 circle weights; weights are diagonals: one value per component, or one
# value for all (motor weights: one value for every motor).
defaults:
  - controller_schema
  - _self_

kind: himpc
primary:
  horizon: 10                  # N [-]
  dt: 0.2                      # Δt, also the control period [s]
  weights:
    length_unit: mm                   # position/variance weights read per mm (the paper's)
    position: [1.0e7, 1.0e7, 1.0e7]   # W_P [1/mm²]
    scaling: 10.0                     # W_s [-]
    torque: [10.0]                    # W_t [1/(N·m)²]
    velocity: [0.1]                   # W_v [s²/rad²]
    slack: [1.0e8]                    # W_ρ [1/(N·m)²]
    slack_linear: [1.0e9]             # W_ρ1 [1/(N·m)], exact ℓ1 slack penalty (not in the paper)
    variance: [1.0e10, 1.0e10, 1.0e10]  # W_σP [1/mm⁴] (secondary only)
  dynamic_model: linearised    # linearised (about the current state) or full BNN
  sigma_factor: 3.0            # torque bounds tightened by 3 σ_τ
  tightening_cap: 0.5          # ... by at most 0.5 τ_M (null: uncapped, the paper's)
  torque_model_margin: 0.25    # ... and Γ̃ scaled by 1.25 there (BNN error off its data)
  max_acceleration: 150.0      # a_M [rad/s²]: first-stage θ̇ within θ̇_measured ± a_M Δt (0: off)
  velocity_envelope: 3.0       # k: velocities within the dynamic data's mean ± k std (0: off)
  velocity_envelope_floor: 2.0 # ... ± at least this [rad/s] (motors the data hardly move)
  linearisation_passes: 2      # re-linearise along the plan if the full BNN breaks a bound
  solver:
    method: gn_sqp
    qp_solver: daqp
    max_iterations: 2
    extra_iterations_infeasible: 2  # ... and up to 2 more while its iterate breaks a bound
    step_tolerance: 1.0e-8
    kkt_tolerance: 1.0e-6
    constraint_tolerance: 1.0e-6
    apply_unconverged: true       # use a feasible plan at the iteration limit (counted)
    damping: 1.0e-6
    line_search: true
    line_search_steps: 8
    globalisation: line_search    # backtracking on the ℓ1 merit
    trust_radius: 0.05
    trust_radius_min: 1.0e-7
    cse: false
    print_level: 0
secondary:
  horizon: 10
  dt: 0.2
  weights:
    length_unit: mm
    position: [1.0e7, 1.0e7, 1.0e7]
    scaling: 10.0
    torque: [10.0]
    velocity: [0.1]
    slack: [1.0e8]
    slack_linear: [1.0e9]
    variance: [1.0e10, 1.0e10, 1.0e10]
    position_bound: [0.0]             # W_b [-]: motors off their position bounds (not in the paper; 0: off)
  dynamic_model: linearised
  sigma_factor: 3.0
  tightening_cap: 0.5
  torque_model_margin: 0.25
  max_acceleration: 150.0
  velocity_envelope: 3.0
  velocity_envelope_floor: 2.0
  bound_band: 0.1              # β: W_b acts on the outer 10 % of each motor's position range [-]
  linearisation_passes: 2
  solver:
    method: gn_sqp
    qp_solver: daqp
    max_iterations: 25            # per step, over both starts (shifted plan, then the
                                  # primary's) and re-linearisations: ~100 ms at most
    extra_iterations_infeasible: 0  # (the starts share one budget)
    step_tolerance: 1.0e-8
    kkt_tolerance: 1.0e-6
    constraint_tolerance: 1.0e-6
    apply_unconverged: false      # the secondary must converge, else fall back
    damping: 1.0e-6
    line_search: true
    line_search_steps: 8
    globalisation: trust_region   # boxed QP step, ratio test, restored onto the task
    trust_radius: 0.05            # Δ₀ [-] (scaled velocities, ∞-norm)
    trust_radius_min: 1.0e-7
    trust_extrapolation: 3        # double a full step up to 3 times while the merit
                                  # decreases faster than the QP model says (sqp.py)
    cse: false
    print_level: 0
command_margin: 1.0e-3         # relative margin inside the position/velocity bounds [-]:
                               # the servo overshoots a command by up to 2.5e-4 of the bound
pinv:                          # unused by this kind
  gain: [2.0, 2.0, 2.0]
  dt: 0.2
  damping: 5.0e-5
  clip: true
feedback: none                 # none (the paper) or tip: observer on the measured tip
observer:                      # used with feedback: tip only
  gain: 0.3                    # L [-]: d̂ += L (P_meas − P̃(θ_meas) − d̂) per measurement
  period: 0.2                  # time between tip measurements [s] (multiple of Δt)
  sigma_gate: 0.004            # g [m]: gain L (g/‖σ_P‖)² where ‖σ_P(θ_meas)‖ > g (0: off)
