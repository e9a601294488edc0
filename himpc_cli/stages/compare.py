"""The ``compare`` stage: the paper's tables and figures from stored track runs.

Gathers runs (``runs=[id,...]``; ``sweep_dir=<a track sweep's folder>``; default: the
latest run per controller × path × backend of the newest run's model, see
``comparison/gather.py``), checks they are of one robot, finds each model's evaluation
artifact (running ``evaluate-model`` when it is missing and ``evaluate_missing``), and
writes the immutable artifact ``<paths.root>/comparisons/cmp-<id>/`` (id from the run and
evaluation ids) with:

* ``table_I_kinematic``, ``table_I_dynamic``, ``table_II_a``, ``table_II_b``,
  ``other_paths`` (runs on a polygon, lemniscate or waypoints path, never in Table II),
  ``solver_status``, ``fig4_uncertainty``, ``table_V``, ``trends`` — each ``.csv`` (ours
  and ``*_paper`` columns), ``.md`` and ``.tex`` (cells ``ours (paper)``), and printed;
* ``fig3_paths``, ``fig4_uncertainty``, ``fig7_errors_<path>``, each ``.png`` (300 dpi)
  and ``.pdf``;
* ``report.md`` (tables and figures embedded with relative links) and
  ``comparison.json`` (the runs and their roles).

Every file is a function of the artifacts only: running ``compare`` again on the same
runs gives byte-identical tables. Bad input: no runs, runs of mixed robots → error; one
unreadable or corrupted run among several → a warning naming it, tables from the rest.
Prints the comparison id last and returns it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure
from omegaconf import DictConfig, OmegaConf
from rich.console import Console
from rich.markup import escape

from himpc_cli.comparison.figures import fig3_figure, fig4_figure, fig7_figure
from himpc_cli.comparison.gather import (
    RunInfo,
    check_runs,
    gather_ids,
    gather_latest,
    gather_sweep,
)
from himpc_cli.comparison.other import other_paths_table
from himpc_cli.comparison.real import (
    REAL_FORMAT,
    REAL_NOTE,
    fig6_figure,
    is_real,
    real_weights_notes,
    table_iii,
    table_iv,
)
from himpc_cli.comparison.report import report_markdown
from himpc_cli.comparison.tables import (
    PairedTable,
    fig4_table,
    solver_table,
    table_i,
    table_ii,
    table_v,
    trends_table,
)
from himpc_cli.errors import UserError
from himpc_cli.report.png import figure_files
from himpc_cli.store import ArtifactStore, content_id
from himpc_cli.store.lineage import check_use

KIND = "comparisons"
ROLE_ORDER = {"circle": 0, "square": 1, "circle10": 2}
CONTROLLER_ORDER = {"primary": 0, "himpc": 1, "pinv": 2}
FORMAT_VERSION = 3
"""Part of the comparison id: bump when the tables' layout changes."""


def comparison_id(content: Any) -> str:
    """``cmp-<12 hex>`` of the comparison's inputs."""
    return "cmp-" + content_id(KIND, content).split("-", 1)[1]


def _evaluation(
    store: ArtifactStore, model: str, dataset: str, evaluate_missing: bool
) -> tuple[str, dict[str, Any]] | None:
    """(id, metrics) of the newest evaluation of ``model`` on its training ``dataset``."""
    found = [
        m
        for m in store.list("evaluations")
        if "error" not in m
        and (m.get("lineage") or {}).get("model") == model
        and (m.get("lineage") or {}).get("dataset") == dataset
    ]
    if not found and evaluate_missing and store.exists("models", model):
        from himpc_cli.stages.evaluate_model import run_evaluate_model

        cfg = OmegaConf.create(
            {"model": model, "dataset": None, "paths": {"root": str(store.root)}}
        )
        run_evaluate_model(cfg, store)
        return _evaluation(store, model, dataset, evaluate_missing=False)
    if not found:
        return None
    eval_id = str(found[-1]["id"])
    manifest = store.verify("evaluations", eval_id)
    check_use(store, "evaluations", manifest)
    try:
        metrics = json.loads(store.read_file("evaluations", eval_id, "metrics.json", manifest))
    except (OSError, ValueError) as exc:
        raise UserError(f"evaluation {eval_id}: unreadable metrics.json: {exc}") from None
    return eval_id, metrics


