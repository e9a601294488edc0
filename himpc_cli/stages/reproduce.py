"""The ``reproduce`` stage: the whole study in one command.

collect → train-bnn → evaluate-model → track (every ``experiment.controllers`` ×
``experiment.tracks``) → compare. Every stage's config is composed from the same
``conf/`` tree with Hydra's compose API (inside the running Hydra app the global Hydra
instance is reused, never cleared; outside one a temporary one is initialised) from the
experiment's overrides plus the ids the previous stages produced (``dataset=``,
``model=``) and ``paths.root``; a track run gets ``experiment.track``, then
``controller=`` and ``path=``, then the path's ``path_overrides`` and the (path,
controller) pair's ``controller_overrides`` (e.g. per-path MPC weights), then
``model=``. Each composed config goes through the same schema and semantic checks as on
the command line; every step's config is checked this way before the first step runs
(``check_study``, placeholder ids). The stage functions are then called in this
process. Each stage reuses its artifact when one exists for the same config (content
ids), so a second ``reproduce`` recomputes nothing (evaluate-model re-derives its tables
but writes nothing new).

The terminal shows one progress bar for the whole study; each stage's own output goes to
``<results>/logs/NN-<stage>.log``. The results folder (``results_dir``, default
``<paths.root>/results/<experiment.name>``) receives a copy of the comparison artifact's
files and ``report.md``: the study's provenance and timings, then the comparison report
(tables and figures linked relatively). Its path is printed last; the comparison id is
returned.

Study seeds (``experiment.seeds``): with one seed S, ``seed=S`` is appended to the
overrides of collect, train-bnn and every track run, and the results go to
``<results>/seed-S``; with two or more, ``stages/reproduce_seeds.py`` runs one such study
per seed through the Hydra launcher and writes the cross-seed report in ``<results>``.
Every study writes ``study.json`` beside its report (experiment, seed, status, the
artifact ids, the job's wall time), which the cross-seed report reads.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from himpc_cli.comparison.gather import find_run_for_config
from himpc_cli.errors import UserError
from himpc_cli.report.tables import Table
from himpc_cli.stages.study_workers import run_in_worker, worker_count, worker_pool
from himpc_cli.store import ArtifactStore
from himpc_cli.store.faults import write_problem

REUSE_MARKERS = ("already exists", "reusing it", "reused (nothing computed)")


def compose_stage(config_name: str, overrides: list[str]) -> DictConfig:
    """The job config of ``conf/<config_name>.yaml`` with ``overrides``, checked like a
    command-line call (UserError naming the stage and field otherwise)."""
    from himpc_cli.hydra_bridge import check_job_config, compose_in_job

    try:
        cfg = compose_in_job(config_name, overrides)
    except UserError as exc:
        raise UserError(f"{config_name} {' '.join(overrides)}: {exc}") from None
    try:
        check_job_config(cfg)
    except UserError as exc:
        raise UserError(f"{config_name}: {exc}") from None
    return cfg


@dataclass
class Step:
    """One stage call of the study."""

    label: str
    stage: str
    overrides: list[str]
    result: str = ""
    seconds: float = 0.0
    reused: bool = False


def _call(stage: str, cfg: DictConfig, store: ArtifactStore) -> Any:
    from himpc_cli.hydra_bridge import load_target

    targets = {
        "collect": "himpc_cli.stages.collect:run_collect",
        "train_bnn": "himpc_cli.stages.train_bnn:run_train_bnn",
        "evaluate_model": "himpc_cli.stages.evaluate_model:run_evaluate_model",
        "track": "himpc_cli.stages.track:run_track",
        "compare": "himpc_cli.stages.compare:run_compare",
    }
    return load_target(targets[stage])(cfg, store)


def _printed_run(text: str, store: ArtifactStore) -> str | None:
    """The run id the track stage printed last (its log ``text``) if that run exists in
    ``store``: a run reused by its content identity whose stored ``config.yaml`` predates
    keys the config schema grew since (e.g. a solver key its controller does not use),
    so that no stored config equals the job's; None otherwise."""
    lines = text.strip().splitlines()
    last = lines[-1].strip() if lines else ""
    if last.startswith("run-") and store.exists("runs", last):
        return last
    return None


def execute_step(
    stage: str, overrides: list[str], cfg: DictConfig, store: ArtifactStore, log_path: Path
) -> Any:
    """Call ``stage`` on its composed ``cfg`` (of ``overrides``) with its output (stdout,
    stderr) in ``log_path``; returns the stage's result. A ``UserError`` is written to the
    log and re-raised."""
    with (
        open(log_path, "w", encoding="utf-8") as log,
        contextlib.redirect_stdout(log),
        contextlib.redirect_stderr(log),
    ):
        print(f"# himpc {stage.replace('_', '-')} {' '.join(overrides)}", flush=True)
        try:
            return _call(stage, cfg, store)
        except UserError as exc:
            print(f"error: {exc}", flush=True)
            raise


