"""Configuration dataclasses for a group of Bayesian neural networks.

A *group* is E independent networks of the same architecture that share one input vector x
(n_inputs,) and each predict one scalar output (column e of the target matrix). The paper's
kinematic error model is one group (3 networks, 5 -> 20 -> 1), its dynamic model another
(5 networks, 10 -> 20 -> 10 -> 1). The real-robot variant is config only, e.g.
``BNNSpec(n_inputs=8, hidden=(30, 10), n_networks=4, ...)``.

Units: ``noise_var`` (beta^-1) is in *physical* output units squared (e.g. m^2 or (N m)^2), one
value per network or one scalar for all. ``prior_precision`` (alpha) acts on weights of the
network in *normalised* coordinates (standardised inputs and outputs).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

SUPPORTED_ACTIVATIONS = ("swish",)


@dataclass(frozen=True)
class BNNSpec:
    """Architecture and Bayesian hyper-parameters of one network group.

    Attributes:
        n_inputs: input dimension (shared by all networks of the group).
        hidden: hidden layer widths, e.g. ``(20,)`` or ``(20, 10)``.
        n_networks: number E of independent scalar-output networks.
        prior_precision: alpha of the prior N(0, alpha^-1 I) on every weight and bias.
        noise_var: beta^-1 in physical output units^2: a scalar for all networks or one per
            network. ``None`` only allowed together with ``learn_noise=True`` (then it is
            initialised to 1 % of each output's variance).
        learn_noise: if True, beta^-1 is a trained parameter (initialised from ``noise_var``).
        rho_init: initial value of rho, sigma = softplus(rho), for all weights and biases.
        activation: hidden activation, only ``"swish"`` (x * sigmoid(x)) is supported.
        input_names: optional column names of the inputs (length n_inputs).
        output_names: optional column names of the outputs (length n_networks).
    """

    n_inputs: int
    hidden: tuple[int, ...]
    n_networks: int
    prior_precision: float = 1.0
    noise_var: float | tuple[float, ...] | None = None
    learn_noise: bool = False
    rho_init: float = -6.0
    activation: str = "swish"
    input_names: tuple[str, ...] | None = None
    output_names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        if isinstance(self.noise_var, list):
            object.__setattr__(self, "noise_var", tuple(float(v) for v in self.noise_var))
        for name in ("input_names", "output_names"):
            val = getattr(self, name)
            if val is not None:
                object.__setattr__(self, name, tuple(str(v) for v in val))
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` (one line, naming the field) if the spec is inconsistent."""
        if int(self.n_inputs) < 1:
            raise ValueError(f"BNNSpec.n_inputs must be >= 1, got {self.n_inputs}")
        if int(self.n_networks) < 1:
            raise ValueError(f"BNNSpec.n_networks must be >= 1, got {self.n_networks}")
        if any(h < 1 for h in self.hidden):
            raise ValueError(f"BNNSpec.hidden widths must be >= 1, got {self.hidden}")
        if not self.prior_precision > 0:
            raise ValueError(f"BNNSpec.prior_precision must be > 0, got {self.prior_precision}")
        if self.activation not in SUPPORTED_ACTIVATIONS:
            raise ValueError(
                f"BNNSpec.activation {self.activation!r} unsupported; use one of "
                f"{SUPPORTED_ACTIVATIONS}"
            )
        if self.noise_var is None:
            if not self.learn_noise:
                raise ValueError("BNNSpec.noise_var is required unless learn_noise=True")
        else:
            nv = self.noise_var_tuple()
            if len(nv) != self.n_networks:
                raise ValueError(
                    f"BNNSpec.noise_var has {len(nv)} entries, expected 1 or {self.n_networks}"
                )
            if any(not (v > 0 and v < float("inf")) for v in nv):
                raise ValueError(f"BNNSpec.noise_var must be finite and > 0, got {nv}")
        if self.input_names is not None and len(self.input_names) != self.n_inputs:
            raise ValueError(
                f"BNNSpec.input_names has {len(self.input_names)} names, "
                f"expected n_inputs={self.n_inputs}"
            )
        if self.output_names is not None and len(self.output_names) != self.n_networks:
            raise ValueError(
                f"BNNSpec.output_names has {len(self.output_names)} names, "
                f"expected n_networks={self.n_networks}"
            )

    def noise_var_tuple(self) -> tuple[float, ...] | None:
        """beta^-1 per network (physical units^2), broadcast from a scalar; None if unset."""
        if self.noise_var is None:
            return None
        if isinstance(self.noise_var, (int, float)):
            return (float(self.noise_var),) * self.n_networks
        vals = tuple(float(v) for v in self.noise_var)
        if len(vals) == 1:
            return vals * self.n_networks
        return vals

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """(n_inputs, *hidden, 1): widths of every layer boundary of one network."""
        return (int(self.n_inputs), *self.hidden, 1)

    @property
    def layer_shapes(self) -> list[tuple[int, int]]:
        """(fan_in, fan_out) of every dense layer."""
        s = self.layer_sizes
        return [(s[i], s[i + 1]) for i in range(len(s) - 1)]

    @property
    def n_params(self) -> int:
        """Number of weights + biases of ONE network (length of its flat vector w)."""
        return sum(i * o + o for i, o in self.layer_shapes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (tuples become lists)."""
        d = dataclasses.asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BNNSpec:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"BNNSpec: unknown field(s) {unknown}")
        kw = dict(d)
        kw["hidden"] = tuple(kw.get("hidden", ()))
        for k in ("noise_var", "input_names", "output_names"):
            if isinstance(kw.get(k), list):
                kw[k] = tuple(kw[k])
        return cls(**kw)


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings for :func:`himpc_cli.bnn.train.train_bnn_group`.

    Attributes:
        max_epochs: upper bound on epochs.
        batch_size: minibatch size (samples shared by all networks of the group).
        lr: Adam learning rate; ``lr_final`` is reached by exponential decay at epoch
            ``lr_decay_epochs`` (None: ``max_epochs``) and kept after it, so the schedule
            does not depend on ``max_epochs`` when ``lr_decay_epochs`` is set.
        val_fraction: part of the given training data held out for early stopping.
        min_val_samples / min_train_samples: smallest allowed split sizes.
        patience: epochs without val-RMSE improvement (per network) before that network stops;
            training ends when every network has stopped. Best weights are restored per network.
        min_delta: relative improvement that counts as improvement.
        kl_weight: multiplier of KL/N_train in the loss (1.0 is the true ELBO).
        num_threads: torch intra-op threads during training (None = leave unchanged). 1 is
            fastest for these small networks (2 threads was ~5x slower on the 2-core box).
        deterministic: call ``torch.use_deterministic_algorithms(True)`` while training.
        progress: show a rich progress bar when the caller passes none.
        eval_every: evaluate val RMSE (and early stopping) every this many epochs.
    """

    max_epochs: int = 300
    batch_size: int = 512
    lr: float = 2e-2
    lr_final: float = 3e-4
    lr_decay_epochs: int | None = None
    val_fraction: float = 0.15
    min_val_samples: int = 10
    min_train_samples: int = 20
    patience: int = 40
    min_delta: float = 1e-3
    kl_weight: float = 1.0
    num_threads: int | None = 1
    deterministic: bool = True
    progress: bool = True
    eval_every: int = 1

    def __post_init__(self) -> None:
        if self.max_epochs < 1:
            raise ValueError(f"TrainConfig.max_epochs must be >= 1, got {self.max_epochs}")
        if self.batch_size < 1:
            raise ValueError(f"TrainConfig.batch_size must be >= 1, got {self.batch_size}")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"TrainConfig.val_fraction must be in (0, 1), got {self.val_fraction}")
        if not (self.lr > 0 and self.lr_final > 0):
            raise ValueError("TrainConfig.lr and lr_final must be > 0")
        if self.lr_decay_epochs is not None and self.lr_decay_epochs < 1:
            raise ValueError(
                f"TrainConfig.lr_decay_epochs must be >= 1, got {self.lr_decay_epochs}"
            )
        if self.patience < 1 or self.eval_every < 1:
            raise ValueError("TrainConfig.patience and eval_every must be >= 1")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"TrainConfig: unknown field(s) {unknown}")
        return cls(**d)


@dataclass
class TrainingCurves:
    """Per-epoch training history, every array of shape (n_epochs, n_networks).

    ``train_elbo``/``train_nll``/``train_kl`` are per training sample, in nats, in normalised
    output units (ELBO = -(NLL + kl_weight * KL / N_train)); ``val_rmse`` is in physical output
    units, computed at the posterior mean (NaN on epochs without evaluation).
    """

    train_elbo: np.ndarray
    train_nll: np.ndarray
    train_kl: np.ndarray
    val_rmse: np.ndarray

    NAMES: ClassVar[tuple[str, ...]] = (
        "train_elbo",
        "train_nll",
        "train_kl",
        "val_rmse",
    )

    @property
    def n_epochs(self) -> int:
        """Number of epochs recorded."""
        return int(np.asarray(self.train_elbo).shape[0])
