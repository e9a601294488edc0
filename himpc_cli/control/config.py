"""Typed schemas of the controllers (Hydra group ``controller``) and the reference paths
(group ``path``). SI units throughout: m, rad, s, N·m.

Weights follow the paper's circle test (IV-A-2); every weight is the diagonal of a weight
matrix, given as a list of one value per component, or of ONE value meaning that value
times the identity (the motor weights default to one value so they fit any motor count).
The fields are typed ``list[float]`` because OmegaConf structured configs cannot type a
``float | list[float]`` union; ``diag_weight`` still accepts a plain scalar from Python.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from himpc_cli.config.constraints import checked


def diag_weight(value: float | Sequence[float], n: int, name: str) -> np.ndarray:
    """Broadcast a scalar or length-n list weight to an (n,) array; ``ValueError`` if the
    length is wrong or any entry is negative or not finite."""
    arr = np.atleast_1d(np.asarray(value, dtype=float)).reshape(-1)
    if arr.size == 1:
        arr = np.full(n, float(arr[0]))
    if arr.size != n:
        raise ValueError(f"controller weight {name} needs 1 or {n} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise ValueError(f"controller weight {name} must be finite and >= 0, got {arr.tolist()}")
    return arr


@dataclass
class MPCWeights:
    """Diagonal weights of the primary (eq. 5a) and secondary (eq. 6a) costs.

    The defaults are the paper's circle weights (IV-A-2), read as the paper's tables read
    positions: in millimetres (``length_unit``). ``control/units.py`` converts them to SI.
    """

    length_unit: str = checked("mm", choices=("mm", "m"))
    """Length unit the position and variance weights are read in: ``mm`` (the paper's
    reading, default) or ``m`` (SI)."""
    position: list[float] = checked(factory=lambda: [1.0e7, 1.0e7, 1.0e7], lengths=(1, 3), ge=0.0)
    """W_P on the tip tracking error [1/length_unit²] (3 entries, or 1 for all): with mm,
    1 mm of error costs 1e7."""
    scaling: float = checked(1.0e1, ge=0.0)
    """W_s on (1 − s)² [-]."""
    torque: list[float] = checked(factory=lambda: [1.0e1], min_length=1, ge=0.0)
    """W_t on the predicted motor torques Γ̃ [1/(N·m)²] (one per motor, or 1 for all)."""
    velocity: list[float] = checked(factory=lambda: [1.0e-1], min_length=1, ge=0.0)
    """W_v on the motor velocities θ̇ [s²/rad²] (one per motor, or 1 for all)."""
    slack: list[float] = checked(factory=lambda: [1.0e8], min_length=1, ge=0.0)
    """W_ρ on the torque-bound slacks ρ [1/(N·m)²] (one per motor, or 1 for all)."""
    slack_linear: list[float] = checked(factory=lambda: [1.0e9], min_length=1, ge=0.0)
    """W_ρ1 of an added linear (exact ℓ1) penalty W_ρ1 ρ on the slacks [1/(N·m)] (one per
    motor, or 1 for all; beyond the paper): read in mm, the paper's quadratic W_ρ makes a
    0.1 N·m excess as cheap as 0.3 mm of tracking error, so the soft bounds would give
    way; with W_ρ1 above the bounds' multipliers the slack stays 0 whenever the bounds can
    be met. 0 restores the paper's cost."""
    variance: list[float] = checked(
        factory=lambda: [1.0e10, 1.0e10, 1.0e10], lengths=(1, 3), ge=0.0
    )
    """W_σP on the kinematic variance σ_P² [1/length_unit⁴] (3 entries, or 1 for all),
    secondary only: with mm, σ_P = 1 mm costs 1e10."""
    position_bound: list[float] = checked(factory=lambda: [0.0], min_length=1, ge=0.0)
    """W_b on the motor positions' approach to their bounds [-] (one per motor, or 1 for
    all; secondary only, beyond the paper): the residual b = max(0, |θ|/θ_M − (1 − β)) / β
    with β = ``bound_band``, 0 inside the band's edge and 1 at the bound, so the
    redundancy trades a posture near a bound (a path circling the shaft drives the roll
    there) for another with the same tip. At 1e16 a motor at its bound costs as much as
    σ_P = 32 mm in one axis (read in mm). 0 (default, the paper's cost) turns it off: a
    weight large enough to move the posture also outweighs the torque-slack penalties
    (``slack``, ``slack_linear``), so the plan may then break a tightened torque bound."""


