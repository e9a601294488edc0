"""The one place where the MPC cost weights are converted from their configured reading to SI.

The paper reports every position in millimetres and its weights only behave like its
results when read that way: W_P per mm² on the tip error, W_σP per mm⁴ on σ_P² (mm²). The
models and the solver work in SI (m, rad, s, N·m), so a configured weight W read with the
length unit ℓ [m] becomes W / ℓ² (tip error, per m²) and W / ℓ⁴ (σ_P², per m⁴); torque,
velocity, slack, scaling and position-bound weights have no length in them and are used
as given.
"""

from __future__ import annotations

import numpy as np

from himpc_cli.control.config import MPCWeights, diag_weight

LENGTH_UNITS: dict[str, float] = {"mm": 1e-3, "m": 1.0}
"""Length units a weight may be read in, and their size [m]."""


def length_unit_size(unit: str) -> float:
    """Size of ``unit`` [m]; ``ValueError`` naming the known units otherwise."""
    if unit not in LENGTH_UNITS:
        raise ValueError(
            f"weights.length_unit must be one of {', '.join(LENGTH_UNITS)}, got {unit!r}"
        )
    return LENGTH_UNITS[unit]


def si_weights(weights: MPCWeights, n_motors: int) -> dict[str, np.ndarray]:
    """The diagonal weights of one MPC in SI: ``position`` [1/m²] (3,), ``variance``
    [1/m⁴] (3,), ``scaling`` [-] (1,), ``torque`` [1/(N·m)²], ``velocity`` [s²/rad²],
    ``slack`` [1/(N·m)²], ``slack_linear`` [1/(N·m)] and ``position_bound`` [-]
    (n_motors,)."""
    ell = length_unit_size(weights.length_unit)
    return {
        "position": diag_weight(weights.position, 3, "position") / ell**2,
        "variance": diag_weight(weights.variance, 3, "variance") / ell**4,
        "scaling": diag_weight(weights.scaling, 1, "scaling"),
        "torque": diag_weight(weights.torque, n_motors, "torque"),
        "velocity": diag_weight(weights.velocity, n_motors, "velocity"),
        "slack": diag_weight(weights.slack, n_motors, "slack"),
        "slack_linear": diag_weight(weights.slack_linear, n_motors, "slack_linear"),
        "position_bound": diag_weight(weights.position_bound, n_motors, "position_bound"),
    }