def _finish_step(
    step: Step, result: Any, cfg: DictConfig, store: ArtifactStore, log_path: Path
) -> None:
    """Record the call of ``step`` (log in ``log_path``): its result, whether it reused
    its artifact, and for a track run the run id (found by its config)."""
    text = log_path.read_text(encoding="utf-8", errors="replace")
    step.reused = any(marker in text for marker in REUSE_MARKERS)
    if step.stage != "track":
        step.result = str(result)
        return
    run_id = find_run_for_config(store, OmegaConf.to_container(cfg, resolve=True))
    if run_id is None:
        run_id = _printed_run(text, store)
    if run_id is None:
        raise UserError(
            f"{step.label}: finished but no run artifact matches its config (log: {log_path})"
        )
    step.result = run_id


def _run_step(step: Step, store: ArtifactStore, log_path: Path) -> Any:
    """Compose, check and run ``step`` in this process."""
    cfg = compose_stage(step.stage, step.overrides)
    start = time.perf_counter()
    try:
        result = execute_step(step.stage, step.overrides, cfg, store, log_path)
    except UserError as exc:
        raise UserError(f"{step.label}: {exc} (log: {log_path})") from None
    step.seconds = time.perf_counter() - start
    _finish_step(step, result, cfg, store, log_path)
    return result


def _in_multirun() -> bool:
    """Whether this study is one job of a Hydra multirun (e.g. one seed of a seed study)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def _run_side_by_side(
    steps: list[Step], store: ArtifactStore, logs: list[Path], workers: int, done: Any
) -> None:
    """Compose and check every step here, then run them in ``workers`` spawned worker
    processes (``study_workers``); ``done(step)`` is called as each finishes. The first
    failing step's ``UserError`` is raised once the running ones have finished."""
    from concurrent.futures import FIRST_COMPLETED, wait

    cfgs = [compose_stage(step.stage, step.overrides) for step in steps]
    with worker_pool(workers) as pool:
        pending = {
            pool.submit(
                run_in_worker, step.stage, step.overrides, cfg, str(store.root), str(log)
            ): index
            for index, (step, cfg, log) in enumerate(zip(steps, cfgs, logs, strict=True))
        }
        failure: UserError | None = None
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                index = pending.pop(future)
                step, log = steps[index], logs[index]
                try:
                    result, step.seconds = future.result()
                except UserError as exc:
                    failure = failure or UserError(f"{step.label}: {exc} (log: {log})")
                    for other in pending:
                        other.cancel()
                    continue
                _finish_step(step, result, cfgs[index], store, log)
                done(step)
    if failure is not None:
        raise failure


STUDY_FILE = "study.json"
"""The study's record beside its report (read by the cross-seed report)."""


def study_seed(exp: Any) -> int | None:
    """The one study seed of ``exp`` (None: ``experiment.seeds`` null); a list of two or
    more seeds is a multi-seed study (``stages/reproduce_seeds.py``), not one seed."""
    seeds = exp.get("seeds") if hasattr(exp, "get") else getattr(exp, "seeds", None)
    if seeds is None:
        return None
    if len(seeds) != 1:
        raise ValueError(f"study_seed: {len(seeds)} seeds; one study has one")
    return int(seeds[0])


def seed_overrides(seed: int | None) -> list[str]:
    """``[seed=S]`` for a study seed, appended last so it wins; [] for None."""
    return [] if seed is None else [f"seed={seed}"]


def track_overrides(
    exp: Any,
    path: str,
    controller: str,
    model: str,
    seed: int | None = None,
    variant: Sequence[str] = (),
) -> list[str]:
    """The overrides of one study track run (``exp``: the experiment config), in order:
    ``experiment.track``, ``controller=``, ``path=``, the path's ``path_overrides``, the
    (path, controller) pair's ``controller_overrides``, an ablation ``variant``'s
    overrides, ``model=``, the study ``seed=`` (later ones win)."""
    per_path = list((exp.path_overrides or {}).get(path) or [])
    per_pair = list(((exp.controller_overrides or {}).get(path) or {}).get(controller) or [])
    return [
        *exp.track,
        f"controller={controller}",
        f"path={path}",
        *per_path,
        *per_pair,
        *variant,
        f"model={model}",
        *seed_overrides(seed),
    ]