@dataclass
class SolverConfig:
    """Settings of the Gauss-Newton SQP that solves each MPC (``sqp.py``).

    Each SQP iteration solves one convex QP (Gauss-Newton Hessian JᵀJ of the least-squares
    residual, linearised constraints) and takes a step backtracked on an ℓ1 merit function.
    ``max_iterations = 1`` is a real-time iteration; more iterations stop early once the
    step and the constraint violation are below the tolerances.
    """

    method: str = checked("gn_sqp", choices=("gn_sqp", "sqpmethod", "ipopt"))
    """``gn_sqp`` (this project's Gauss-Newton SQP), or a CasADi ``nlpsol`` plugin on the
    same SX problem: ``sqpmethod`` (exact Hessian, qrqp) or ``ipopt``."""
    qp_solver: str = checked("daqp", choices=("daqp", "casadi_daqp", "qrqp", "osqp", "proxqp"))
    """QP solver of ``gn_sqp``: ``daqp`` (dense dual active set, the ``daqp`` package,
    warm-started with the previous multipliers), or a CasADi conic plugin: ``casadi_daqp``
    (CasADi's daqp build), ``qrqp``, ``osqp`` or ``proxqp``."""
    max_iterations: int = checked(20, ge=1)
    """Most SQP iterations per control step [-] (1 = real-time iteration). The secondary
    spends them over all its starts and re-linearisations of the step; it converges in
    2-7 on the default model's paths, in up to ~18 on a rough model."""
    extra_iterations_infeasible: int = checked(0, ge=0)
    """More SQP iterations [-] a solve may take past ``max_iterations`` while its iterate
    breaks a constraint (beyond ``constraint_tolerance``); it stops at the first feasible
    iterate after ``max_iterations``. Only for solves called without their own iteration
    budget (the primary's); the secondary's starts share one budget."""
    step_tolerance: float = checked(1e-8, gt=0.0)
    """Also converged when the largest QP step of a (scaled) decision variable is below
    this [-] (and the constraints hold)."""
    kkt_tolerance: float = checked(1e-6, gt=0.0)
    """Converged when the scaled KKT residual (the QP model's predicted cost decrease,
    i.e. the Newton decrement, relative to max(1, f)) is below this [-]
    (and the constraints hold). Only a converged solve is applied; any other outcome is a
    logged failure and the controller falls back."""
    constraint_tolerance: float = checked(1e-6, gt=0.0)
    """Largest (scaled) constraint violation of a converged solution [-]: scaled rows are
    motor positions / θ_M, torques / τ_M and tip positions in mm."""
    apply_unconverged: bool = False
    """Also apply a plan that stopped unconverged with its last iterate kept (status
    ``max_iter``, ``line_search_exhausted`` or ``trust_region_collapsed``, counted in the
    run's metrics) and every constraint within ``constraint_tolerance``. Off for
    the secondary (it must converge, else Hi-MPC falls back to the primary's plan); on for
    the primary, whose tip-space part converges fast while the redundant self-motion part
    creeps (Gauss-Newton's linear rate along the curved self-motion valley)."""
    damping: float = checked(1e-6, ge=0.0, le=1.0)
    """Least eigenvalue of the QP Hessian relative to its largest [-] when second-order
    terms are added (the secondary): the Hessian is shifted up to it, and the shift grows
    ×10 after a step the line search had to shorten (down again after full steps)."""
    line_search: bool = True
    """Backtrack the step on the ℓ1 merit function (else full steps)."""
    line_search_steps: int = checked(8, ge=0)
    """Halvings of the step tried after the full and the second-order-corrected step [-];
    if none decreases the merit, the solve ends with ``line_search_exhausted``."""
    globalisation: str = checked("line_search", choices=("line_search", "trust_region"))
    """How a QP step is made safe: ``line_search`` (backtracking along the full QP step,
    ``line_search`` must be true) or ``trust_region`` (the QP step is boxed to
    ‖d‖∞ ≤ Δ and accepted by the ratio of the ℓ1 merit's actual to predicted decrease;
    Δ grows after good steps and shrinks after bad ones): for problems whose QP model holds
    only near the iterate, e.g. a steep variance cost off the data."""
    trust_radius: float = checked(0.05, gt=0.0)
    """Initial trust radius Δ₀ of each solve [-] (scaled decision variables, ∞-norm)."""
    trust_radius_min: float = checked(1e-7, gt=0.0)
    """The solve ends ``trust_region_collapsed`` when Δ falls below this [-]."""
    trust_extrapolation: int = checked(0, ge=0)
    """``trust_region`` only: most doublings of an accepted step inside the region whose
    merit decreased by more than ``EXTRAPOLATION_RATIO`` times the QP model's prediction
    (the model's curvature too large along the step, e.g. the convexified variance
    Hessian along the self-motions): x + 2d, x + 4d, ... within Δ, while the merit keeps
    decreasing [-]; 0 off."""
    cse: bool = False
    """Common-subexpression elimination when building the evaluation Functions: it can
    save evaluation time but is slow to build with the full dynamic BNN inside."""
    print_level: int = checked(0, ge=0, le=12)
    """0 silent; for nlpsol methods, the plugin's own print level."""


