"""A multi-seed study: ``himpc reproduce experiment.seeds=[0,1,...]`` (or
``experiment=seeds``) runs one study per seed through a Hydra multirun and then writes the
report across the seeds.

The study runs ``python -m himpc_cli.cli reproduce --multirun <the user's overrides>
experiment.seeds=[0],[1],... <the user's hydra overrides>`` in a subprocess: each job is
one ordinary ``reproduce`` at one seed (``stages/reproduce.py``: ``seed=S`` appended to
collect, train-bnn and every track run; results in ``<results>/seed-S``, with its
``study.json``), so the artifacts are reused as in any study and the same code runs on
every Hydra launcher: the user's ``hydra/launcher=...`` (basic: one after another;
``submitit_slurm``: one SLURM job per seed), by default ``joblib`` with
``DEFAULT_JOBS`` jobs side by side (each job then uses one BLAS/OpenMP/torch thread,
``ONE_THREAD``, so two jobs do not oversubscribe two cores). The subprocess's output is
shown and kept in ``<results>/logs/seeds.log``.

The report across the seeds (``comparison/seeds.py``) is read from every seed's
``study.json`` and comparison artifact. A seed whose job failed is named in it and left
out of its tables; the others complete, and the command then fails (exit 2) after writing
the report. The report path is printed last.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from himpc_cli.comparison import seeds as across
from himpc_cli.errors import UserError
from himpc_cli.store import ArtifactStore
from himpc_cli.store.faults import write_problem

DEFAULT_LAUNCHER = "joblib"
DEFAULT_JOBS = 2
"""Seed studies side by side with the default launcher (``hydra.launcher.n_jobs``)."""
ONE_THREAD = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")
"""Thread variables set to 1 for the jobs of a joblib launch (torch reads
``OMP_NUM_THREADS`` at start)."""
DROPPED_HYDRA_KEYS = ("hydra.mode", "hydra.run.dir", "hydra.job.chdir")
"""Hydra overrides of the single run that do not carry over to the seeds' multirun."""


def _key(override: str) -> str:
    return override.lstrip("+~").split("=", 1)[0].strip()


