"""ELBO training of a BNN group (E networks batched), with early stopping and a rich bar.

Loss per network e, per minibatch (normalised units):
    NLL_e = mean_b [ 0.5 (y_be - f_e(x_b, w~))^2 / nv_e + 0.5 log(2 pi nv_e) ]
    loss  = sum_e [ NLL_e + kl_weight * KL_e / N_train ]     (= -ELBO per sample, summed)
with w~ a Flipout sample and nv_e = beta^-1_e / y_std_e^2. The networks share nothing but
the minibatch indices, so summing their losses trains them independently (Adam is
per-parameter). Early stopping is per network on the validation RMSE at the posterior mean;
each network's best weights are restored at the end.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from typing import Any, Protocol

import numpy as np
import torch
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
)
from rich.table import Column
from torch import nn
from torch.nn import functional as F

from .layers import BatchedBNN, inverse_softplus, random_signs
from .model import TrainedBNN
from .spec import BNNSpec, TrainConfig, TrainingCurves
from .validate import check_xy, split_sizes


class ProgressLike(Protocol):
    """The part of ``rich.progress.Progress`` used here (a queue proxy can stand in)."""

    def add_task(self, description: str, *, total: float | None, **fields: Any) -> Any:
        """Register a task; returns its id."""

    def update(self, task_id: Any, *, completed: float, **fields: Any) -> None:
        """Update a task."""


@contextlib.contextmanager
def _torch_settings(cfg: TrainConfig) -> Iterator[None]:
    """Temporarily set torch threads and deterministic algorithms; restore afterwards."""
    old_threads = torch.get_num_threads()
    old_det = torch.are_deterministic_algorithms_enabled()
    try:
        if cfg.num_threads is not None:
            torch.set_num_threads(int(cfg.num_threads))
        if cfg.deterministic:
            torch.use_deterministic_algorithms(True)
        yield
    finally:
        torch.set_num_threads(old_threads)
        torch.use_deterministic_algorithms(old_det)


def make_progress() -> Progress:
    """A rich progress bar layout suited to one task per model group."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(bar_width=20),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[metrics]}", table_column=Column(overflow="fold")),
    )