@dataclass
class MPCConfig:
    """One MPC problem (primary eq. 5 or secondary eq. 6)."""

    horizon: int = checked(10, ge=1)
    """Prediction steps N [-]."""
    dt: float = checked(0.2, gt=0.0)
    """Sampling time Δt of the integrator model θ_{k+1} = θ_k + θ̇_k Δt, also the control
    period [s]."""
    weights: MPCWeights = field(default_factory=MPCWeights)
    """Cost weights."""
    dynamic_model: str = checked("linearised", choices=("full", "linearised"))
    """``full``: the BNN Γ̃, σ_τ inside the problem; ``linearised``: their first-order
    expansion about the current state (θ_0, θ̇_0) (paper III-A-1), linear constraints."""
    sigma_factor: float = checked(3.0, ge=0.0)
    """Torque bounds are tightened by this many σ_τ (eqs. 5e-5f) [-]."""
    tightening_cap: float | None = checked(0.5, ge=0.0, le=1.0)
    """κ: the tightening cσ_τ is at most κ τ_M [-] (null: uncapped, the paper's; beyond
    the paper). Off the data the Laplace σ_τ of a rough model can exceed the bound
    itself: uncapped, every bound then needs slack, and the slack softens the bound on
    the predicted torque too, so the true torque can leave the bound; the cap keeps a
    share of every bound that no σ_τ takes away."""
    torque_model_margin: float = checked(0.25, ge=0.0)
    """m: the predicted torque enters the bounds as (1 + m) Γ̃ ± cσ_τ [-] (beyond the
    paper, whose m is 0): a margin for the dynamic BNN's own error where it extrapolates,
    e.g. at self-motion speeds far beyond the data's, where the BNN can under-predict
    the true torque while its σ_τ stays small."""
    max_acceleration: float = checked(150.0, ge=0.0)
    """a_M [rad/s²]: the first stage's velocity within θ̇_measured ± a_M Δt (0: off; beyond
    the paper). The dynamic BNN maps (θ, θ̇) to τ without the acceleration, so a velocity
    step far beyond the data's (a start from rest at home) has an inertial torque it
    cannot predict, and the true torque of such a step can be several times the
    predicted one."""
    velocity_envelope: float = checked(3.0, ge=0.0)
    """k: every stage's motor velocities within mean ± k std of the dynamic BNN's training
    velocities (intersected with the velocity bounds; 0: off; beyond the paper). The
    torque bounds are only as good as the dynamic BNN's torques, and a posterior that does
    not grow off the data (mean-field σ_τ) does not stop the plan from leaving them: a
    converged secondary can drive a motor far beyond the data's velocities and its true
    torque beyond the bound."""
    velocity_envelope_floor: float = checked(2.0, ge=0.0)
    """The envelope's least half-width [rad/s] (beyond the paper): mean ± max(k std,
    floor). The training circles hardly move some motors (the yaw and elbow 1), so k std
    alone would hold them within a small fraction of their bound and a path started away
    from the data (the 10 mm circle from home) would take long to bring the posture into
    the data, with a large σ_τ meanwhile; the floor leaves every motor room to move."""
    bound_band: float = checked(0.1, gt=0.0, le=1.0)
    """β: the share of each motor's position range next to its bound in which the
    secondary's ``position_bound`` cost acts [-] (in (0, 1]); below (1 − β) θ_M it is 0."""
    linearisation_passes: int = checked(2, ge=0)
    """``linearised``: stage k is linearised along the shifted previous plan; if the full
    BNN's torques along the solution still break the tightened bounds, re-linearise along
    the solution and solve again, at most this many times per step [-] (0: never)."""
    solver: SolverConfig = field(default_factory=SolverConfig)
    """Numerical solver."""


