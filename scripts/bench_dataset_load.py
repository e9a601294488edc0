"""Benchmark: write and load an 11,500-row dataset (the default collection's size).

Prints the time of ``ArtifactStore.write_dataset`` (MCAP + columnar copy + manifest),
of ``load_dataset`` from the columnar copy (checksums of every file included; the path
later stages use) and of decoding the MCAP recording itself.

Run: ``.venv/bin/python scripts/bench_dataset_load.py [--rows 11500] [--repeat 5]``
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import pandas as pd

from himpc_cli.store import ArtifactStore
from himpc_cli.store.datasets import load_dataset


def synthetic_frame(n: int, n_motors: int = 5, seed: int = 0) -> pd.DataFrame:
    """A frame with the column contract of a collected dataset, random values."""
    rng = np.random.default_rng(seed)
    data: dict[str, object] = {
        "t": np.arange(n) * 0.02,
        "trajectory": (np.arange(n) * 3 // n).astype(np.int64),
    }
    split = np.full(n, "train", dtype=object)
    split[rng.permutation(n)[: int(round(0.3 * n))]] = "test"
    data["split"] = split
    for base in ("theta_cmd", "theta", "theta_dot", "tau", "tau_true"):
        for i in range(n_motors):
            data[f"{base}_{i}"] = rng.normal(size=n)
    for base in ("p_app", "p", "p_true"):
        for axis in "xyz":
            data[f"{base}_{axis}"] = rng.normal(scale=0.01, size=n)
    return pd.DataFrame(data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=11_500)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    frame = synthetic_frame(args.rows)
    with tempfile.TemporaryDirectory() as root:
        store = ArtifactStore(root)
        start = time.perf_counter()
        store.write_dataset("ds-bench", frame, {"source": "synthetic"})
        write_s = time.perf_counter() - start
        loads = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            loaded, _ = store.load_dataset("ds-bench")
            loads.append(time.perf_counter() - start)
        start = time.perf_counter()
        via_mcap, _ = load_dataset(store, "ds-bench", source="mcap")
        mcap_s = time.perf_counter() - start
    pd.testing.assert_frame_equal(loaded, frame, check_exact=True)
    pd.testing.assert_frame_equal(via_mcap, frame, check_exact=True)
    print(f"rows {args.rows}, columns {frame.shape[1]}")
    print(f"write_dataset            {write_s:7.3f} s")
    print(
        f"load_dataset (npz)       {min(loads) * 1e3:7.1f} ms best, "
        f"{np.median(loads) * 1e3:.1f} ms median of {args.repeat}"
    )
    print(f"load_dataset (mcap)      {mcap_s:7.3f} s")


if __name__ == "__main__":
    main()
