"""The report across study seeds: one study per seed (``experiment.seeds``), each with its
comparison artifact; here their tables are put side by side.

- ``runs_across_seeds``: per path and controller, the median, the worst and the spread
  (max − min over the seeds) of mean and max |e| per axis [mm], of T_act [s] (a run
  stopped at the safety cap counts as the worst, the spread is over the completed runs)
  and of the fallback steps;
- ``sigma_across_seeds``: the 10 mm circle's σ_P and σ_τ ratios MPC 1 / Hi-MPC
  (``fig4_uncertainty.csv``; the paper's claim is a ratio > 1, so the worst is the least);
- ``trends_across_seeds``: each trend claim (``trends.csv``) as "holds at k of K seeds";
- ``per_seed_csv``: one table's rows of every seed in one CSV with a ``seed`` column.

Every seed's data are read from the store (``ArtifactStore.read_file``): the comparison
artifact's ``comparison.json`` and CSV tables and its runs' ``metrics.json``
(``load_seed``). The functions below the loader take ``SeedResult`` objects, so they can
be checked on hand-made ones.
"""

from __future__ import annotations

import csv
import io
import json
import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from himpc_cli.comparison.gather import CONTROL_LABELS, ROLE_LABELS
from himpc_cli.report.tables import Table
from himpc_cli.store import ArtifactStore

AXES = ("x", "y", "z")
SIGMA_RATIO_ROW = "ratio MPC 1 / Hi-MPC"
"""The ``Control`` cell of ``fig4_uncertainty.csv``'s ratio row."""
SIGMA_COLUMNS = {
    "sigma_p_norm_mean_mm": "mean ‖σ_P‖ ratio MPC 1 / Hi-MPC",
    "sigma_tau_norm_mean_Nm": "mean ‖σ_τ‖ ratio MPC 1 / Hi-MPC",
}
"""``fig4_uncertainty.csv`` columns of the ratios and their labels."""


@dataclass
class StudyRun:
    """One run of a study's comparison: its path role, controller key and metrics.json."""

    run_id: str
    role: str
    controller: str
    metrics: dict[str, Any]


@dataclass
class SeedResult:
    """One seed's study: its record (``study.json``) and, if it succeeded, its comparison's
    CSV tables (file stem → rows as dicts, in file order) and runs."""

    seed: int
    status: str
    """``ok`` or ``failed``."""
    comparison: str | None = None
    wall_time_s: float | None = None
    """The job's wall time [s], measured inside it."""
    message: str = ""
    """Why it failed (``failed``)."""
    tables: dict[str, list[dict[str, str]]] = field(default_factory=dict)
    headers: dict[str, list[str]] = field(default_factory=dict)
    runs: list[StudyRun] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def parse_csv(text: str) -> tuple[list[str], list[dict[str, str]]]:
    """(header, rows as dicts) of a CSV table."""
    reader = csv.reader(io.StringIO(text))
    rows = list(reader)
    if not rows:
        return [], []
    header = rows[0]
    return header, [dict(zip(header, row, strict=False)) for row in rows[1:]]


def load_seed(store: ArtifactStore, seed: int, study: dict[str, Any] | None) -> SeedResult:
    """The ``SeedResult`` of ``seed`` from its ``study.json`` record (None: the job left
    none, it failed before writing it) and, when it succeeded, its comparison artifact."""
    if study is None:
        return SeedResult(
            seed, "failed", message="the job wrote no study.json (see the launcher's output above)"
        )
    if study.get("status") != "ok":
        return SeedResult(
            seed,
            "failed",
            wall_time_s=study.get("wall_time_s"),
            message=str(study.get("message", "failed")),
        )
    cmp_id = str(study["comparison"])
    manifest = store.verify("comparisons", cmp_id)
    result = SeedResult(seed, "ok", comparison=cmp_id, wall_time_s=study.get("wall_time_s"))
    for name in sorted(manifest["files"]):
        if name.endswith(".csv"):
            header, rows = parse_csv(
                store.read_file("comparisons", cmp_id, name, manifest).decode("utf-8")
            )
            result.tables[name.removesuffix(".csv")] = rows
            result.headers[name.removesuffix(".csv")] = header
    result.runs = comparison_runs(store, cmp_id, manifest)
    return result


