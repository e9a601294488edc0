"""Benchmark: train the paper's 8 BNNs (kinematic 3x(5->20->1), dynamic 5x(10->20->10->1)).

Synthetic smooth data of the paper's size (11,500 points, 70 % train / 30 % test): each target
is a sum of random sines of the inputs (+ a pairwise product term) plus Gaussian noise of known
std, so the achievable test RMSE is the noise std. Prints:

* wall time of the batched training of both groups (the < 60 s target),
* test RMSE / noise std per network (1.0 = noise floor),
* a baseline measured in the same run: the same 8 networks trained one at a time (E = 1,
  unbatched) for a fixed epoch budget, compared per epoch with the batched groups
  (``--full-baseline`` trains the unbatched networks to convergence instead).

Run: ``PYTHONPATH=. /tmp/venvprobe/bin/python scripts/bench_train_bnn.py``
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from himpc_cli.bnn import BNNSpec, TrainConfig, make_progress, train_bnn_group
from himpc_cli.bnn.synthetic import smooth_regression

N_TOTAL = 11_500
TRAIN_FRACTION = 0.7


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise-std", type=float, default=0.05)
    ap.add_argument("--baseline-epochs", type=int, default=25)
    ap.add_argument("--full-baseline", action="store_true")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    rng = np.random.default_rng(args.seed)
    n_tr = int(N_TOTAL * TRAIN_FRACTION)
    groups = {
        "kinematic": (BNNSpec(5, (20,), 3, noise_var=args.noise_std**2), 5, 3),
        "dynamic": (BNNSpec(10, (20, 10), 5, noise_var=args.noise_std**2), 10, 5),
    }
    data = {}
    for name, (_, n_in, n_out) in groups.items():
        x, f, y = smooth_regression(N_TOTAL, n_in, n_out, args.noise_std, rng)
        data[name] = (x[:n_tr], y[:n_tr], x[n_tr:], y[n_tr:], f[n_tr:])
    cfg = TrainConfig(num_threads=args.threads)

    # ---- batched: both groups in this process, one progress task each
    trained = {}
    t0 = time.perf_counter()
    with make_progress() as progress:
        for name, (spec, _, _) in groups.items():
            xtr, ytr = data[name][:2]
            trained[name] = train_bnn_group(
                xtr, ytr, spec, cfg, seed=args.seed, progress=progress, name=name
            )
    t_batched = time.perf_counter() - t0

    print(f"\nbatched training of 8 networks: {t_batched:.1f} s wall (target < 60 s)")
    per_epoch_batched = 0.0
    for name, tb in trained.items():
        xte, yte, fte = data[name][2:]
        pred = tb.predict(xte)
        rmse = np.sqrt(np.mean((pred.mean - yte) ** 2, axis=0))
        rmse_clean = np.sqrt(np.mean((pred.mean - fte) ** 2, axis=0))
        ep = tb.info["epochs_run"]
        per_epoch_batched += tb.info["train_seconds"] / ep
        ratios = " ".join(f"{r / args.noise_std:.3f}" for r in rmse)
        clean = " ".join(f"{r / args.noise_std:.3f}" for r in rmse_clean)
        print(
            f"  {name:9s}: {tb.info['train_seconds']:5.1f} s, {ep} epochs; "
            f"test RMSE/noise std = [{ratios}]; RMSE vs clean f / noise std = [{clean}]"
        )

    # ---- baseline: the same 8 networks one at a time (E = 1)
    if args.full_baseline:
        base_cfg = dataclasses.replace(cfg, progress=False)
    else:
        base_cfg = dataclasses.replace(
            cfg, max_epochs=args.baseline_epochs, patience=10**6, progress=False
        )
    t0 = time.perf_counter()
    per_epoch_base = 0.0
    projected = 0.0  # unbatched seconds at the batched run's epoch counts
    for name, (spec, _, n_out) in groups.items():
        xtr, ytr = data[name][:2]
        for k in range(n_out):
            spec1 = dataclasses.replace(spec, n_networks=1, noise_var=args.noise_std**2)
            tb1 = train_bnn_group(xtr, ytr[:, k : k + 1], spec1, base_cfg, seed=args.seed)
            sec_per_epoch = tb1.info["train_seconds"] / tb1.info["epochs_run"]
            per_epoch_base += sec_per_epoch
            projected += sec_per_epoch * trained[name].info["epochs_run"]
    t_base = time.perf_counter() - t0
    if args.full_baseline:
        print(f"\nunbatched baseline (8 networks one at a time, to convergence): {t_base:.1f} s")
        print(f"  speed-up of batching: {t_base / t_batched:.2f}x (wall time)")
    else:
        print(
            f"\nunbatched baseline (8 networks one at a time, {args.baseline_epochs} epochs each):"
            f" {t_base:.1f} s wall"
        )
        print(
            f"  time per epoch: unbatched sum {per_epoch_base * 1e3:.0f} ms vs batched sum "
            f"{per_epoch_batched * 1e3:.0f} ms -> batching speed-up "
            f"{per_epoch_base / per_epoch_batched:.2f}x per epoch"
        )
        print(
            f"  unbatched at the batched run's epoch counts would take ~{projected:.0f} s "
            f"-> ratio {projected / t_batched:.2f}x vs the batched wall time"
        )


if __name__ == "__main__":
    main()
