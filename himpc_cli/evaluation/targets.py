"""The calibration targets, measured per posterior (never tuned for).

* held-out curve: ±2σ coverage ≥ 0.90 on every axis;
* Spearman(σ_P, |error|) ≥ 0.8: median over the self-motion scans, and on every run;
* median σ_P/|error| in [0.5, 2] off the data (distance > ``targets.off_data_distance``),
  on the self-motion scans and on every run;
* in distribution (Table I's test split, or the evaluated rows): RMSE no worse than the
  mean-field posterior's on
  every axis, and the ±1/2/3σ coverage no further from nominal than mean-field's (+0.01,
  the sampling error of a few thousand test points).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from himpc_cli.evaluation.posteriors import MEANFIELD
from himpc_cli.report.tables import Table

HELDOUT_COVERAGE = 0.90
SPEARMAN = 0.8
RATIO = (0.5, 2.0)
COVERAGE_SLACK = 0.01
RMSE_SLACK = 1e-9
"""Relative RMSE tolerance of the in-distribution target (float noise only)."""


def _fmt(values: Any) -> str:
    if values is None:
        return "–"
    if isinstance(values, list | tuple):
        return ", ".join(_fmt(v) for v in values)
    return f"{float(values):.3f}"


def _row(target: str, posterior: str, measured: Any, holds: bool | None) -> dict[str, Any]:
    return {"target": target, "posterior": posterior, "measured": measured, "holds": holds}


def _all_defined(values: list[Any]) -> bool:
    return bool(values) and all(v is not None for v in values)


def evaluate_targets(
    posteriors: list[str],
    indist: dict[str, dict[str, Any]],
    heldout: dict[str, Any] | None,
    selfmotion: dict[str, Any] | None,
    runs: dict[str, Any] | None,
    rows_label: str = "Table I test",
) -> list[dict[str, Any]]:
    """One row per target and posterior: measured value(s) and whether it holds (None:
    not measured, e.g. the test was disabled); ``rows_label`` names the in-distribution
    rows (``Table I test`` for the paper's robot, e.g. ``evaluation set`` otherwise)."""
    rows = []
    ref = indist[MEANFIELD]
    lo, hi = RATIO
    for name in posteriors:
        if heldout is not None:
            cov = heldout["posteriors"][name]["coverage"]["2sigma"]
            rows.append(
                _row(
                    f"held-out curve ±2σ coverage ≥ {HELDOUT_COVERAGE} (x, y, z)",
                    name,
                    cov,
                    all(c >= HELDOUT_COVERAGE for c in cov),
                )
            )
        if selfmotion is not None:
            sm = selfmotion["posteriors"][name]
            rho = sm["spearman_sigma_error_median"]
            rows.append(
                _row(
                    f"self-motion Spearman(σ_P, |error|) ≥ {SPEARMAN} (median of scans)",
                    name,
                    rho,
                    None if rho is None else rho >= SPEARMAN,
                )
            )
            ratio = sm["ratio_median_off_data"]
            rows.append(
                _row(
                    f"self-motion σ_P/|error| median off the data in [{lo}, {hi}]",
                    name,
                    ratio,
                    None if ratio is None else lo <= ratio <= hi,
                )
            )
        if runs:
            rhos = [r["posteriors"][name]["spearman_sigma_error"] for r in runs.values()]
            rows.append(
                _row(
                    f"runs Spearman(σ_P, |error|) ≥ {SPEARMAN} (each run)",
                    name,
                    rhos,
                    all(r >= SPEARMAN for r in rhos) if _all_defined(rhos) else None,
                )
            )
            ratios = [r["posteriors"][name]["ratio_median_off_data"] for r in runs.values()]
            rows.append(
                _row(
                    f"runs σ_P/|error| median off the data in [{lo}, {hi}] (each run)",
                    name,
                    ratios,
                    all(lo <= r <= hi for r in ratios) if _all_defined(ratios) else None,
                )
            )
        mine = indist[name]
        rmse_ok = all(
            m <= r * (1 + RMSE_SLACK)
            for m, r in zip(mine["rmse_test"], ref["rmse_test"], strict=True)
        )
        rows.append(
            _row(
                f"{rows_label} RMSE [mm] ≤ mean-field's (x, y, z)",
                name,
                mine["rmse_test"],
                rmse_ok,
            )
        )
        gaps, ok = [], True
        for k in (1, 2, 3):
            nominal = np.asarray(mine["coverage_test"][f"{k}sigma_nominal"])
            gap = np.abs(np.asarray(mine["coverage_test"][f"{k}sigma"]) - nominal)
            ref_gap = np.abs(np.asarray(ref["coverage_test"][f"{k}sigma"]) - nominal)
            gaps.append(float(gap.max()))
            ok = ok and bool(np.all(gap <= ref_gap + COVERAGE_SLACK))
        rows.append(
            _row(
                f"{rows_label} |coverage − nominal| ≤ mean-field's + {COVERAGE_SLACK} "
                "(±1/2/3σ, worst axis)",
                name,
                gaps,
                ok,
            )
        )
    return rows


def targets_table(rows: list[dict[str, Any]]) -> Table:
    """The targets as a table: target, posterior, measured, holds (yes/no/–)."""
    table = Table("Calibration targets", ["target", "posterior", "measured", "holds"])
    for r in rows:
        holds = "–" if r["holds"] is None else ("yes" if r["holds"] else "no")
        table.rows.append([r["target"], r["posterior"], _fmt(r["measured"]), holds])
    return table
