"""The report across the variants of an ablation study (``experiment.variants``): one
study per variant, each with its comparison artifact; here their runs and the paper's
claims are put side by side.

- ``runs_table``: per variant × path × controller, mean |e| x/y/z and max |e| [mm], whether
  a true bound (velocity, torque, position) was exceeded and by how much (the largest
  excess of any motor over its bound, in the bound's unit and as a share of it),
  the fallback steps, mean ‖σ_P‖ [mm] and the path's σ_P ratio MPC 1 / Hi-MPC;
- ``claims_table``: each trend claim of the comparisons (``trends.csv``) per variant
  (yes / no / – not judged), the paper's verdict, and how many of the judged claims hold
  in each variant.

A variant's data are read from the store (``load_variant``: its ``study.json`` record,
the comparison artifact's ``trends.csv`` and ``comparison.json``, its runs'
``metrics.json``). The functions below the loader take ``VariantResult`` objects, so they
can be checked on hand-made ones.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from himpc_cli.comparison.gather import CONTROL_LABELS, ROLE_LABELS
from himpc_cli.comparison.seeds import StudyRun, comparison_runs, parse_csv, verdict
from himpc_cli.report.tables import Table
from himpc_cli.store import ArtifactStore

AXES = ("x", "y", "z")
BOUNDS = (
    ("velocity", "vel_max", "velocity_bound", "θ̇", "rad/s"),
    ("torque", "tau_max", "torque_bound", "τ", "N·m"),
    ("position", "theta_max", "position_bound", "θ", "rad"),
)
"""(kind, metrics key of the largest |value| per motor, key of the bound per motor,
symbol, unit) of the true bounds a run is checked against."""
CLAIMS_HOLD = "paper's claims that hold"
"""The ``Claim`` cell of the claims table's last row."""
NOT_RUN = "not run"
"""Status of a variant left out by ``experiment.only_variants``."""
SUMMARY_FILE = "ablation.md"
"""The Markdown of both tables (printed at the end of the study)."""


@dataclass
class VariantResult:
    """One variant's study: its name, track overrides and record (``study.json``) and,
    if it succeeded, its comparison's trend rows and runs."""

    name: str
    overrides: list[str]
    status: str
    """``ok``, ``failed`` or ``not run`` (a variant of the experiment left out by
    ``experiment.only_variants``)."""
    comparison: str | None = None
    wall_time_s: float | None = None
    message: str = ""
    trends: list[dict[str, str]] = field(default_factory=list)
    """Rows of the comparison's ``trends.csv`` (Claim, Paper source, holds, holds_paper, ...)."""
    runs: list[StudyRun] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def load_variant(
    store: ArtifactStore, name: str, overrides: list[str], study: dict[str, Any] | None
) -> VariantResult:
    """The ``VariantResult`` of variant ``name`` from its ``study.json`` record (None: it
    left none) and, when it succeeded, its comparison artifact and runs."""
    if study is None:
        return VariantResult(name, overrides, "failed", message="no study.json was written")
    if study.get("status") != "ok":
        return VariantResult(
            name,
            overrides,
            "failed",
            wall_time_s=study.get("wall_time_s"),
            message=str(study.get("message", "failed")),
        )
    cmp_id = str(study["comparison"])
    manifest = store.verify("comparisons", cmp_id)
    result = VariantResult(
        name, overrides, "ok", comparison=cmp_id, wall_time_s=study.get("wall_time_s")
    )
    if "trends.csv" in manifest["files"]:
        text = store.read_file("comparisons", cmp_id, "trends.csv", manifest).decode("utf-8")
        result.trends = parse_csv(text)[1]
    result.runs = comparison_runs(store, cmp_id, manifest)
    return result


# --------------------------------------------------------------------------- quantities
@dataclass(frozen=True)
class Excess:
    """The largest excess of one kind of true bound over the motors."""

    kind: str
    motor: int
    """Index of the motor with the largest excess."""
    amount: float
    """max |value| − bound [the bound's unit: rad/s, N·m, rad]."""
    share: float
    """``amount`` / bound [-]."""


