"""Stage calls of a study side by side in worker processes (``reproduce workers=...``).

After train-bnn every remaining call but compare (evaluate-model and every track run)
needs only the model, so ``stages/reproduce.py`` hands them to a pool of worker
processes. A worker gets the call's composed, checked config (the parent composes it, so
the user's config folders apply) and runs the stage function with its output in the
call's log file, exactly as the parent would run it; artifacts are content-addressed, so
the ids are the ones of a study run one call after another.

The workers are started with ``spawn`` (a fresh interpreter: no state of the parent's
torch / OpenMP thread pools is inherited, which ``fork`` would not guarantee) and each
uses ``cpus // workers`` (at least one) BLAS / OpenMP / torch threads, so the workers do
not oversubscribe the machine's cores.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
"""Thread-count variables set in every worker before it imports numpy or torch."""


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover  (no affinity API: macOS, Windows)
        return max(1, os.cpu_count() or 1)


def worker_count(requested: int, n_calls: int, in_multirun: bool) -> int:
    """Worker processes for ``n_calls`` independent calls: ``requested`` (0: one per CPU;
    1 inside a multirun job, whose jobs already run side by side), at most ``n_calls``;
    1 means the calls run one after another in this process."""
    if requested == 0:
        requested = 1 if in_multirun else available_cpus()
    return max(1, min(requested, n_calls))


def _init_worker(threads: int) -> None:
    for name in THREAD_VARIABLES:
        os.environ[name] = str(threads)


@contextlib.contextmanager
def worker_pool(workers: int) -> Iterator[Executor]:
    """A pool of ``workers`` spawned processes, each limited to ``cpus // workers``
    threads (at least one); shut down (waiting for running calls) on exit."""
    threads = max(1, available_cpus() // workers)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_init_worker, initargs=(threads,)
    ) as pool:
        yield pool


def run_in_worker(
    stage: str, overrides: list[str], cfg: DictConfig, root: str, log_path: str
) -> tuple[Any, float]:
    """Run one stage call in a worker: ``stage`` on ``cfg`` against the store at
    ``root``, its output in ``log_path``; returns (the stage's result, wall time [s])."""
    import himpc_cli.config.schema  # noqa: F401  (the config types and resolvers)
    from himpc_cli.stages.reproduce import execute_step
    from himpc_cli.store import ArtifactStore

    start = time.perf_counter()
    result = execute_step(stage, overrides, cfg, ArtifactStore(root), Path(log_path))
    return result, time.perf_counter() - start
