"""An ablation study of ``himpc reproduce``: one study per variant (``experiment.variants``).

A variant is a named set of extra ``track`` overrides (e.g. one default beyond the paper
switched back to the paper's choice). Every variant tracks the experiment's paths with
its controllers (``experiment.variant_controllers`` or ``experiment.controllers``) on the
same dataset and model: the first variant runs collect, train-bnn and evaluate-model, the
others reuse their ids. Each variant's study (``stages/reproduce.py``) writes its report,
the comparison's files and ``study.json`` in ``<results>/<variant>``; the table across
the variants (``comparison/ablation.py``) goes to ``<results>``: ``report.md``, the runs
and the claims tables as CSV and Markdown, printed at the end. Every variant's configs are
composed and checked before the first step runs (a bad override or variant name: exit 2,
nothing stored). A variant whose study fails is recorded as failed and left out of the
tables; the others run, and the command then fails (exit 2) after writing the report.
Variants left out by ``experiment.only_variants`` are listed in it as not run.
"""

from __future__ import annotations

import time
from typing import Any

from omegaconf import DictConfig, OmegaConf

from himpc_cli.comparison import ablation
from himpc_cli.errors import UserError
from himpc_cli.store import ArtifactStore
from himpc_cli.store.faults import write_problem


def variant_names(exp: Any) -> list[str]:
    """The variants to run, in order: ``experiment.only_variants`` or every variant."""
    variants = dict(exp.variants or {})
    only = exp.get("only_variants") if hasattr(exp, "get") else exp.only_variants
    names = [str(n) for n in (only if only is not None else variants)]
    unknown = [n for n in names if n not in variants]
    if unknown:
        raise UserError(
            f"experiment.only_variants: {unknown[0]!r} is not a variant "
            f"(known: {', '.join(variants) or 'none'})"
        )
    return names


def variant_overrides(exp: Any, name: str) -> list[str]:
    """The extra track overrides of variant ``name``."""
    return [str(o) for o in (exp.variants[name] or [])]


def variant_experiment(exp: Any, name: str) -> DictConfig:
    """``exp`` as the study of variant ``name``: its controllers, no variants."""
    data = OmegaConf.to_container(exp, resolve=True)
    assert isinstance(data, dict)
    controllers = (data.get("variant_controllers") or {}).get(name)
    if controllers:
        data["controllers"] = list(controllers)
    data["variants"], data["variant_controllers"], data["only_variants"] = {}, {}, None
    return OmegaConf.create(data)


def variant_command(exp: Any, name: str) -> str:
    """The command line that reproduces variant ``name`` alone."""
    seeds = exp.get("seeds")
    seeded = "" if seeds is None else f" experiment.seeds=[{int(seeds[0])}]"
    return f"himpc reproduce experiment={exp.name}{seeded} experiment.only_variants=[{name}]"


def check_ablation(exp: Any, names: list[str], root: list[str], seed: int | None) -> None:
    """Compose and check every variant's study configs (``check_study``): the shared
    stages once, every variant's track runs."""
    from himpc_cli.stages.reproduce import check_study

    for i, name in enumerate(names):
        try:
            check_study(
                variant_experiment(exp, name),
                root,
                seed,
                variant_overrides(exp, name),
                shared=i == 0,
            )
        except UserError as exc:
            raise UserError(f"experiment.variants.{name}: {exc}") from None


def run_ablation_study(cfg: DictConfig, store: ArtifactStore | None = None) -> str:
    """Run every variant's study of ``cfg.experiment``, then the ablation report in the
    results folder (printed); returns the variants' comparison ids, comma-separated.
    Raises ``UserError`` (after the report is written) if a variant's study failed."""
    from himpc_cli.stages.reproduce import (
        STUDY_FILE,
        _run_study,
        results_folder,
        study_seed,
        write_study_file,
    )
    from himpc_cli.stages.reproduce_seeds import read_study_file

    store = store or ArtifactStore(cfg.paths.root)
    exp = cfg.experiment
    names = variant_names(exp)
    seed = study_seed(exp)
    root = [f"paths.root={store.root}"]
    results = results_folder(cfg, store)
    check_ablation(exp, names, root, seed)
    store.check_root()
    problem = write_problem(results / "logs")
    if problem is not None:
        raise UserError(f"results_dir: cannot write the study's results: {problem}")
    for name in names:  # a previous study's record must not pass for this one's
        (results / name / STUDY_FILE).unlink(missing_ok=True)
    print(f"study {exp.name}: {len(names)} variants ({', '.join(names)})", flush=True)
    started = time.perf_counter()
    made: dict[str, str] | None = None
    for name in names:
        print(f"variant {name}: {' '.join(variant_overrides(exp, name)) or '(defaults)'}")
        folder = results / name
        (folder / "logs").mkdir(parents=True, exist_ok=True)
        record: dict[str, Any] = {
            "experiment": str(exp.name),
            "variant": name,
            "overrides": variant_overrides(exp, name),
            "seed": seed,
            "store": str(store.root),
        }
        job_started = time.perf_counter()
        try:
            cmp_id = _run_study(
                cfg,
                store,
                variant_experiment(exp, name),
                seed,
                root,
                folder,
                record,
                variant_overrides(exp, name),
                made,
                variant_command(exp, name),
            )
        except UserError as exc:
            print(f"variant {name} failed: {exc}", flush=True)
            write_study_file(
                folder,
                {
                    **record,
                    "status": "failed",
                    "message": str(exc),
                    "wall_time_s": time.perf_counter() - job_started,
                },
            )
            continue
        write_study_file(
            folder,
            {
                **record,
                "status": "ok",
                "comparison": cmp_id,
                "wall_time_s": time.perf_counter() - job_started,
            },
        )
        if made is None:
            made = {key: str(record[key]) for key in ("dataset", "model", "evaluation")}
    study_seconds = time.perf_counter() - started
    outcomes = [
        ablation.load_variant(
            store, name, variant_overrides(exp, name), read_study_file(results / name / STUDY_FILE)
        )
        for name in names
    ] + [
        ablation.VariantResult(name, variant_overrides(exp, name), ablation.NOT_RUN)
        for name in exp.variants
        if name not in names
    ]
    command = f"himpc reproduce experiment={exp.name}" + (
        "" if seed is None else f" experiment.seeds=[{seed}]"
    )
    files = ablation.report_files(str(exp.name), outcomes, study_seconds, command, str(store.root))
    for file_name, data in files.items():
        (results / file_name).write_bytes(data)
    print(files[ablation.SUMMARY_FILE].decode("utf-8"), flush=True)
    failed = [o for o in outcomes if o.status == "failed"]
    print(
        f"study {exp.name}: {len(names) - len(failed)} of {len(names)} variants completed in "
        f"{study_seconds:.1f} s",
        flush=True,
    )
    print("report:")
    print(results / "report.md", flush=True)
    if failed:
        raise UserError(
            f"variant{'s' if len(failed) > 1 else ''} "
            f"{', '.join(o.name for o in failed)} failed: "
            + "; ".join(o.message for o in failed)
            + f" (the report of the others: {results / 'report.md'})"
        )
    return ",".join(str(o.comparison) for o in outcomes)
