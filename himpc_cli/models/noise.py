"""The likelihood noise β⁻¹ of a network group in ``train-bnn``: its value and its origin.

In order: the config's ``bnn.<group>.noise_std``; else the dataset manifest's ``noise``
entry ``noise_key`` (given or estimated at import, or the collection's noise config);
else, when the dataset records it as to be learned (``noise_sources``, ``import-data``) or
the config says ``learn_noise``, learned in training. A dataset that records no noise
and does not say it is to be learned is refused unless the config sets one of the two.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from himpc_cli.bnn.stage_config import NetworkGroupConfig
from himpc_cli.collection.import_noise import LEARN, describe_source
from himpc_cli.errors import UserError


@dataclass(frozen=True)
class NoiseChoice:
    """β^(-1/2) of a group (target units: m or N·m; a scalar or one per output; None:
    learned from scratch), whether it is learned, and where it came from (words)."""

    std: float | tuple[float, ...] | None
    learn: bool
    origin: str

    @property
    def var(self) -> float | tuple[float, ...] | None:
        """β⁻¹ (the square of ``std``), None when unknown."""
        if self.std is None or isinstance(self.std, float):
            return None if self.std is None else self.std**2
        return tuple(v**2 for v in self.std)


def _dataset_origin(manifest: dict[str, Any], key: str) -> str:
    source = (manifest.get("noise_sources") or {}).get(key)
    if source is not None:
        return f"dataset {manifest['id']}: {describe_source(source)}"
    if manifest.get("source") == "simulation":
        backend = manifest.get("backend", "dart")
        return f"dataset {manifest['id']}: the noise config of its collection ({backend} backend)"
    return f"dataset {manifest['id']}"


def choose_noise(
    name: str, group: NetworkGroupConfig, manifest: dict[str, Any], n_outputs: int
) -> NoiseChoice:
    """The noise of group ``name`` with ``n_outputs`` outputs trained on the dataset of
    ``manifest``; UserError when the dataset records none and nothing says to learn it, or
    records a wrong number of values."""
    key = group.noise_key
    if group.noise_std is not None:
        return NoiseChoice(float(group.noise_std), group.learn_noise, f"bnn.{name}.noise_std")
    value = (manifest.get("noise") or {}).get(key)
    source = (manifest.get("noise_sources") or {}).get(key) or {}
    if value is None and (group.learn_noise or source.get("source") == LEARN):
        why = (
            _dataset_origin(manifest, key)
            if source
            else f"bnn.{name}.learn_noise=true, dataset {manifest['id']} records none"
        )
        return NoiseChoice(None, True, why)
    values = value if isinstance(value, list) else [value]
    if value is None or not all(v is not None and float(v) > 0.0 for v in values):
        raise UserError(
            f"bnn.{name}.noise_std: the dataset records no positive noise "
            f"'{key}'; set bnn.{name}.noise_std or learn_noise=true"
        )
    if len(values) not in (1, n_outputs):
        raise UserError(
            f"bnn.{name}: the dataset's noise '{key}' has {len(values)} values for "
            f"{n_outputs} outputs"
        )
    std = float(values[0]) if len(values) == 1 else tuple(float(v) for v in values)
    return NoiseChoice(std, group.learn_noise, _dataset_origin(manifest, key))


def noise_line(
    name: str, choice: NoiseChoice, noise_var: np.ndarray, outputs: list[str], fixed: bool
) -> str:
    """One console line: the noise std group ``name`` trained with (``noise_var`` β⁻¹ per
    output after training, SI) and where it came from. ``fixed``: the value was not
    learned in the final training (e.g. learned during selection, then fixed for a refit)."""
    kinematic = all(o.startswith("p_") for o in outputs)
    scale, unit = (1e3, "mm") if kinematic else (1.0, "N·m")
    std = ", ".join(f"{v:.3g}" for v in np.sqrt(np.asarray(noise_var, dtype=float)) * scale)
    head = f"{name} noise σ: {std} {unit} ({', '.join(outputs)})"
    if not choice.learn:
        return f"{head}, fixed, from {choice.origin}"
    how = "learned in training" + (" (then fixed for the refit)" if fixed else "")
    if choice.std is None:
        return f"{head}, {how} ({choice.origin})"
    return f"{head}, {how}, starting from the value of {choice.origin}"