def job_overrides() -> tuple[list[str], list[str]]:
    """(task overrides, hydra overrides) of the running Hydra job.

    Raises ``UserError`` outside a Hydra job: a multi-seed study is launched from the
    command line (``himpc reproduce``), whose overrides its seed jobs repeat."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        raise UserError(
            "experiment.seeds: a study of two or more seeds runs from the "
            "command line (himpc reproduce experiment.seeds=[...])"
        )
    runtime = HydraConfig.get()
    return list(runtime.overrides.task), list(runtime.overrides.hydra)


def sweep_command(
    task: list[str], hydra: list[str], seeds: list[int], store_root: str
) -> tuple[list[str], str]:
    """(argv of the seeds' multirun, launcher name) from the study's own ``task`` and
    ``hydra`` overrides: ``experiment.seeds`` swept one seed per job, the user's launcher
    (default ``DEFAULT_LAUNCHER`` with ``DEFAULT_JOBS`` jobs), ``paths.root`` fixed."""
    task = [o for o in task if _key(o) not in ("experiment.seeds", "paths.root")]
    hydra = [o for o in hydra if _key(o) not in DROPPED_HYDRA_KEYS]
    launcher = next((o.split("=", 1)[1] for o in hydra if _key(o) == "hydra/launcher"), None)
    if launcher is None:
        launcher = DEFAULT_LAUNCHER
        hydra = [*hydra, f"hydra/launcher={DEFAULT_LAUNCHER}"]
        if not any(_key(o) == "hydra.launcher.n_jobs" for o in hydra):
            hydra.append(f"hydra.launcher.n_jobs={min(DEFAULT_JOBS, len(seeds))}")
    sweep = "experiment.seeds=" + ",".join(f"[{s}]" for s in seeds)
    argv = [
        sys.executable,
        "-m",
        "himpc_cli.cli",
        "reproduce",
        "--multirun",
        *task,
        f"paths.root={store_root}",
        sweep,
        *hydra,
    ]
    return argv, launcher


def job_environment(launcher: str) -> dict[str, str]:
    """The seeds' multirun's environment: this one, with ``ONE_THREAD`` at 1 for joblib
    (its jobs share this machine's cores)."""
    env = dict(os.environ)
    if launcher == "joblib":
        env.update({name: "1" for name in ONE_THREAD})
    return env


def _launch(argv: list[str], env: dict[str, str], log_path: Path) -> int:
    """Run ``argv``, its output shown and written to ``log_path``; its exit code."""
    with open(log_path, "w", encoding="utf-8") as log:
        log.write("# " + " ".join(argv) + "\n")
        process = subprocess.Popen(
            argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
        )
        try:
            assert process.stdout is not None
            for line in process.stdout:
                log.write(line)
                log.flush()
                sys.stdout.write(line)
                sys.stdout.flush()
            return process.wait()
        except BaseException:
            process.terminate()
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
            raise


def read_study_file(path: Path) -> dict[str, Any] | None:
    """A seed's ``study.json`` (None if missing or unreadable)."""
    import json

    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def run_seed_study(cfg: DictConfig, store: ArtifactStore | None = None) -> str:
    """Run the study of ``cfg.experiment`` at each of its ``seeds`` (two or more) through
    the Hydra launcher, then write the report across the seeds in the results folder;
    returns the seeds' comparison ids, comma-separated. Raises ``UserError`` (after the
    report is written) if a seed's study failed."""
    from himpc_cli.stages.reproduce import check_study, results_folder

    store = store or ArtifactStore(cfg.paths.root)
    exp = cfg.experiment
    seeds = [int(s) for s in exp.seeds]
    task, hydra = job_overrides()
    check_study(exp, [f"paths.root={store.root}"], seeds[0])
    store.check_root()
    results = results_folder(cfg, store)
    logs = results / "logs"
    problem = write_problem(logs)
    if problem is not None:
        raise UserError(f"results_dir: cannot write the study's results: {problem}")
    logs.mkdir(parents=True, exist_ok=True)
    for seed in seeds:  # a previous study's record must not pass for this one's
        (results / f"seed-{seed}" / "study.json").unlink(missing_ok=True)
    argv, launcher = sweep_command(task, hydra, seeds, str(store.root))
    print(
        f"study {exp.name}: {len(seeds)} seeds ({', '.join(map(str, seeds))}) through "
        f"hydra/launcher={launcher}",
        flush=True,
    )
    started = time.perf_counter()
    code = _launch(argv, job_environment(launcher), logs / "seeds.log")
    study_seconds = time.perf_counter() - started
    outcomes = [
        across.load_seed(store, seed, read_study_file(results / f"seed-{seed}" / "study.json"))
        for seed in seeds
    ]
    command = "himpc reproduce " + " ".join(
        [o for o in task if _key(o) != "experiment.seeds"]
        + [f"experiment.seeds=[{','.join(map(str, seeds))}]"]
    )
    files = across.report_files(
        str(exp.name), outcomes, study_seconds, command, launcher, str(store.root)
    )
    for name, data in files.items():
        (results / name).write_bytes(data)
    failed = [o for o in outcomes if not o.ok]
    total = sum(o.wall_time_s or 0.0 for o in outcomes)
    print(
        f"study {exp.name}: {len(seeds) - len(failed)} of {len(seeds)} seeds completed in "
        f"{study_seconds:.1f} s (sum of the job times {total:.1f} s)",
        flush=True,
    )
    print("report:")
    print(results / "report.md", flush=True)
    if failed:
        raise UserError(
            f"seed{'s' if len(failed) > 1 else ''} "
            f"{', '.join(str(o.seed) for o in failed)} failed: "
            + "; ".join(o.message for o in failed)
            + f" (the report of the others: {results / 'report.md'})"
        )
    if code != 0:
        raise UserError(f"the seeds' multirun exited with {code} (log: {logs / 'seeds.log'})")
    return ",".join(str(o.comparison) for o in outcomes)