def bound_excesses(metrics: dict[str, Any]) -> list[Excess]:
    """Each kind of true bound (``BOUNDS``) some motor exceeded, with the largest excess
    (by share of its bound); [] when every bound held."""
    out = []
    for kind, value_key, bound_key, _, _ in BOUNDS:
        values, bounds = metrics.get(value_key) or [], metrics.get(bound_key) or []
        best: Excess | None = None
        for i, (v, b) in enumerate(zip(values, bounds, strict=False)):
            if v is None or b is None or not float(v) > float(b):
                continue
            share = (float(v) - float(b)) / float(b) if float(b) > 0 else math.inf
            if best is None or share > best.share:
                best = Excess(kind, i, float(v) - float(b), share)
        if best is not None:
            out.append(best)
    return out


def exceeded_cell(metrics: dict[str, Any]) -> str:
    """``no``, or ``yes:`` and each kind's largest excess, e.g. ``yes: τ +0.12 N·m
    (+12 %, motor 2)`` (motors numbered from 1); ``yes`` alone when the run flags a
    violation (``any_violation``) below the resolution of its largest values."""
    excesses = bound_excesses(metrics)
    if not excesses and not metrics.get("any_violation"):
        return "no"
    if not excesses:
        return "yes"
    units = {kind: (symbol, unit) for kind, _, _, symbol, unit in BOUNDS}
    parts = []
    for e in excesses:
        symbol, unit = units[e.kind]
        share = "∞" if math.isinf(e.share) else f"{100.0 * e.share:+.0f} %"
        parts.append(f"{symbol} +{e.amount:.3g} {unit} ({share}, motor {e.motor + 1})")
    return "yes: " + "; ".join(parts)


def _axis(metrics: dict[str, Any], key: str, axis: str) -> float | None:
    value = (metrics.get(key) or {}).get(axis)
    return None if value is None else float(value)


def max_error(metrics: dict[str, Any]) -> float | None:
    """The largest per-axis max |e| [mm] (None: no tracking step in the window)."""
    values = [v for a in AXES if (v := _axis(metrics, "err_max_mm", a)) is not None]
    return max(values) if values else None


def sigma_ratio(primary: StudyRun | None, himpc: StudyRun | None) -> float | None:
    """Mean ‖σ_P‖ of MPC 1 / Hi-MPC on one path (None: a run or the value missing)."""
    if primary is None or himpc is None:
        return None
    p = primary.metrics.get("sigma_p_norm_mean_mm")
    h = himpc.metrics.get("sigma_p_norm_mean_mm")
    if p is None or h is None or not float(h) > 0:
        return None
    return float(p) / float(h)


