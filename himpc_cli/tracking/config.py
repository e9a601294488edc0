"""Typed schemas of the ``controller`` config group and of the tracking-run settings.

SI units throughout: m, rad, s, N·m.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from himpc_cli.config.constraints import checked
from himpc_cli.control.config import (
    COMPILED_MODES,
    FEEDBACK_KINDS,
    HiMPCConfig,
    MPCConfig,
    ObserverConfig,
    PinvConfig,
    primary_defaults,
    secondary_defaults,
)

CONTROLLER_KINDS = ("himpc", "primary", "pinv")
"""``himpc``: primary + secondary MPC (paper eq. 5 + 6); ``primary``: the primary MPC alone
(the paper's "MPC 1"); ``pinv``: the pseudo-inverse kinematic baseline (IV-B-3)."""


@dataclass
class ControllerConfig:
    """One controller (group ``controller``): its kind and the settings of every kind.

    Only the settings of the chosen kind are used (and enter the run id): ``primary``,
    ``secondary`` and ``command_margin`` for ``himpc``; ``primary`` and
    ``command_margin`` for ``primary``; ``pinv`` and ``command_margin`` for ``pinv``;
    ``feedback`` and ``observer`` for every kind, only when ``feedback`` is not ``none``
    (so the paper's runs keep their ids); ``observer.latency`` only when it is not 0.
    """

    kind: str = checked("himpc", choices=CONTROLLER_KINDS)
    """``himpc``, ``primary`` or ``pinv``."""
    primary: MPCConfig = field(default_factory=primary_defaults)
    """Primary (tracking) MPC, eq. 5 (N, Δt, weights, dynamic model, solver)."""
    secondary: MPCConfig = field(default_factory=secondary_defaults)
    """Secondary (uncertainty) MPC, eq. 6; horizon and dt must equal the primary's."""
    command_margin: float = checked(1e-3, ge=0.0, lt=1.0)
    """Relative margin kept inside the position and velocity bounds by the command filter
    of the MPCs and of the clipping pseudo-inverse [-]."""
    pinv: PinvConfig = field(default_factory=PinvConfig)
    """Pseudo-inverse controller: gain K [1/s], period [s], damping λ [m/rad], clipping."""
    feedback: str = checked("none", choices=FEEDBACK_KINDS)
    """``none`` (the paper: the controller sees the learned model only) or ``tip`` (beyond
    the paper: an output-disturbance observer on the measured, noisy tip corrects the
    model's prediction, P̃ + d̂ tracks P_d; ``control/feedback.py``)."""
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    """Tip disturbance observer of ``feedback: tip``: gain L [-] and measurement period
    [s]."""
    compiled: str = checked("off", choices=COMPILED_MODES)
    """How the MPCs evaluate their per-iteration functions: ``auto`` as C code generated
    by CasADi and built by the system C compiler (``$CC`` or ``gcc``) where one is
    found, else interpreted with a one-line note; ``on`` compiled or an error; ``off``
    (default: the first build of a model's functions takes minutes) interpreted. The
    libraries are cached under ``<paths.root>/.compiled/<model
    id>/`` and reused by later runs. Both paths compute the same values (to round-off),
    so the setting is not part of the run id."""
    compile_flags: list[str] = field(default_factory=lambda: ["-O2"])
    """Optimisation flags of the C compiler for ``compiled`` (they enter the cache key);
    ``-march=native`` is faster but not portable to another CPU sharing the store."""

    @property
    def dt(self) -> float:
        """Control period Δt of the chosen kind [s]."""
        return float(self.pinv.dt if self.kind == "pinv" else self.primary.dt)

    def himpc_config(self) -> HiMPCConfig:
        """The ``HiMPCConfig`` of an MPC kind (``use_secondary`` for ``himpc``)."""
        return HiMPCConfig(
            primary=self.primary,
            secondary=self.secondary,
            use_secondary=self.kind == "himpc",
            command_margin=self.command_margin,
        )

    def effective(self, as_dict: dict) -> dict:
        """The part of ``as_dict`` (this config as a plain dict) the chosen kind uses."""
        keys = {
            "himpc": ("kind", "primary", "secondary", "command_margin"),
            "primary": ("kind", "primary", "command_margin"),
            "pinv": ("kind", "pinv", "command_margin"),
        }[self.kind]
        if self.feedback != "none":
            keys = (*keys, "feedback", "observer")
        chosen = {k: as_dict[k] for k in keys}
        if "observer" in chosen and not chosen["observer"].get("latency"):
            # no latency: the observer of before the key, so such runs keep their ids
            chosen["observer"] = {k: v for k, v in chosen["observer"].items() if k != "latency"}
        return chosen


CHECK_ONLY_KEYS = ("motor_limit_share", "motor_limit_strict")
"""``run`` keys that only decide a pre-run warning and change nothing of the run: left out
of the run id (so runs keep their ids)."""


def run_identity(run: dict) -> dict:
    """The part of the ``run`` settings (a plain dict) that identifies a run."""
    return {k: v for k, v in run.items() if k not in CHECK_ONLY_KEYS}


@dataclass
class TrackSettings:
    """How a tracking run starts, stops and which steps the error metrics count."""

    approach_speed: float = checked(0.2, gt=0.0, le=1.0)
    """Peak motor speed of the approach from home to the first point of an ``on_path``
    path, as a fraction of the velocity bounds [-] (the approach is not in the metrics)."""
    max_time_factor: float = checked(3.0, ge=1.0)
    """Safety cap: the run stops after this many times T of control time [-] if the path
    time has not reached T by then (the scaling factor held the robot back)."""
    settle_tolerance: float = checked(1e-3, gt=0.0)
    """Paths started from home: the error metrics start at the first step where the true
    tip is within this distance of the reference [m] ..."""
    settle_time: float = checked(5.0, ge=0.0)
    """... or after this much control time [s], whichever comes first (the initial
    positioning from home is excluded, as in the paper's Tables II and V)."""
    start_tolerance: float = checked(1.0e-6, gt=0.0)
    """``on_path`` paths: the start posture is iterated until the BNN-corrected tip
    P̃(θ_start) is within this distance of P_d(0) [m] (see ``tracking/setup.py``)."""
    start_iterations: int = checked(20, ge=1)
    """... in at most this many Newton steps on the IK target [-]; not converged is an
    error."""
    workspace_check_step: float = checked(0.5, ge=0.0)
    """Before running, the reference is checked every this many seconds of path time
    for reachability by the approximate model's IK within the motor bounds [s]; an
    unreachable point stops the stage with a message (0 disables the check)."""
    reach_tolerance: float = checked(1.0e-4, ge=0.0)
    """... and for reach by the BNN-corrected model P̃ the MPCs plan with (``reach.py``):
    a point it misses by more than this [m] gives a warning and the run's metrics
    (``learned_reach_*``): the MPCs slow the path down there (s → 0). 0 disables it."""
    motor_limit_share: float = checked(0.98, ge=0.0, le=1.0)
    """... and for the motor positions along those postures: where a motor reaches this
    share of its position bound (a path circling the shaft axis drives the roll to its
    bound) a warning names the motor and the path time, and the run's metrics record the
    largest share per motor (``motor_bound_share_max``) [-]. 0 disables the warning."""
    motor_limit_strict: bool = False
    """Make that warning an error: the stage stops before the run (exit 2)."""
    home_roll: str = checked("data", choices=("data", "zero"))
    """Paths started from home: ``zero`` starts at θ = 0; ``data`` (default) starts at the
    same straight configuration rolled about the shaft (the tip does not move) so that
    the kinematic data's mean bend points the tip at P_d(0) (``setup.home_posture``): from
    the singular straight posture the first moves choose the posture branch for the
    whole run, and from θ = 0 a first target off the data's bend (the square's corner)
    can lead into the mirror of the data's branch, where σ_P and the true error are
    large."""
    home_branch: str = checked("data", choices=("data", "none"))
    """Paths started from home: ``data`` (default, beyond the paper) positions the tool,
    before tracking and outside the metrics like an ``on_path`` approach, at a posture of
    the data's family at P_d(0) (``prerun.branch_posture``: the data's posture nearest
    P_d(0) with roll headroom for the path, its learned tip moved onto P_d(0)); from the
    singular straight posture the controllers' first moves choose the posture branch of
    the whole run, and which branch a model favours there depends on its training seed.
    ``none``: the paper's start, the controllers move the tool from the straight home
    posture (``home_roll``)."""
    blas_threads: int = checked(1, ge=0)
    """Threads of the BLAS library (numpy's OpenBLAS) during the closed loop [-]; 0 leaves
    the library's default. The controllers' matrices are small (≤ 200 rows): a second
    thread spins beside the first and doubles the CPU time of a Hi-MPC step without
    shortening it, and sweeps run jobs side by side."""