def primary_defaults() -> MPCConfig:
    """The primary MPC's defaults: ``MPCConfig`` with ``apply_unconverged`` and 2 SQP
    iterations, up to 2 more while the iterate is infeasible (its tip-space part
    converges in 2-3 Gauss-Newton steps; more iterations only creep along the
    self-motions the secondary optimises anyway)."""
    return MPCConfig(
        solver=SolverConfig(max_iterations=2, extra_iterations_infeasible=2, apply_unconverged=True)
    )


def secondary_defaults() -> MPCConfig:
    """The secondary MPC's defaults: ``MPCConfig`` with the trust-region globalisation
    (off the data its variance cost is steep and curved: a full QP step leaves both the
    task equality and the region where the Gauss-Newton model holds) and 25 SQP
    iterations per step, over its starts and re-linearisations (``SecondaryMPC.solve``):
    enough for the slower solves off the data (from home, or with a rough model) while
    bounding the time of a step whose solves do not converge; up to 3 doublings of an
    accepted step that beat the QP model's prediction (``trust_extrapolation``: the
    convexified variance Hessian over-estimates the curvature along the self-motions)."""
    return MPCConfig(
        solver=SolverConfig(max_iterations=25, globalisation="trust_region", trust_extrapolation=3)
    )


@dataclass
class HiMPCConfig:
    """The hierarchical controller: primary MPC (tracking) then secondary (uncertainty)."""

    primary: MPCConfig = field(default_factory=lambda: primary_defaults())
    """Primary (tracking) MPC, eq. 5."""
    secondary: MPCConfig = field(default_factory=lambda: secondary_defaults())
    """Secondary (uncertainty) MPC, eq. 6; its horizon and dt must equal the primary's."""
    use_secondary: bool = True
    """False runs the primary MPC alone (the paper's "MPC 1")."""
    command_margin: float = checked(1e-3, ge=0.0, lt=1.0)
    """Relative margin kept inside the position and velocity bounds by the command filter
    [-] (the backend rejects commands outside them). The simulated motor's position loop
    overshoots a command by a small fraction of the bound, so a command at the bound
    leaves the true position beyond it; the margin must exceed that overshoot."""


