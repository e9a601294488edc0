"""Typed schema of the ``bnn`` config group: which dataset columns each network group
learns, its architecture and its training settings (paper II-C, IV-A-1)."""

from __future__ import annotations

from dataclasses import dataclass, field

from himpc_cli.config.constraints import checked


@dataclass
class NetworkGroupConfig:
    """One group of independent scalar-output BNNs sharing an input vector."""

    inputs: list[str] = field(default_factory=lambda: [r"theta_\d+"])
    """Regular expressions (full match) selecting the input columns, in this order; the
    input dimension comes from the data."""
    targets: list[str] = field(default_factory=lambda: [r"p_[xyz]"])
    """Regular expressions selecting the measured output columns; one network each."""
    baseline: list[str] = field(default_factory=list)
    """Columns of an approximate model subtracted from the targets (the networks learn the
    residual, e.g. P_err = P − P_app). If the data has none, the targets are learnt
    directly (a user's robot without an approximate model)."""
    hidden: list[int] = checked(factory=lambda: [20], ge=1)
    """Hidden layer widths of each network [-]."""
    hidden_candidates: list[list[int]] = checked(factory=list, ge=1)
    """Architectures to choose from (e.g. ``[[20],[64],[64,64]]``): each is trained with
    the same seed and validation part, the one with the best ``train.select_by`` score is
    kept (``hidden`` is then ignored); the scores are in the model manifest. Empty: train
    ``hidden`` only."""
    noise_key: str = "tip_position_std"
    """Key of the dataset manifest's ``noise`` table whose square is β⁻¹ (the paper sets
    the likelihood variance to the injected noise variance)."""
    noise_std: float | None = checked(None, gt=0.0)
    """Override of the likelihood noise std in target units (m or N·m); None: from the
    dataset manifest."""
    learn_noise: bool = False
    """Learn β⁻¹ per network (per axis) instead of fixing it: trained with the weights
    (initialised from the value above, or 1 % of the output variance), then set to its
    maximum-likelihood value at the early-stopped weights on the validation part."""
    prior_precision: float = checked(1.0, gt=0.0)
    """α of the Gaussian prior N(0, α⁻¹ I) on the normalised weights [-]."""
    rho_init: float = -6.0
    """Initial ρ of every posterior std σ = softplus(ρ) [-]."""
    required: bool = True
    """Fail if the data has no target columns; otherwise the group is skipped."""


VAL_SPLITS = ("random", "by_trajectory")
"""Values of ``train.val_split``."""
SELECTION_SCORES = ("val_nll", "evidence")
"""Values of ``train.select_by``."""


@dataclass
class TrainSettings:
    """Optimisation settings shared by the groups (see ``himpc_cli.bnn.spec.TrainConfig``)."""

    max_epochs: int = checked(300, ge=1)
    """Upper bound on training epochs [-]."""
    batch_size: int = checked(512, ge=1)
    """Minibatch size [samples]."""
    lr: float = checked(2e-2, gt=0.0)
    """Initial Adam learning rate [-]."""
    lr_final: float = checked(3e-4, gt=0.0)
    """Learning rate reached by exponential decay at epoch ``lr_decay_epochs`` and kept
    after it [-]."""
    lr_decay_epochs: int | None = checked(300, ge=1)
    """Epochs of the exponential decay from ``lr`` to ``lr_final``, independent of
    ``max_epochs`` (raising the cap trains longer at ``lr_final``); null: ``max_epochs``
    (the decay then stretches with the cap) [-]."""
    val_fraction: float = checked(0.15, gt=0.0, lt=1.0)
    """Part of the training split held out for early stopping [-]."""
    val_split: str = checked("random", choices=VAL_SPLITS)
    """How that part is drawn: ``random`` rows, or ``by_trajectory``: whole trajectories
    (motion patterns, the dataset's ``trajectory`` column) until ``val_fraction`` of the
    rows, so that early stopping, ``hidden_candidates`` and a learnt noise are judged on a
    motion the networks did not train on."""
    patience: int = checked(40, ge=1)
    """Epochs without validation improvement before a network stops [-]."""
    min_delta: float = checked(1e-3, ge=0.0)
    """Relative validation improvement that counts as progress [-]."""
    refit: bool = False
    """With ``val_split=by_trajectory``: after choosing the architecture, the stopping
    point and (``learn_noise``) β⁻¹ on the held-out patterns, retrain the chosen
    architecture on every training row (early stopping on random rows) with that β⁻¹
    fixed, so no pattern is lost to the weights [-]."""
    select_by: str = checked("val_nll", choices=SELECTION_SCORES)
    """Score of ``hidden_candidates``: ``val_nll`` (mean Gaussian NLL of the default
    posterior's predictive on the validation part, lower is better) or ``evidence`` (log
    evidence of the Laplace posterior on the training part, higher is better)."""


