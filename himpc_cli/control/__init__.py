"""Controllers of the tip path: Hi-MPC (paper Section III), the primary MPC alone, and
the pseudo-inverse baseline; plus the reference paths with MPC time dilation.

Public API:
    PathConfig, PATH_PRESETS, make_path, ReferencePath, PathProgress   (paths.py)
    ControlModels, Bounds                  -- P̃, σ_P², Γ̃, σ_τ as SX Functions (models.py)
    MPCConfig, MPCWeights, SolverConfig, HiMPCConfig, PinvConfig,
    ObserverConfig, FEEDBACK_KINDS                                         (config.py)
    PrimaryMPC (eq. 5), SecondaryMPC (eq. 6), MPCSolution        (primary.py, secondary.py)
    HiMPC, ControlState, ControlDecision, filter_command                   (himpc.py)
    PinvController                                                         (pinv.py)
    TipDisturbanceObserver, make_observer          -- tip feedback        (feedback.py)
    LsqProblem, GaussNewtonSQP, NlpsolSolver                               (sqp.py)

The names are imported on first use (module ``__getattr__``): the config dataclasses
(``himpc_cli.control.config``, the config schema) import without CasADi or torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from himpc_cli.lazy import lazy_exports

if TYPE_CHECKING:
    from himpc_cli.control.config import (
        FEEDBACK_KINDS,
        PATH_PRESETS,
        HiMPCConfig,
        MPCConfig,
        MPCWeights,
        ObserverConfig,
        PathConfig,
        PinvConfig,
        SolverConfig,
    )
    from himpc_cli.control.feedback import TipDisturbanceObserver, make_observer
    from himpc_cli.control.himpc import ControlDecision, ControlState, HiMPC, filter_command
    from himpc_cli.control.models import Bounds, ControlModels
    from himpc_cli.control.paths import PathProgress, ReferencePath, approach_commands, make_path
    from himpc_cli.control.pinv import PinvController
    from himpc_cli.control.primary import MPCSolution, PrimaryMPC
    from himpc_cli.control.secondary import SecondaryMPC
    from himpc_cli.control.sqp import GaussNewtonSQP, LsqProblem, NlpsolSolver, SQPResult

_SOURCES = {
    "config": (
        "FEEDBACK_KINDS",
        "PATH_PRESETS",
        "HiMPCConfig",
        "MPCConfig",
        "MPCWeights",
        "ObserverConfig",
        "PathConfig",
        "PinvConfig",
        "SolverConfig",
    ),
    "feedback": ("TipDisturbanceObserver", "make_observer"),
    "himpc": ("ControlDecision", "ControlState", "HiMPC", "filter_command"),
    "models": ("Bounds", "ControlModels"),
    "paths": ("PathProgress", "ReferencePath", "approach_commands", "make_path"),
    "pinv": ("PinvController",),
    "primary": ("MPCSolution", "PrimaryMPC"),
    "secondary": ("SecondaryMPC",),
    "sqp": ("GaussNewtonSQP", "LsqProblem", "NlpsolSolver", "SQPResult"),
}

__all__ = [
    "FEEDBACK_KINDS",
    "PATH_PRESETS",
    "Bounds",
    "ControlDecision",
    "ControlModels",
    "ControlState",
    "GaussNewtonSQP",
    "HiMPC",
    "HiMPCConfig",
    "LsqProblem",
    "MPCConfig",
    "MPCSolution",
    "MPCWeights",
    "NlpsolSolver",
    "ObserverConfig",
    "PathConfig",
    "PathProgress",
    "PinvConfig",
    "PinvController",
    "PrimaryMPC",
    "ReferencePath",
    "SQPResult",
    "SecondaryMPC",
    "SolverConfig",
    "TipDisturbanceObserver",
    "approach_commands",
    "filter_command",
    "make_observer",
    "make_path",
]


__getattr__, __dir__ = lazy_exports(__name__, _SOURCES, globals())