@dataclass
class PinvConfig:
    """Pseudo-inverse kinematic controller θ̇ = J⁺ (Ṗ_d + K (P_d − P̃)) (paper IV-B-3)."""

    gain: list[float] = checked(factory=lambda: [2.0, 2.0, 2.0], lengths=(1, 3), ge=0.0)
    """K, diagonal feedback gain on the tip error [1/s] (3 entries, or 1 for all)."""
    dt: float = checked(0.2, gt=0.0)
    """Control period [s]."""
    damping: float = checked(5.0e-5, ge=0.0)
    """Damped least squares λ [m/rad]: θ̇ = Jᵀ(JJᵀ + λ²I)⁻¹ (...) (0 = the plain
    Moore-Penrose pseudo-inverse). 5e-5 m/rad (0.05 mm/rad) is below the smallest singular
    value of J on the paper's circles (≥ 0.39 mm/rad: the step changes by < 2 %) but
    comparable to the one of the straight home posture (≈ 0.07 mm/rad, the second-order
    z direction), where the undamped pseudo-inverse asks for speeds beyond the bounds."""
    clip: bool = True
    """Project every command onto the position and velocity bounds with the MPCs' command
    filter (``filter_command``, margin ``controller.command_margin``), as a classical
    controller saturates its outputs; False sends the raw command (the paper's unbounded
    baseline: the backend's check is then the only safety layer and rejects it)."""


COMPILED_MODES = ("auto", "on", "off")
"""How the MPCs evaluate their per-iteration Functions (``control/compiled.py``):
``auto`` compiled C where a C compiler is found, else interpreted (a one-line note);
``on`` compiled, an error without a compiler; ``off`` interpreted (CasADi's virtual
machine and numpy)."""

FEEDBACK_KINDS = ("none", "tip")
"""``none``: the paper's controllers (model only); ``tip``: the output-disturbance
observer on the measured tip corrects the model's prediction (``feedback.py``)."""


@dataclass
class ObserverConfig:
    """Output-disturbance observer on the measured tip (``controller.feedback: tip``):
    d̂ ← d̂ + L (P_meas − P̃(θ_meas) − d̂) once per tip measurement (``feedback.py``)."""

    gain: float = checked(0.3, gt=0.0, le=1.0)
    """L ∈ (0, 1] [-]: the share of the new residual taken per measurement. The estimate
    error of a constant disturbance decays as (1 − L)^k after k measurements (time constant
    −period / ln(1 − L), ≈ 0.56 s at 0.2 s), while measurement noise of std σ leaves a
    std of σ √(L / (2 − L)) on d̂ (0.42 σ at L = 0.3)."""
    period: float = checked(0.2, gt=0.0)
    """Time between two tip measurements [s], a positive multiple of the control period
    (0.2 s = one measurement per control step)."""
    sigma_gate: float = checked(0.004, ge=0.0)
    """g [m]: where ‖σ_P(θ_meas)‖ exceeds g, the measurement's gain is L (g / ‖σ_P‖)²
    (``feedback.py``); 0: L everywhere. Ungated, the loop can drive the posture to a
    bound where the model is far off (a path started from home); a gate too small
    slows the correction on paths whose σ_P stays above it, one too large lets the loop
    diverge again; near the data (small σ_P) the gate has no effect."""
    latency: float = checked(0.0, ge=0.0)
    """λ [s]: age of a tip frame at the control step that receives it (the tracker's
    latency, e.g. the time from its frame's sample to the step). The residual pairs the
    frame with the model's tip at the step's time minus λ, linearly interpolated between
    the model tips P̃(θ_meas) of the past control steps (``feedback.py``); 0: the tip at
    the step's own θ (the frame taken with the encoders, as on the simulation and the
    emulated tracker)."""