PLACEHOLDER_DATASET = "ds-000000000000"
PLACEHOLDER_MODEL = "md-000000000000"
"""Stand-ins for the ids the study makes on its way, in ``check_study``."""


def check_study(
    exp: Any,
    root: list[str],
    seed: int | None = None,
    variant: Sequence[str] = (),
    shared: bool = True,
) -> None:
    """Compose and check every step's config of the study ``exp`` (at study ``seed``,
    its track runs with an ablation ``variant``'s overrides) up front (the dataset and
    model it makes on the way are placeholders), so a config error, e.g. a YAML error in
    a user's path file, stops the study before its first step runs or stores anything;
    ``shared`` false: the track runs only (collect, train-bnn and evaluate-model checked
    once for all variants). Raises ``UserError`` naming the stage (``compose_stage``)."""
    seeded = seed_overrides(seed)
    if shared:
        compose_stage("collect", [*exp.collect, *seeded, *root])
        compose_stage(
            "train_bnn", [*exp.train_bnn, f"dataset={PLACEHOLDER_DATASET}", *seeded, *root]
        )
        compose_stage("evaluate_model", [*exp.evaluate_model, f"model={PLACEHOLDER_MODEL}", *root])
    for path in exp.tracks:
        for controller in exp.controllers:
            overrides = track_overrides(
                exp, str(path), str(controller), PLACEHOLDER_MODEL, seed, variant
            )
            compose_stage("track", [*overrides, *root])


def results_folder(cfg: DictConfig, store: ArtifactStore) -> Path:
    """The study's results folder: ``results_dir`` (default
    ``<paths.root>/results/<experiment.name>``), its ``seed-S`` subfolder for one study
    seed S."""
    exp = cfg.experiment
    base = Path(str(cfg.results_dir)) if cfg.results_dir else store.root / "results" / str(exp.name)
    seeds = exp.get("seeds")
    return base / f"seed-{int(seeds[0])}" if seeds is not None and len(seeds) == 1 else base


def write_study_file(results: Path, record: dict[str, Any]) -> None:
    """``<results>/study.json`` (``record``: experiment, seed, status, ids, wall time)."""
    target = results / STUDY_FILE
    target.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n", encoding="utf-8")


def _study_table(steps: list[Step]) -> Table:
    table = Table("Study steps", ["step", "artifact", "wall time (s)", "reused"], digits=1)
    for step in steps:
        table.rows.append([step.label, step.result, step.seconds, "yes" if step.reused else "no"])
    return table


def run_reproduce(cfg: DictConfig, store: ArtifactStore | None = None) -> str:
    """Run the study of ``cfg.experiment``; returns the comparison id (prints the results
    folder last)."""
    exp = cfg.experiment
    if exp.get("seeds") is not None and len(exp.seeds) > 1:
        from himpc_cli.stages.reproduce_seeds import run_seed_study

        return run_seed_study(cfg, store)
    if exp.get("variants"):
        from himpc_cli.stages.reproduce_ablation import run_ablation_study

        return run_ablation_study(cfg, store)
    job_started = time.perf_counter()
    store = store or ArtifactStore(cfg.paths.root)
    seed = study_seed(exp)
    root = [f"paths.root={store.root}"]
    results = results_folder(cfg, store)
    logs = results / "logs"
    check_study(exp, root, seed)
    store.check_root()
    problem = write_problem(logs)
    if problem is not None:
        raise UserError(f"results_dir: cannot write the study's results: {problem}")
    logs.mkdir(parents=True, exist_ok=True)
    (results / STUDY_FILE).unlink(missing_ok=True)
    record: dict[str, Any] = {"experiment": str(exp.name), "seed": seed, "store": str(store.root)}
    try:
        cmp_id = _run_study(cfg, store, exp, seed, root, results, record)
    except UserError as exc:
        write_study_file(
            results,
            {
                **record,
                "status": "failed",
                "message": str(exc),
                "wall_time_s": time.perf_counter() - job_started,
            },
        )
        raise
    write_study_file(
        results,
        {
            **record,
            "status": "ok",
            "comparison": cmp_id,
            "wall_time_s": time.perf_counter() - job_started,
        },
    )
    return cmp_id