# --------------------------------------------------------------------------- tables
def _mm(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def _by_path(result: VariantResult) -> dict[str, dict[str, StudyRun]]:
    paths: dict[str, dict[str, StudyRun]] = {}
    for run in result.runs:
        paths.setdefault(run.role, {})[run.controller] = run
    return paths


def runs_table(results: Sequence[VariantResult]) -> tuple[Table, Table]:
    """(Markdown table, CSV table): one row per variant × path × controller of the
    successful variants, in study order (paths and controllers in their run order)."""
    md = Table(
        "Ablation: runs per variant, path and controller",
        [
            "Variant",
            "Path",
            "Control",
            "mean ∣e∣ x / y / z (mm)",
            "max ∣e∣ (mm)",
            "true bound exceeded",
            "fallbacks",
            "mean ‖σ_P‖ (mm)",
            "σ_P ratio MPC 1 / Hi-MPC",
            "completed",
        ],
        note="max ∣e∣: the largest of the three axes. True bound exceeded: the largest "
        "excess of any motor over its velocity, torque or position bound on the "
        "simulation (the true tool), in the bound's unit and as a share of it. σ_P "
        "ratio: mean ‖σ_P‖ of MPC 1 over Hi-MPC's on the same path (> 1: Hi-MPC the "
        "less uncertain, the paper's claim).",
    )
    flat = Table(
        "Ablation runs",
        [
            "variant",
            "path",
            "control",
            "run",
            *(f"err_mean_{a}_mm" for a in AXES),
            *(f"err_max_{a}_mm" for a in AXES),
            "err_max_mm",
            "any_violation",
            *(f"{kind}_excess" for kind, *_ in BOUNDS),
            *(f"{kind}_excess_share" for kind, *_ in BOUNDS),
            "fallbacks",
            "sigma_p_norm_mean_mm",
            "sigma_p_ratio_primary_himpc",
            "completed",
        ],
    )
    kinds = [kind for kind, *_ in BOUNDS]
    for result in results:
        if not result.ok:
            continue
        for role, runs in _by_path(result).items():
            ratio = sigma_ratio(runs.get("primary"), runs.get("himpc"))
            for controller, run in runs.items():
                m = run.metrics
                excess = {e.kind: e for e in bound_excesses(m)}
                sigma = m.get("sigma_p_norm_mean_mm")
                completed = bool(m.get("completed", True))
                md.rows.append(
                    [
                        result.name,
                        ROLE_LABELS.get(role, role),
                        CONTROL_LABELS.get(controller, controller),
                        " / ".join(_mm(_axis(m, "err_mean_mm", a)) for a in AXES),
                        _mm(max_error(m)),
                        exceeded_cell(m),
                        str(int(m.get("fallbacks", 0))),
                        _mm(None if sigma is None else float(sigma)),
                        "–" if ratio is None else f"{ratio:.2f}",
                        "yes" if completed else "no (stopped)",
                    ]
                )
                flat.rows.append(
                    [
                        result.name,
                        role,
                        controller,
                        run.run_id,
                        *(_axis(m, "err_mean_mm", a) for a in AXES),
                        *(_axis(m, "err_max_mm", a) for a in AXES),
                        max_error(m),
                        bool(m.get("any_violation", False)),
                        *(excess[k].amount if k in excess else 0.0 for k in kinds),
                        *(excess[k].share if k in excess else 0.0 for k in kinds),
                        int(m.get("fallbacks", 0)),
                        None if sigma is None else float(sigma),
                        ratio,
                        completed,
                    ]
                )
    return md, flat


def _short(holds: str) -> str:
    judged = verdict(holds)
    return "–" if judged is None else ("yes" if judged else "no")


def claims_table(results: Sequence[VariantResult]) -> tuple[Table, Table]:
    """(Markdown table, CSV table): each trend claim (rows, in first-seen order) per
    successful variant (columns: yes / no / – not judged, e.g. a run missing), the
    paper's verdict, and a last row with how many of the paper's simulation claims (a
    published yes / no; not the real robot's n/a) judged on each variant hold."""
    ok = [r for r in results if r.ok]
    sources: dict[str, str] = {}
    published: dict[str, str] = {}
    cells: dict[str, dict[str, str]] = {}
    for result in ok:
        for row in result.trends:
            claim = row["Claim"]
            sources.setdefault(claim, row.get("Paper source", ""))
            if row.get("holds_paper"):
                published[claim] = row["holds_paper"]
            cells.setdefault(claim, {})[result.name] = _short(row.get("holds", ""))
    header = ["Claim", "Paper source", "published", *(r.name for r in ok)]
    md = Table(
        "Ablation: the paper's claims per variant",
        header,
        note="yes / no: the claim holds on the variant's runs; –: not judged (a run "
        "missing, excluded or without the metric; the pseudo-inverse claims where the "
        "variant has no pseudo-inverse run). published: the paper's own verdict (n/a: it "
        "has no such simulation experiment). Last row: of the paper's simulation claims (those "
        "with a published yes / no) judged on the variant, the ones that hold.",
    )
    flat = Table("Ablation claims", header)
    for claim, by_variant in cells.items():
        row = [
            claim,
            sources[claim],
            published.get(claim, "–"),
            *(by_variant.get(r.name, "–") for r in ok),
        ]
        md.rows.append(row)
        flat.rows.append(row)
    counts = []
    for result in ok:
        judged = [
            by_variant[result.name]
            for claim, by_variant in cells.items()
            if verdict(published.get(claim, "")) is not None
            and by_variant.get(result.name) in ("yes", "no")
        ]
        counts.append(f"{judged.count('yes')} of {len(judged)}")
    md.rows.append([CLAIMS_HOLD, "", "", *counts])
    flat.rows.append([CLAIMS_HOLD, "", "", *counts])
    return md, flat


def summary_table(results: Sequence[VariantResult]) -> Table:
    """One row per successful variant: how many judged claims hold, the paths on which
    MPC 1 and Hi-MPC exceed a true bound, Hi-MPC's fallback steps over its paths and the
    largest max |e| of Hi-MPC and MPC 1 over the paths [mm]."""
    _, claims_csv = claims_table(results)
    counts = dict(zip(claims_csv.header[3:], claims_csv.rows[-1][3:], strict=True))
    table = Table(
        "Ablation summary",
        [
            "Variant",
            CLAIMS_HOLD,
            "MPC 1 exceeds a true bound on",
            "Hi-MPC exceeds a true bound on",
            "Hi-MPC fallbacks",
            "largest max ∣e∣ Hi-MPC / MPC 1 (mm)",
        ],
    )
    for result in results:
        if not result.ok:
            continue
        paths = _by_path(result)

        def exceeding(controller: str, paths: dict[str, dict[str, StudyRun]] = paths) -> str:
            names = [
                ROLE_LABELS.get(role, role)
                for role, runs in paths.items()
                if controller in runs
                and (
                    bound_excesses(runs[controller].metrics)
                    or runs[controller].metrics.get("any_violation")
                )
            ]
            return ", ".join(names) or "none"

        def worst(controller: str, paths: dict[str, dict[str, StudyRun]] = paths) -> float | None:
            values = [
                v
                for runs in paths.values()
                if controller in runs and (v := max_error(runs[controller].metrics)) is not None
            ]
            return max(values) if values else None

        fallbacks = sum(
            int(r["himpc"].metrics.get("fallbacks", 0)) for r in paths.values() if "himpc" in r
        )
        table.rows.append(
            [
                result.name,
                str(counts.get(result.name, "–")),
                exceeding("primary"),
                exceeding("himpc"),
                str(fallbacks),
                f"{_mm(worst('himpc'))} / {_mm(worst('primary'))}",
            ]
        )
    return table


def variants_table(results: Sequence[VariantResult]) -> Table:
    """One row per variant: its overrides, status, comparison id and wall time [s]."""
    table = Table(
        "Ablation variants",
        ["variant", "track overrides", "status", "comparison", "wall time (s)"],
        digits=1,
    )
    for r in results:
        overrides = " ".join(f"`{o}`" for o in r.overrides) or "(the defaults)"
        status = {"ok": "ok", "failed": f"FAILED: {r.message}"}.get(r.status, r.status)
        table.rows.append([r.name, overrides, status, r.comparison or "–", r.wall_time_s])
    return table


def summary_markdown(results: Sequence[VariantResult]) -> str:
    """The summary, claims and runs tables in Markdown (``SUMMARY_FILE``, printed at the
    end of the study)."""
    claims_md, _ = claims_table(results)
    runs_md, _ = runs_table(results)
    return "\n".join(
        [summary_table(results).to_markdown(), claims_md.to_markdown(), runs_md.to_markdown()]
    )


def report_markdown(
    name: str,
    results: Sequence[VariantResult],
    study_seconds: float,
    command: str,
    store_root: str,
) -> str:
    """The ablation's ``report.md``: how the study ran, the variants and their wall
    times, the claims and the runs tables (files beside it), links to each variant's
    report."""
    failed = [r for r in results if r.status == "failed"]
    skipped = [r.name for r in results if r.status == NOT_RUN]
    total = sum(r.wall_time_s or 0.0 for r in results)
    lines = [
        f"# Study `{name}`: {len(results)} variants",
        "",
        f"Each variant: the study's paths with its controllers on the same dataset and "
        f"model, its track runs with the variant's overrides; run one after another with "
        f"`{command}` in {study_seconds:.1f} s (sum of the variants' times {total:.1f} s; "
        f"artifact store `{store_root}`). Each variant's own report: "
        + ", ".join(f"[{r.name}]({r.name}/report.md)" for r in results if r.status != NOT_RUN)
        + ".",
        "",
    ]
    if failed:
        lines += [
            "**Failed variants** (left out of the tables below): "
            + "; ".join(f"{r.name}: {r.message}" for r in failed),
            "",
        ]
    if skipped:
        lines += [f"**Not run** (experiment.only_variants): {', '.join(skipped)}.", ""]
    claims_md, _ = claims_table(results)
    runs_md, _ = runs_table(results)
    lines += [
        variants_table(results).to_markdown(),
        "",
        summary_table(results).to_markdown(),
        "",
        claims_md.to_markdown(),
        "Files: [ablation_claims.csv](ablation_claims.csv)",
        "",
        runs_md.to_markdown(),
        "Files: [ablation_runs.csv](ablation_runs.csv) (one column per axis and bound kind)",
    ]
    return "\n".join(lines).rstrip() + "\n"


def report_json(
    name: str,
    results: Sequence[VariantResult],
    study_seconds: float,
    command: str,
    store_root: str,
) -> dict[str, Any]:
    """The report as data (``ablation.json``, read by ``scripts/gen_docs.py --ablation``):
    the study, each variant's record, and the claims and runs tables' Markdown cells."""
    claims_md, _ = claims_table(results)
    runs_md, _ = runs_table(results)
    summary = summary_table(results)
    return {
        "experiment": name,
        "command": command,
        "store": store_root,
        "wall_time_s": study_seconds,
        "variants": [
            {
                "name": r.name,
                "overrides": r.overrides,
                "status": r.status,
                "comparison": r.comparison,
                "wall_time_s": r.wall_time_s,
                "message": r.message,
            }
            for r in results
        ],
        "summary": {"header": summary.header, "rows": summary.text_rows()},
        "claims": {
            "header": claims_md.header,
            "rows": claims_md.text_rows(),
            "note": claims_md.note,
        },
        "runs": {"header": runs_md.header, "rows": runs_md.text_rows(), "note": runs_md.note},
    }


def report_files(
    name: str,
    results: Sequence[VariantResult],
    study_seconds: float,
    command: str,
    store_root: str,
) -> dict[str, bytes]:
    """Every file of the ablation report: ``report.md``, ``SUMMARY_FILE`` and the claims
    and runs tables as CSV and Markdown."""
    claims_md, claims_csv = claims_table(results)
    runs_md, runs_csv = runs_table(results)
    return {
        "report.md": report_markdown(name, results, study_seconds, command, store_root).encode(),
        SUMMARY_FILE: summary_markdown(results).encode(),
        "ablation.json": (
            json.dumps(
                report_json(name, results, study_seconds, command, store_root),
                indent=1,
                ensure_ascii=False,
            )
            + "\n"
        ).encode(),
        "ablation_claims.csv": claims_csv.to_csv().encode(),
        "ablation_claims_table.md": claims_md.to_markdown().encode(),
        "ablation_runs.csv": runs_csv.to_csv().encode(),
        "ablation_runs_table.md": runs_md.to_markdown().encode(),
    }