def _model_tables(
    evaluations: dict[str, tuple[str, dict[str, Any]] | None], table_fn: Any
) -> list[tuple[str, PairedTable]]:
    """(stem, table) of each model's evaluation tables (``table_fn(metrics, model)``: Table
    I or III), the stems suffixed with the model id when there are several models."""
    tables: list[tuple[str, PairedTable]] = []
    for model, evaluation in sorted(evaluations.items()):
        if evaluation is not None:
            stems = table_fn(evaluation[1], model)
            if len(evaluations) > 1:
                stems = [(f"{stem}_{model}", t) for stem, t in stems]
            tables += stems
    return tables


def build_real(
    runs: list[RunInfo],
    evaluations: dict[str, tuple[str, dict[str, Any]] | None],
    title: str = "Comparison with the paper: real robot (Section IV-B)",
) -> tuple[dict[str, bytes], list[PairedTable]]:
    """The Section IV-B layout (runs of a real-robot configuration): Tables III, IV, V,
    the solver status, Figs. 6 and 7 (``comparison/real.py``)."""
    tables = _model_tables(evaluations, table_iii)
    iv = table_iv(runs)
    if iv is not None:
        tables += [("table_IV_a", iv[0]), ("table_IV_b", iv[1])]
    for stem, table in (
        ("table_V", table_v(runs, caveat=REAL_NOTE, real=True)),
        ("solver_status", solver_table(runs)),
    ):
        if table is not None:
            tables.append((stem, table))
    files: dict[str, bytes] = {}
    for stem, table in tables:
        files.update(table.files(stem))
    figures = {"fig6_paths": fig6_figure(runs)}
    for role in ("circle", "square"):
        figures[f"fig7_errors_{role}"] = fig7_figure(runs, role)
    names = _write_figures(figures, files)
    files["report.md"] = report_markdown(
        title, runs, tables, names, note=REAL_NOTE, weights=real_weights_notes(runs)
    ).encode()
    files["comparison.json"] = _summary(runs, evaluations, tables, names, "real")
    return files, [t for _, t in tables]


def _write_figures(figures: dict[str, Figure | None], files: dict[str, bytes]) -> list[str]:
    """Each figure (by file stem; None: left out) into ``files`` as PNG and PDF; returns
    the PNG names (the report shows those and links the PDF beside each)."""
    names = []
    for stem, fig in figures.items():
        written = figure_files(stem, fig)
        files.update(written)
        names += [name for name in written if name.endswith(".png")]
    return names


def _summary(
    runs: list[RunInfo],
    evaluations: dict[str, tuple[str, dict[str, Any]] | None],
    tables: list[tuple[str, PairedTable]],
    names: list[str],
    layout: str,
) -> bytes:
    summary = {
        "runs": [
            {
                "id": r.run_id,
                "controller": r.controller,
                "controller_key": r.key,
                "flags": r.flags(),
                "role": r.role,
                "path": r.path,
                "model": r.model,
                "dataset": r.dataset,
                "robot": r.robot,
            }
            for r in runs
        ],
        "evaluations": {m: (e[0] if e else None) for m, e in sorted(evaluations.items())},
        "tables": [stem for stem, _ in tables],
        "figures": names,
    }
    if layout != "simulation":
        summary["layout"] = layout
    return (json.dumps(summary, indent=2, sort_keys=True) + "\n").encode()