@dataclass
class PathConfig:
    """A reference tip path (group ``path``; paper IV-A-2 for ``circle`` and ``square``).

    Which fields a shape uses (the others are ignored and stay out of the run id,
    ``path_identity`` in ``control/shapes.py``): ``circle``, ``square``, ``lemniscate``:
    ``center``, ``size``, ``z``, ``start_angle``, ``direction``; ``helix``: those and
    ``turns``, ``rise``; ``polygon``:
    ``vertices``, ``side_timing``, ``z``; ``waypoints``: ``file``, ``interpolation``,
    ``length_to_m``; all: ``duration`` and ``start``."""

    shape: str = checked(
        "circle", choices=("circle", "square", "polygon", "lemniscate", "helix", "waypoints")
    )
    """``circle`` (quintic time law on the angle), ``square`` (quintic time law on each
    side, starting at the first corner), ``polygon`` (``vertices``, quintic law per side),
    ``lemniscate`` (figure-eight of Gerono, quintic law on the phase) or ``waypoints``
    (a CSV ``file`` of times and positions, interpolated)."""
    center: list[float] = checked(factory=lambda: [0.0, 0.0], lengths=(2,))
    """Centre of the shape in x-y [m] (circle, square, lemniscate)."""
    size: float = checked(0.015, gt=0.0)
    """Radius of the circle, side of the square, or half-length a of the lemniscate along
    x (it spans ±a in x and ±a/2 in y) [m]."""
    z: float = 0.045
    """Height of the path plane [m]."""
    duration: float = checked(60.0, gt=0.0)
    """Desired execution time T [s]."""
    start: str = checked("on_path", choices=("on_path", "home"))
    """``on_path``: the robot starts at the first reference point (approximate-model IK);
    ``home``: it starts at the straight home configuration θ = 0."""
    start_angle: float = 0.0
    """Circle: angle of the first point about the centre [rad], from +x towards +y;
    lemniscate: the phase φ₀ of the first point (0: the crossing at the centre, π/2: the
    tip of the +x lobe) [rad]."""
    direction: int = checked(1, choices=(1, -1))
    """+1 counter-clockwise about +z, −1 clockwise (circle, square; lemniscate: the sense
    of the phase)."""
    vertices: list[Any] = field(default_factory=list)
    """Polygon: the corners in visiting order, each ``[x, y]`` (at height ``z``) or
    ``[x, y, z]`` [m]; the path runs through them and back to the first (at least 3).
    Typed ``list[Any]`` as OmegaConf would not take an integer (``0``) in a nested float
    list; ``control/shapes.py`` checks every entry."""
    side_timing: str = checked("length", choices=("length", "equal"))
    """Polygon: the time each side takes, ``length`` (T times its share of the perimeter,
    an even average speed) or ``equal`` (T / number of sides)."""
    file: str | None = None
    """Waypoints: the CSV file (a relative path is relative to the working directory).
    A header and the columns ``t`` [s], ``x``, ``y``, ``z`` (file units, see
    ``length_to_m``); times strictly increasing, mapped linearly onto [0, ``duration``]."""
    interpolation: str = checked("cubic", choices=("cubic", "pchip", "linear"))
    """Waypoints: ``cubic`` (cubic spline with zero velocity at both ends, C² inside),
    ``pchip`` (monotone piecewise cubic Hermite: no overshoot between waypoints, C¹) or
    ``linear`` (straight segments, a velocity jump at every waypoint)."""
    length_to_m: float = checked(1.0, gt=0.0)
    """Waypoints: factor from the file's position unit to m (0.001 for mm) [m/unit]."""
    turns: float = checked(1.0, gt=0.0)
    """Helix: turns about the centre [-] (> 0)."""
    rise: float = 0.0
    """Helix: climb from ``z`` over the whole path [m] (negative: down)."""


PATH_PRESETS: dict[str, PathConfig] = {
    "circle": PathConfig("circle", [0.0, 0.0], 0.015, 0.045, 60.0, "on_path"),
    "square": PathConfig("square", [0.0, 0.0], 0.020, 0.050, 75.0, "home"),
    "circle10": PathConfig("circle", [0.0, 0.0], 0.010, 0.045, 60.0, "home"),
}
"""The paper's paths: 15 mm circle (T = 60 s), 20 mm square from home (T = 75 s), and the
10 mm circle from home of Fig. 4 (T not given in the paper; 60 s here)."""