def _run_study(
    cfg: DictConfig,
    store: ArtifactStore,
    exp: Any,
    seed: int | None,
    root: list[str],
    results: Path,
    record: dict[str, Any],
    variant: Sequence[str] = (),
    made: dict[str, str] | None = None,
    command: str | None = None,
) -> str:
    """The steps of one study and its report in ``results``; fills ``record`` with the
    ids made on the way; returns the comparison id. An ablation variant: its track
    overrides ``variant``, the dataset, model and evaluation ids ``made`` by an earlier
    variant (their steps skipped), the report's ``command``."""
    logs = results / "logs"
    console = Console(file=sys.stdout)
    tracks = [(path, controller) for path in exp.tracks for controller in exp.controllers]
    n_steps = (1 if made else 4) + len(tracks)
    steps: list[Step] = []
    started = time.perf_counter()
    progress = Progress(
        TextColumn("[bold]reproduce[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        redirect_stdout=False,
        redirect_stderr=False,
        disable=not console.is_terminal,
    )
    with progress:
        task = progress.add_task(f"experiment {exp.name}", total=n_steps)

        def announce(step: Step, number: int) -> None:
            progress.advance(task)
            console.print(
                f"[{number}/{n_steps}] {step.label}: {step.result} "
                f"({step.seconds:.1f} s{', reused' if step.reused else ''})",
                highlight=False,
            )

        def log_of(number: int, label: str) -> Path:
            return logs / f"{number:02d}-{label.replace(' ', '_')}.log"

        def run(label: str, stage: str, overrides: list[str]) -> Any:
            step = Step(label, stage, [*overrides, *root])
            progress.update(task, description=label)
            number = len(steps) + 1
            result = _run_step(step, store, log_of(number, label))
            steps.append(step)
            announce(step, number)
            return result

        seeded = seed_overrides(seed)
        if made:
            record.update({key: made[key] for key in ("dataset", "model", "evaluation")})
            model = made["model"]
        else:
            dataset = run("collect", "collect", [*exp.collect, *seeded])
            record["dataset"] = str(dataset)
            model = run("train-bnn", "train_bnn", [*exp.train_bnn, f"dataset={dataset}", *seeded])
            record["model"] = str(model)
        # every call from here to compare needs only the model: side by side in workers
        calls = (
            []
            if made
            else [("evaluate-model", "evaluate_model", [*exp.evaluate_model, f"model={model}"])]
        )
        calls += [
            (
                f"track {controller} {path}",
                "track",
                track_overrides(exp, str(path), str(controller), str(model), seed, variant),
            )
            for path, controller in tracks
        ]
        workers = worker_count(int(cfg.get("workers", 0)), len(calls), _in_multirun())
        if workers == 1:
            for label, stage, overrides in calls:
                run(label, stage, overrides)
        else:
            first = len(steps) + 1
            side = [Step(label, stage, [*overrides, *root]) for label, stage, overrides in calls]
            progress.update(task, description=f"{len(side)} calls in {workers} workers")
            _run_side_by_side(
                side,
                store,
                [log_of(first + i, step.label) for i, step in enumerate(side)],
                workers,
                lambda step: announce(step, first + side.index(step)),
            )
            steps.extend(side)
        if not made:
            record["evaluation"] = steps[2].result
        tracked = steps[-len(tracks) :] if tracks else []
        run_ids = [step.result for step in tracked]
        record["runs"] = {
            f"{controller} {path}": step.result
            for (path, controller), step in zip(tracks, tracked, strict=True)
        }
        cmp_id = run("compare", "compare", [f"runs=[{','.join(run_ids)}]"])
    total = time.perf_counter() - started
    manifest = store.verify("comparisons", str(cmp_id))
    files = {
        name: store.read_file("comparisons", str(cmp_id), name, manifest)
        for name in sorted(manifest["files"])
    }
    for name, data in files.items():
        target = results / name
        if target.exists():
            target.chmod(0o644)
        target.write_bytes(data)
        target.chmod(0o644)
    body = files["report.md"].decode("utf-8")
    title, _, rest = body.partition("\n")
    command = command or f"himpc reproduce experiment={exp.name}" + (
        "" if seed is None else f" experiment.seeds=[{seed}]"
    )
    preamble = "\n".join(
        [
            f"Study `{exp.name}`{'' if seed is None else f' at seed {seed}'} reproduced with "
            f"`{command}` in "
            f"{total:.1f} s (artifact store `{store.root}`; comparison artifact `{cmp_id}`). "
            "Stage logs: [logs/](logs/).",
            "",
            _study_table(steps).to_markdown(),
        ]
    )
    (results / "report.md").write_text(f"{title}\n\n{preamble}\n{rest}", encoding="utf-8")
    console.print(
        f"study {exp.name}{'' if seed is None else f' seed {seed}'}: "
        f"{len(steps)} steps in {total:.1f} s; "
        f"comparison {cmp_id}"
    )
    console.print("report:", highlight=False)
    print(results / "report.md")
    return str(cmp_id)