POSTERIORS = ("meanfield", "laplace")
"""Posteriors a model artifact holds: ``meanfield`` (the paper's Flipout VI, diagonal A⁻¹)
and ``laplace`` (linearised Laplace / GGN at the VI mean, full A, evidence-optimal α)."""


@dataclass
class LaplaceSettings:
    """Linearised Laplace / GGN posterior fitted after VI training (``bnn/laplace.py``).

    A = β JᵀJ + α I at the trained mean w* in normalised units (β = 1/β⁻¹ of the network in
    normalised output units, J = ∂y/∂w per training row); α maximises the evidence by
    MacKay's fixed point α ← γ/‖w*‖², γ = Σ λᵢ/(λᵢ+α) over the eigenvalues λᵢ of βJᵀJ."""

    enabled: bool = True
    """Fit it. Its cost grows with the cube of the parameters per network (seconds for
    1×20, minutes for 2×64): ``false`` stores the mean-field posterior only (and
    ``posterior`` must then be ``meanfield``)."""
    prior_precision_init: float = checked(1.0, gt=0.0)
    """α the fixed point starts from [-] (normalised weights)."""
    max_iterations: int = checked(500, ge=1)
    """Fixed-point iterations before the fit fails as not converged [-]."""
    tolerance: float = checked(1e-8, gt=0.0)
    """Convergence: relative change of α between two iterations [-]."""
    eig_rtol: float = checked(1e-10, ge=0.0, lt=1.0)
    """GGN eigenvalues within ±eig_rtol·max λ of zero are round-off and set to 0 (they keep
    the prior variance 1/α); a more negative one fails the fit as not positive
    semi-definite [-]."""
    rank: int | None = checked(None, ge=0)
    """Rank r of the truncated CasADi form used by the MPC, A⁻¹ ≈ α⁻¹I − U_r D_r U_rᵀ over
    the r leading GGN directions (never below the exact variance); r ≥ P is the exact
    form. null: per network the smallest r whose relative error of the epistemic variance
    is at most ``rank_tolerance`` at the check points (training inputs and inputs offset
    by 1 and 3 data stds) [-]."""
    rank_tolerance: float = checked(0.02, gt=0.0)
    """Largest relative error of the epistemic variance the automatic rank accepts [-]."""


@dataclass
class BNNConfig:
    """The kinematic error model and the dynamic model of the robot."""

    kinematic: NetworkGroupConfig = field(
        default_factory=lambda: NetworkGroupConfig(
            inputs=[r"theta_\d+"],
            targets=[r"p_[xyz]"],
            baseline=[r"p_app_[xyz]"],
            hidden=[20],
            noise_key="tip_position_std",
        )
    )
    """θ → P_err: one 1×20 network per Cartesian axis (paper IV-A-1)."""
    dynamic: NetworkGroupConfig = field(
        default_factory=lambda: NetworkGroupConfig(
            inputs=[r"theta_\d+", r"theta_dot_\d+"],
            targets=[r"tau_\d+"],
            baseline=[],
            hidden=[20, 10],
            noise_key="motor_torque_std",
            required=False,
        )
    )
    """[θ, θ̇] → τ: one 20-10 network per motor torque (paper IV-A-1)."""
    train: TrainSettings = field(default_factory=TrainSettings)
    """Training settings."""
    posterior: str = checked("meanfield", choices=POSTERIORS)
    """Posterior the model uses by default (evaluation, control): ``meanfield`` or
    ``laplace``. Both are always fitted and stored; this only records the default."""
    laplace: LaplaceSettings = field(default_factory=LaplaceSettings)
    """Settings of the Laplace fit and of its truncated CasADi form."""