def comparison_runs(store: ArtifactStore, cmp_id: str, manifest: dict[str, Any]) -> list[StudyRun]:
    """The runs of comparison ``cmp_id`` (its verified ``manifest``), each with its
    verified metrics.json, in the comparison's order."""
    content = json.loads(store.read_file("comparisons", cmp_id, "comparison.json", manifest))
    runs = []
    for run in content["runs"]:
        run_manifest = store.verify("runs", run["id"])
        metrics = json.loads(store.read_file("runs", run["id"], "metrics.json", run_manifest))
        runs.append(StudyRun(run["id"], run["role"], run["controller_key"], metrics))
    return runs


# --------------------------------------------------------------------------- statistics
@dataclass(frozen=True)
class Spread:
    """Median, worst and spread (max − min) of one quantity over the seeds."""

    median: float
    worst: float
    spread: float
    n: int


def spread_of(
    values: Sequence[float],
    worst: Callable[[Sequence[float]], float] = max,
) -> Spread | None:
    """``Spread`` of ``values`` (None if empty); ``worst``: max (errors) or min (ratios
    that should be large)."""
    if not values:
        return None
    finite = [v for v in values if math.isfinite(v)]
    return Spread(
        statistics.median(values),
        worst(values),
        (max(finite) - min(finite)) if finite else math.nan,
        len(values),
    )


def _fmt(value: float, digits: int) -> str:
    if math.isinf(value):
        return "stopped"
    if math.isnan(value):
        return "–"
    return f"{value:.{digits}f}"


def spread_cell(s: Spread | None, digits: int = 2) -> str:
    """``median / worst / spread`` for Markdown (``–`` when no seed has the value)."""
    if s is None:
        return "–"
    return f"{_fmt(s.median, digits)} / {_fmt(s.worst, digits)} / {_fmt(s.spread, digits)}"


def _csv_number(value: float | None) -> float | str | None:
    if value is None or math.isnan(value):
        return None
    return "stopped" if math.isinf(value) else value


# --------------------------------------------------------------------------- tables
RUN_QUANTITIES: tuple[tuple[str, str, Callable[[dict[str, Any]], float | None]], ...] = (
    *(
        (f"err_mean_{a}_mm", f"mean ∣e∣ {a} (mm)", (lambda m, a=a: m["err_mean_mm"][a]))
        for a in AXES
    ),
    *((f"err_max_{a}_mm", f"max ∣e∣ {a} (mm)", (lambda m, a=a: m["err_max_mm"][a])) for a in AXES),
    ("T_act_s", "T_act (s)", lambda m: math.inf if m.get("T_act") is None else m["T_act"]),
    ("fallbacks", "fallbacks", lambda m: m.get("fallbacks", 0)),
)
"""(CSV stem, Markdown label, value from a run's metrics.json) of ``runs_across_seeds``;
T_act of a run stopped at the cap is +inf (the worst; shown ``stopped``)."""


def _run_groups(results: Sequence[SeedResult]) -> dict[tuple[str, str], list[tuple[int, StudyRun]]]:
    groups: dict[tuple[str, str], list[tuple[int, StudyRun]]] = {}
    for result in results:
        if not result.ok:
            continue
        for run in result.runs:
            groups.setdefault((run.role, run.controller), []).append((result.seed, run))
    return groups


def runs_across_seeds(results: Sequence[SeedResult]) -> tuple[Table, Table]:
    """(Markdown table, CSV table) per path and controller over the successful seeds:
    each ``RUN_QUANTITIES`` entry as ``median / worst / spread`` (CSV: one column each),
    the seeds counted and how many runs completed."""
    quantities = RUN_QUANTITIES
    md = Table(
        "Runs across seeds: median / worst / spread (max − min) over the seeds",
        ["Path", "Control", "seeds", "completed", *(q[1] for q in quantities)],
        note="Worst: the largest error, T_act and fallback count (a run stopped at "
        "the safety cap: T_act 'stopped'); T_act's spread is over the completed "
        "runs.",
    )
    flat = Table(
        "Runs across seeds",
        [
            "path",
            "control",
            "seeds",
            "completed",
            *(f"{q[0]}_{s}" for q in quantities for s in ("median", "worst", "spread")),
        ],
    )
    for (role, controller), runs in _run_groups(results).items():
        completed = sum(1 for _, r in runs if r.metrics.get("completed", True))
        labels = [ROLE_LABELS.get(role, role), CONTROL_LABELS.get(controller, controller)]
        cells, values = [], []
        for _, _, get in quantities:
            numbers = [float(v) for _, r in runs if (v := get(r.metrics)) is not None]
            s = spread_of(numbers)
            cells.append(spread_cell(s))
            values += (
                [None] * 3
                if s is None
                else [_csv_number(s.median), _csv_number(s.worst), _csv_number(s.spread)]
            )
        md.rows.append([*labels, str(len(runs)), f"{completed} of {len(runs)}", *cells])
        flat.rows.append([*labels, len(runs), completed, *values])
    return md, flat