def build(
    runs: list[RunInfo],
    evaluations: dict[str, tuple[str, dict[str, Any]] | None],
    title: str = "Comparison with the paper",
) -> tuple[dict[str, bytes], list[PairedTable]]:
    """Every file of the comparison and the tables (in print order)."""
    if is_real(runs):
        return build_real(runs, evaluations)
    tables = _model_tables(evaluations, table_i)
    ii = table_ii(runs)
    if ii is not None:
        tables += [("table_II_a", ii[0]), ("table_II_b", ii[1])]
    other = other_paths_table(runs)  # polygon, lemniscate, waypoints: not Table II
    if other is not None:
        tables.append(("other_paths", other))
    for stem, table in (
        ("solver_status", solver_table(runs)),
        ("fig4_uncertainty", fig4_table(runs)),
        ("table_V", table_v(runs)),
        ("trends", trends_table(runs)),
    ):
        if table is not None:
            tables.append((stem, table))
    files: dict[str, bytes] = {}
    for stem, table in tables:
        files.update(table.files(stem))
    figures = {"fig3_paths": fig3_figure(runs), "fig4_uncertainty": fig4_figure(runs)}
    for role in ("circle", "square", "circle10"):
        figures[f"fig7_errors_{role}"] = fig7_figure(runs, role)
    names = _write_figures(figures, files)
    files["report.md"] = report_markdown(title, runs, tables, names).encode()
    files["comparison.json"] = _summary(runs, evaluations, tables, names, "simulation")
    return files, [t for _, t in tables]


def gather(
    cfg: DictConfig, store: ArtifactStore, warnings: list[str]
) -> tuple[list[RunInfo], ArtifactStore]:
    """The runs ``cfg`` selects (and the store they are in)."""
    refs = [str(r) for r in (cfg.runs or [])]
    if refs and cfg.sweep_dir:
        raise UserError("give runs=[...] or sweep_dir=..., not both")
    if cfg.sweep_dir:
        runs, store = gather_sweep(Path(str(cfg.sweep_dir)), warnings)
    elif refs:
        runs = gather_ids(store, refs, warnings, strict=bool(cfg.strict))
    else:
        runs = gather_latest(store, warnings, str(cfg.model) if cfg.model else None)
    if cfg.strict and warnings:
        raise UserError(warnings[0])
    check_runs(runs)
    runs.sort(
        key=lambda r: (
            ROLE_ORDER.get(r.role, 9),
            CONTROLLER_ORDER.get(r.controller, 9),
            r.key,
            r.path_key,
            r.created,
            r.run_id,
        )
    )
    return runs, store


def run_compare(cfg: DictConfig, store: ArtifactStore | None = None) -> str:
    """Compare the selected runs with the paper; returns the comparison id."""
    store = store or ArtifactStore(cfg.paths.root)
    console = Console()
    if not console.is_terminal:
        console = Console(width=160)
    warnings: list[str] = []
    runs, store = gather(cfg, store, warnings)
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr, flush=True)
    evaluations = {}
    for run in runs:
        if run.model not in evaluations:
            evaluations[run.model] = _evaluation(
                store, run.model, run.dataset, bool(cfg.evaluate_missing)
            )
            if evaluations[run.model] is None:
                print(
                    f"warning: no evaluation of model {run.model} on {run.dataset}: "
                    "Table I left out (run `himpc evaluate-model`)",
                    file=sys.stderr,
                )
    content: dict[str, Any] = {
        "format": FORMAT_VERSION,
        "runs": [r.run_id for r in runs],
        "evaluations": {m: (e[0] if e else None) for m, e in sorted(evaluations.items())},
    }
    if is_real(runs):
        content["layout"] = "real"
        content["real_format"] = REAL_FORMAT
    cmp_id = comparison_id(content)
    if not store.exists(KIND, cmp_id):
        store.require_writable(KIND, cmp_id)  # before the tables and figures
    files, tables = build(runs, evaluations)
    manifest = {
        "lineage": {
            "runs": [r.run_id for r in runs],
            "models": sorted(evaluations),
            "evaluations": sorted(e[0] for e in evaluations.values() if e),
        },
        "robot": runs[0].manifest.get("robot", {}),
    }
    existed = store.exists(KIND, cmp_id)
    folder = store.write_artifact(KIND, cmp_id, files, manifest)
    for caveat in dict.fromkeys(t.caveat for t in tables if t.caveat):  # once each
        console.print(escape(caveat))
    for table in tables:
        console.print(table.display(caveat=False).to_rich())
    if existed:
        console.print(f"comparison {cmp_id} already exists for these runs; reusing it")
    console.print(f"comparison of {len(runs)} runs written to {folder}")
    console.print(f"report: {folder / 'report.md'}")
    print(cmp_id)
    return cmp_id