def _standardise(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column mean and std (std of a constant column set to 1)."""
    m = a.mean(axis=0)
    s = a.std(axis=0)
    s = np.where(s > 1e-12 * np.maximum(1.0, np.abs(m)), s, 1.0)
    return m, s


def _metrics_text(names: list[str], rmse: np.ndarray, floor: np.ndarray | None) -> str:
    if floor is None:
        return " ".join(f"{n}:{r:.3g}" for n, r in zip(names, rmse, strict=True))
    return "val RMSE/σ " + " ".join(
        f"{n}:{r / f:.2f}" for n, r, f in zip(names, rmse, floor, strict=True)
    )


def split_rows(
    perm: np.ndarray, cfg: TrainConfig, groups: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """(train rows, validation rows) of the early-stopping split from the seeded row
    permutation: its last ``val_fraction`` of rows, or with ``groups`` (a label per row,
    e.g. the motion pattern) whole groups, taken in the order the permutation first meets
    them until they hold ``val_fraction`` of the rows (at least one group stays for
    training); ``ValueError`` if a part is too small."""
    n = perm.shape[0]
    if groups is None:
        n_train, _ = split_sizes(n, cfg)
        return perm[:n_train], perm[n_train:]
    labels = np.asarray(groups)[perm]
    order = list(dict.fromkeys(labels.tolist()))
    if len(order) < 2:
        raise ValueError(
            f"a validation split by group needs at least 2 groups, the data has {len(order)}"
        )
    chosen: set[Any] = set()
    for label in order[:-1]:
        if np.isin(labels, list(chosen)).sum() >= cfg.val_fraction * n:
            break
        chosen.add(label)
    val = np.isin(labels, list(chosen))
    if val.sum() < cfg.min_val_samples or (~val).sum() < cfg.min_train_samples:
        raise ValueError(
            f"the validation split by group leaves {int((~val).sum())} train and "
            f"{int(val.sum())} validation rows (need {cfg.min_train_samples} and "
            f"{cfg.min_val_samples})"
        )
    return perm[~val], perm[val]


def validation_indices(
    n_rows: int, cfg: TrainConfig, seed: int, groups: np.ndarray | None = None
) -> np.ndarray:
    """Rows of ``x`` that :func:`train_bnn_group` holds out for early stopping (the same
    seeded permutation its generator draws first)."""
    perm = torch.randperm(n_rows, generator=torch.Generator().manual_seed(int(seed)))
    return split_rows(perm.numpy(), cfg, groups)[1]


def train_bnn_group(
    x: np.ndarray,
    y: np.ndarray,
    spec: BNNSpec,
    train_cfg: TrainConfig | None = None,
    seed: int = 0,
    *,
    progress: ProgressLike | None = None,
    name: str = "bnn",
    groups: np.ndarray | None = None,
) -> TrainedBNN:
    """Train E = spec.n_networks BNNs at once; network e learns column e of ``y``.

    Args:
        x: inputs (N, n_inputs), physical units, shared by all networks.
        y: targets (N, n_networks), physical units.
        spec: architecture and Bayesian hyper-parameters (beta^-1 in physical units^2).
        train_cfg: optimisation settings (default ``TrainConfig()``).
        seed: seeds ``torch.manual_seed`` and the ``torch.Generator`` used for the split,
            initialisation, minibatch order and Flipout noise -> reproducible training.
        progress: a running rich ``Progress`` (or :class:`ProgressLike`) to add this group's
            task to; if None and
            ``train_cfg.progress``, a bar is shown for the duration of the call.
        name: task label in the progress bar.
        groups: optional label per row (N,), e.g. the motion pattern: the validation part
            is then made of whole groups (see :func:`split_rows`).

    Returns:
        A :class:`TrainedBNN` (best weights per network, curves, normalisation).

    Raises:
        ValueError: wrong shapes, NaN/inf values, or too few samples for the split.
    """
    cfg = train_cfg or TrainConfig()
    xa, ya = check_xy(x, y, spec)
    if groups is None:
        split_sizes(xa.shape[0], cfg)
    elif np.asarray(groups).shape != (xa.shape[0],):
        raise ValueError(
            f"groups needs one label per row ({xa.shape[0]}), got shape {np.asarray(groups).shape}"
        )
    if progress is None and cfg.progress:
        with make_progress() as own:
            return _train(xa, ya, spec, cfg, seed, own, name, groups)
    return _train(xa, ya, spec, cfg, seed, progress, name, groups)


def _train(
    xa: np.ndarray,
    ya: np.ndarray,
    spec: BNNSpec,
    cfg: TrainConfig,
    seed: int,
    progress: ProgressLike | None,
    name: str,
    groups: np.ndarray | None,
) -> TrainedBNN:
    t0 = time.perf_counter()
    n_net = spec.n_networks
    with _torch_settings(cfg):
        torch.manual_seed(seed)
        gen = torch.Generator().manual_seed(int(seed))
        perm = torch.randperm(xa.shape[0], generator=gen).numpy()
        tr_idx, va_idx = split_rows(perm, cfg, groups)
        n_train, n_val = len(tr_idx), len(va_idx)
        x_mean, x_std = _standardise(xa[tr_idx])
        y_mean, y_std = _standardise(ya[tr_idx])
        dt = torch.float32
        xt = torch.as_tensor((xa[tr_idx] - x_mean) / x_std, dtype=dt)
        yt = torch.as_tensor((ya[tr_idx] - y_mean) / y_std, dtype=dt).T.contiguous()  # (E, N)
        xv = torch.as_tensor((xa[va_idx] - x_mean) / x_std, dtype=dt)
        yv_phys = ya[va_idx]

        model = BatchedBNN(spec, generator=gen, dtype=dt)
        nv0 = spec.noise_var_tuple()
        nv_norm0 = np.asarray(nv0) / y_std**2 if nv0 is not None else np.full(n_net, 1e-2)
        nv_norm0_t = torch.as_tensor(nv_norm0, dtype=dt)
        params = list(model.parameters())
        noise_rho: nn.Parameter | None = None
        if spec.learn_noise:
            noise_rho = nn.Parameter(inverse_softplus(nv_norm0_t))
            params.append(noise_rho)
        opt = torch.optim.Adam(params, lr=cfg.lr, fused=True)
        decay = cfg.lr_decay_epochs or cfg.max_epochs
        gamma = (cfg.lr_final / cfg.lr) ** (1.0 / max(decay - 1, 1))
        sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=gamma)

        names = list(spec.output_names or [f"y{e}" for e in range(n_net)])
        floor = np.sqrt(np.asarray(nv0)) if (nv0 is not None and not spec.learn_noise) else None
        task = None
        if progress is not None:
            task = progress.add_task(name, total=cfg.max_epochs, metrics="")

        best_rmse = np.full(n_net, np.inf)
        best_epoch = np.zeros(n_net, dtype=np.int64)
        since_best = np.zeros(n_net, dtype=np.int64)
        best_state = [p.detach().clone() for p in params]
        hist: dict[str, list[np.ndarray]] = {k: [] for k in TrainingCurves.NAMES}
        half_log_2pi = 0.5 * math.log(2.0 * math.pi)
        n_batches = math.ceil(n_train / cfg.batch_size)
        epoch = 0
        for epoch in range(cfg.max_epochs):
            model.train()
            order = torch.randperm(n_train, generator=gen)
            # Flipout signs of the whole epoch in one draw: row r serves the r-th example
            epoch_signs = random_signs((n_train, model.n_signs), gen, dt)
            nll_acc = torch.zeros(n_net, dtype=torch.float64)
            kl_acc = torch.zeros(n_net, dtype=torch.float64)
            for bi in range(n_batches):
                idx = order[bi * cfg.batch_size : (bi + 1) * cfg.batch_size]
                xb, yb = xt[idx], yt[:, idx]
                nv = F.softplus(noise_rho) if noise_rho is not None else nv_norm0_t
                sg = epoch_signs[bi * cfg.batch_size : (bi + 1) * cfg.batch_size]
                pred, kl = model.sample_with_kl(xb, generator=gen, signs=sg)  # (E, B), (E,)
                nll = (0.5 * (yb - pred).square() / nv[:, None]).mean(1) + (
                    0.5 * torch.log(nv) + half_log_2pi
                )
                loss = (nll + cfg.kl_weight * kl / n_train).sum()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                nll_acc += nll.detach().double() * idx.numel()
                kl_acc += kl.detach().double() * idx.numel()
            if sched.last_epoch < decay - 1:  # then lr_final for any further epoch
                sched.step()
            nll_ep = (nll_acc / n_train).numpy()
            kl_ep = (kl_acc / n_train).numpy() / n_train
            hist["train_nll"].append(nll_ep)
            hist["train_kl"].append(kl_ep)
            hist["train_elbo"].append(-(nll_ep + cfg.kl_weight * kl_ep))

            rmse = np.full(n_net, np.nan)
            if epoch % cfg.eval_every == 0 or epoch == cfg.max_epochs - 1:
                model.eval()
                with torch.no_grad():
                    pv = model(xv, sample=False).double().numpy().T * y_std + y_mean
                rmse = np.sqrt(np.mean((pv - yv_phys) ** 2, axis=0))
                improved = rmse < best_rmse * (1.0 - cfg.min_delta)
                since_best = np.where(improved, 0, since_best + cfg.eval_every)
                best_rmse = np.where(improved, rmse, best_rmse)
                best_epoch = np.where(improved, epoch, best_epoch)
                if improved.any():
                    mask = torch.as_tensor(improved)
                    for bs, p in zip(best_state, params, strict=True):
                        bs[mask] = p.detach()[mask]
            hist["val_rmse"].append(rmse)
            if task is not None and progress is not None:
                progress.update(
                    task,
                    completed=epoch + 1,
                    metrics=_metrics_text(
                        names, rmse if np.isfinite(rmse).all() else best_rmse, floor
                    ),
                )
            if (since_best >= cfg.patience).all():
                break
        if task is not None and progress is not None:
            progress.update(
                task,
                completed=cfg.max_epochs,
                metrics=_metrics_text(names, best_rmse, floor) + f" ({epoch + 1} ep)",
            )

        with torch.no_grad():
            for bs, p in zip(best_state, params, strict=True):
                p.copy_(bs)
        if noise_rho is not None:
            # β⁻¹ of the restored (early-stopped) weights: its maximum-likelihood value on
            # the validation part, the mean squared residual there. The trained value
            # belongs to the epoch the weights come from and lags far behind it when the
            # validation optimum is early (observed: a 2× too small noise std).
            model.eval()
            with torch.no_grad():
                pv = model(xv, sample=False).double().numpy().T * y_std + y_mean
            noise_var = np.mean((pv - yv_phys) ** 2, axis=0)
        else:
            noise_var = np.asarray(nv0, dtype=np.float64)

        mu_l, sg_l = model.mean_layers(), model.sigma_layers()
    curves = TrainingCurves(**{k: np.asarray(v, dtype=np.float64) for k, v in hist.items()})
    return TrainedBNN(
        spec=spec,
        train_cfg=cfg,
        w_mu=[w.double().numpy().copy() for w, _ in mu_l],
        w_sigma=[w.double().numpy().copy() for w, _ in sg_l],
        b_mu=[b.double().numpy()[:, 0, :].copy() for _, b in mu_l],
        b_sigma=[b.double().numpy()[:, 0, :].copy() for _, b in sg_l],
        x_mean=x_mean.astype(np.float64),
        x_std=x_std.astype(np.float64),
        y_mean=y_mean.astype(np.float64),
        y_std=y_std.astype(np.float64),
        noise_var=noise_var,
        curves=curves,
        best_epoch=best_epoch,
        seed=int(seed),
        info={
            "n_train": int(n_train),
            "n_val": int(n_val),
            "epochs_run": int(epoch + 1),
            "train_seconds": float(time.perf_counter() - t0),
            "best_val_rmse": [float(v) for v in best_rmse],
            # networks that had not met the patience rule when training ended
            "still_improving": [bool(v) for v in since_best < cfg.patience],
            "hit_epoch_cap": bool(
                epoch + 1 == cfg.max_epochs and not (since_best >= cfg.patience).all()
            ),
        },
    )