def sigma_across_seeds(results: Sequence[SeedResult]) -> Table:
    """The 10 mm circle's σ ratios MPC 1 / Hi-MPC per seed and their median, worst (the
    least) and spread, and at how many seeds the ratio is > 1 (Hi-MPC the less
    uncertain, the paper's claim)."""
    ok = [r for r in results if r.ok]
    table = Table(
        "10 mm circle: σ ratios MPC 1 / Hi-MPC across seeds (Fig. 4)",
        ["ratio", *(f"seed {r.seed}" for r in ok), "median", "worst", "spread", "> 1 at"],
    )
    for column, label in SIGMA_COLUMNS.items():
        per_seed: list[float | None] = []
        for result in ok:
            row = next(
                (
                    r
                    for r in result.tables.get("fig4_uncertainty", [])
                    if r.get("Control") == SIGMA_RATIO_ROW
                ),
                None,
            )
            text = (row or {}).get(column, "")
            per_seed.append(float(text) if text not in ("", None) else None)
        numbers = [v for v in per_seed if v is not None]
        s = spread_of(numbers, worst=min)
        if s is None:
            continue
        above = sum(1 for v in numbers if v > 1.0)
        table.rows.append(
            [label, *per_seed, s.median, s.worst, s.spread, f"{above} of {len(numbers)} seeds"]
        )
    return table


def verdict(holds: str) -> bool | None:
    """A ``trends.csv`` ``holds`` cell as True (``yes ...``), False (``no ...``) or None
    (not evaluated, e.g. ``n/a``)."""
    word = holds.strip().split(" ", 1)[0].lower() if holds.strip() else ""
    return {"yes": True, "no": False}.get(word)


def trends_across_seeds(results: Sequence[SeedResult]) -> Table:
    """Each trend claim of ``trends.csv`` as "holds at k of K seeds" (K: the seeds that
    judged it), with the seeds where it does not and the paper's verdict."""
    table = Table(
        "Trends across seeds", ["Claim", "Paper source", "holds", "not at seeds", "paper"]
    )
    claims: dict[str, dict[str, Any]] = {}
    for result in results:
        if not result.ok:
            continue
        for row in result.tables.get("trends", []):
            entry = claims.setdefault(
                row["Claim"],
                {
                    "source": row.get("Paper source", ""),
                    "paper": row.get("holds_paper", ""),
                    "yes": [],
                    "no": [],
                },
            )
            judged = verdict(row.get("holds", ""))
            if judged is not None:
                entry["yes" if judged else "no"].append(result.seed)
    for claim, entry in claims.items():
        k, n = len(entry["yes"]), len(entry["yes"]) + len(entry["no"])
        table.rows.append(
            [
                claim,
                entry["source"],
                f"holds at {k} of {n} seeds",
                ", ".join(map(str, entry["no"])) or "–",
                entry["paper"],
            ]
        )
    return table


def per_seed_csv(results: Sequence[SeedResult], stem: str) -> str:
    """The ``stem`` table's rows of every successful seed in one CSV, a ``seed`` column
    first (columns: the union of the seeds' headers, in first-seen order)."""
    header: list[str] = []
    for result in results:
        for name in result.headers.get(stem, []):
            if name not in header:
                header.append(name)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["seed", *header])
    for result in results:
        for row in result.tables.get(stem, []):
            writer.writerow([result.seed, *(row.get(name, "") for name in header)])
    return buffer.getvalue()


def table_stems(results: Sequence[SeedResult]) -> list[str]:
    """The CSV tables of the successful seeds' comparisons (sorted stems)."""
    return sorted({stem for r in results if r.ok for stem in r.tables})


def jobs_table(results: Sequence[SeedResult], study_seconds: float) -> tuple[Table, str]:
    """(One row per seed job: status, comparison, job wall time [s]; a line with the
    study's wall time, the sum of the job times and their ratio, the speed-up of the
    launch over running the jobs one after another)."""
    table = Table("Seed jobs", ["seed", "status", "comparison", "job wall time (s)"], digits=1)
    for r in results:
        status = "ok" if r.ok else f"FAILED: {r.message}"
        table.rows.append([str(r.seed), status, r.comparison or "–", r.wall_time_s])
    times = [r.wall_time_s for r in results if r.wall_time_s is not None]
    total = sum(times)
    ratio = f"{total / study_seconds:.2f}×" if study_seconds > 0 and times else "–"
    line = (
        f"Study wall time {study_seconds:.1f} s; sum of the job wall times "
        f"{total:.1f} s; speed-up (sum / study) {ratio}."
    )
    return table, line


def report_markdown(
    name: str,
    results: Sequence[SeedResult],
    study_seconds: float,
    command: str,
    launcher: str,
    store_root: str,
) -> str:
    """The cross-seed ``report.md``: how the study ran, the seed jobs and their wall
    times, the tables across seeds (files beside it) and links to each seed's report."""
    seeds = [r.seed for r in results]
    failed = [r for r in results if not r.ok]
    runs_md, _ = runs_across_seeds(results)
    jobs, jobs_line = jobs_table(results, study_seconds)
    lines = [
        f"# Study `{name}` across {len(seeds)} seeds",
        "",
        f"Seeds {', '.join(map(str, seeds))}: one study per seed (the seed seeds "
        f"collect, train-bnn and every track run), run side by side through the Hydra "
        f"launcher `{launcher}` with `{command}` (artifact store `{store_root}`). Each "
        "seed's own report: " + ", ".join(f"[seed {s}](seed-{s}/report.md)" for s in seeds) + ".",
        "",
    ]
    if failed:
        lines += [
            "**Failed seeds** (left out of every table below): "
            + "; ".join(f"seed {r.seed}: {r.message}" for r in failed),
            "",
        ]
    lines += [
        "## Wall time",
        "",
        jobs.to_markdown(),
        jobs_line,
        "",
        "## Tables across seeds",
        "",
        "Each cell: median / worst / spread (max − min) over the seeds that completed their study.",
        "",
        runs_md.to_markdown(),
        "Files: [runs_across_seeds.csv](runs_across_seeds.csv) (one column per statistic)",
        "",
        sigma_across_seeds(results).to_markdown(),
        "Files: [sigma_across_seeds.csv](sigma_across_seeds.csv)",
        "",
        trends_across_seeds(results).to_markdown(),
        "Files: [trends_across_seeds.csv](trends_across_seeds.csv)",
        "",
        "## Per-seed rows",
        "",
        "Every table of the seeds' comparisons, all seeds' rows in one CSV with a "
        "`seed` column: "
        + ", ".join(f"[{stem}_seeds.csv]({stem}_seeds.csv)" for stem in table_stems(results))
        + ".",
    ]
    return "\n".join(lines).rstrip() + "\n"


def report_files(
    name: str,
    results: Sequence[SeedResult],
    study_seconds: float,
    command: str,
    launcher: str,
    store_root: str,
) -> dict[str, bytes]:
    """Every file of the cross-seed report: ``report.md``, the three tables across seeds
    (CSV and Markdown) and ``<stem>_seeds.csv`` per comparison table."""
    _, runs_csv = runs_across_seeds(results)
    runs_md, _ = runs_across_seeds(results)
    files = {
        "report.md": report_markdown(
            name, results, study_seconds, command, launcher, store_root
        ).encode(),
        "runs_across_seeds.csv": runs_csv.to_csv().encode(),
        "runs_across_seeds.md": runs_md.to_markdown().encode(),
    }
    for stem, table in (
        ("sigma_across_seeds", sigma_across_seeds(results)),
        ("trends_across_seeds", trends_across_seeds(results)),
    ):
        files[f"{stem}.csv"] = table.to_csv().encode()
        files[f"{stem}.md"] = table.to_markdown().encode()
    for stem in table_stems(results):
        files[f"{stem}_seeds.csv"] = per_seed_csv(results, stem).encode()
    return files
