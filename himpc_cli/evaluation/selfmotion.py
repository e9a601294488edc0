"""Self-motion test (issue 8 §2.2): does σ_P grow where the BNN's true error grows, as the
posture leaves the data while the tip stays put?

From each start posture (a seeded sample of the training postures) the posture moves along
the null space of the robot's TRUE tip Jacobian (``RobotModel.true``), in both directions,
with the true tip held at its start value (each step is projected back onto the true tip by
a few minimum-norm Gauss-Newton corrections). So P_true(θ) is constant along a scan and the
BNN's true error is P̃(θ) − P_true(θ). Lengths and distances are in data-std units of θ
(θ_i / std_i over the training postures). A scan direction ends early at a motor bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from himpc_cli.evaluation.config import SelfMotionConfig
from himpc_cli.evaluation.metrics import GroupPrediction, sigma_coverage
from himpc_cli.evaluation.posteriors import posterior_names
from himpc_cli.evaluation.stats import PostureDistance, median_or_none, spearman
from himpc_cli.evaluation.tip import TipPredictor
from himpc_cli.report.tables import Table
from himpc_cli.robot.model import MotorKinematics

TIP_TOLERANCE = 1e-9
"""Largest true-tip drift accepted along a scan [m]; a step that cannot be corrected
below it ends the scan direction."""
CORRECTIONS = 8
"""Gauss-Newton corrections per step at most."""


@dataclass
class Scan:
    """One scan: postures (K, n) [rad] ordered from the −direction end to the +direction
    end, signed arc length (K,) [data stds] (0 at the start posture) and the start's true
    tip (3,) [m]."""

    thetas: np.ndarray
    arc: np.ndarray
    tip: np.ndarray


def null_basis(jacobian: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis (n, n − rank) of the null space of ``jacobian`` (3, n)."""
    _, s, vt = np.linalg.svd(jacobian)
    rank = int(np.sum(s > tol * max(s[0], 1e-300)))
    return vt[rank:].T


def _walk(
    kin: MotorKinematics,
    theta0: np.ndarray,
    direction: np.ndarray,
    std: np.ndarray,
    bounds: np.ndarray,
    step: float,
    n_steps: int,
) -> tuple[list[np.ndarray], list[float]]:
    """Postures and arc lengths of one direction (the start excluded)."""
    fk, jac = kin.casadi_functions
    target = np.asarray(fk(theta0)).ravel()
    theta, d = theta0.copy(), direction.copy()
    points, arcs, arc = [], [], 0.0
    for _ in range(n_steps):
        basis = null_basis(np.asarray(jac(theta)) * std)
        d = basis @ (basis.T @ d)  # keep heading: project the last direction
        norm = float(np.linalg.norm(d))
        if norm < 1e-12:
            break
        d /= norm
        new = theta + step * d * std
        for _ in range(CORRECTIONS):
            resid = np.asarray(fk(new)).ravel() - target
            if np.linalg.norm(resid) < TIP_TOLERANCE:
                break
            new = new - std * (np.linalg.pinv(np.asarray(jac(new)) * std) @ resid)
        if np.linalg.norm(np.asarray(fk(new)).ravel() - target) >= TIP_TOLERANCE or np.any(
            np.abs(new) > bounds
        ):
            break
        arc += float(np.linalg.norm((new - theta) / std))
        d = (new - theta) / std
        theta = new
        points.append(theta.copy())
        arcs.append(arc)
    return points, arcs


def self_motion_scans(
    kin: MotorKinematics,
    starts: np.ndarray,
    std: np.ndarray,
    bounds: np.ndarray,
    cfg: SelfMotionConfig,
) -> list[Scan]:
    """One scan per start posture (rows of ``starts`` (S, n) [rad]); the direction in the
    null space at the start is drawn from ``cfg.seed``."""
    rng = np.random.default_rng(cfg.seed)
    n_steps = max(1, math.ceil(cfg.length / cfg.step - 1e-9))
    step = cfg.length / n_steps
    fk, jac = kin.casadi_functions
    scans = []
    for theta0 in np.asarray(starts, float):
        basis = null_basis(np.asarray(jac(theta0)) * std)
        direction = basis @ rng.normal(size=basis.shape[1])
        direction /= np.linalg.norm(direction)
        plus, arc_p = _walk(kin, theta0, direction, std, bounds, step, n_steps)
        minus, arc_m = _walk(kin, theta0, -direction, std, bounds, step, n_steps)
        thetas = np.array([*minus[::-1], theta0, *plus])
        arc = np.array([*(-a for a in arc_m[::-1]), 0.0, *arc_p])
        scans.append(Scan(thetas, arc, np.asarray(fk(theta0)).ravel()))
    return scans


def sample_starts(postures: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` distinct training postures (all if fewer), seeded."""
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(postures), size=min(n, len(postures)), replace=False)
    return postures[np.sort(idx)]


def _bin_labels(edges: list[float]) -> list[str]:
    return [f"{a:g}–{b:g}" for a, b in zip(edges[:-1], edges[1:], strict=True)] + [
        f"≥ {edges[-1]:g}"
    ]


@dataclass
class SelfMotionResult:
    """Metrics, one binned table per posterior, and the points for the figure."""

    metrics: dict[str, Any]
    tables: dict[str, Table]
    points: dict[str, dict[str, np.ndarray]]
    """Posterior -> {distance (K,), error_norm (K,) [m], sigma_norm (K,) [m]} of all scans."""


def evaluate_scans(
    scans: list[Scan],
    tip: TipPredictor,
    distance: PostureDistance,
    cfg: SelfMotionConfig,
    off_data: float,
) -> SelfMotionResult:
    """Error and σ_P of every posterior along the scans, binned by the distance."""
    true = tip.robot.true
    edges = [float(e) for e in cfg.bin_edges]
    labels = _bin_labels(edges)
    all_thetas = np.concatenate([s.thetas for s in scans])
    dist = distance(all_thetas)
    truth = true.tip_positions(all_thetas)
    drift = float(
        np.max(
            np.linalg.norm(
                truth
                - np.repeat(
                    np.array([s.tip for s in scans]), [len(s.thetas) for s in scans], axis=0
                ),
                axis=1,
            )
        )
    )
    which = np.repeat(np.arange(len(scans)), [len(s.thetas) for s in scans])
    bins = np.searchsorted(np.asarray(edges), dist, side="right") - 1
    metrics: dict[str, Any] = {
        "n_scans": len(scans),
        "n_points": int(len(all_thetas)),
        "scan_length_data_std": [[float(s.arc[0]), float(s.arc[-1])] for s in scans],
        "max_true_tip_drift_m": drift,
        "bin_edges": edges,
        "bin_labels": labels,
        "distance_median": float(np.median(dist)),
        "distance_max": float(np.max(dist)),
        "posteriors": {},
    }
    tables: dict[str, Table] = {}
    points: dict[str, dict[str, np.ndarray]] = {}
    for name in posterior_names(tip.group.bnn):
        mean, var = tip.predict(all_thetas, name)
        err = mean - truth
        e_norm = np.maximum(np.linalg.norm(err, axis=1), 1e-15)  # ratios stay finite
        s_norm = np.sqrt(var.sum(axis=1))
        per_scan_err, per_scan_dist = [], []
        for i in range(len(scans)):
            sel = which == i
            per_scan_err.append(spearman(s_norm[sel], e_norm[sel]))
            per_scan_dist.append(spearman(s_norm[sel], dist[sel]))
        table = Table(
            f"Self-motion scans ({name} posterior): true error and σ_P vs the "
            "distance from the data",
            [
                "distance [data std]",
                "points",
                "median |error| [mm]",
                "median σ_P [mm]",
                "median σ_P/|error|",
                "±2σ coverage",
            ],
            note=f"{len(scans)} scans along the null space of the true tip "
            "Jacobian (true tip fixed); error = P̃ − P_true; σ_P = predictive "
            "std incl. β⁻¹, norms over x, y, z; coverage pooled over axes.",
        )
        binned = []
        for b, label in enumerate(labels):
            sel = bins == b
            if not sel.any():
                binned.append({"bin": label, "n": 0})
                continue
            cov = sigma_coverage(GroupPrediction(truth[sel], mean[sel], var[sel], None, None))
            row = {
                "bin": label,
                "n": int(sel.sum()),
                "distance_median": float(np.median(dist[sel])),
                "error_median_mm": float(np.median(e_norm[sel]) * 1e3),
                "sigma_median_mm": float(np.median(s_norm[sel]) * 1e3),
                "ratio_median": float(np.median(s_norm[sel] / e_norm[sel])),
                "coverage_2sigma": float(np.mean(cov["2sigma"])),
            }
            binned.append(row)
            table.rows.append(
                [
                    label,
                    str(row["n"]),
                    row["error_median_mm"],
                    row["sigma_median_mm"],
                    row["ratio_median"],
                    row["coverage_2sigma"],
                ]
            )
        sigmas = [r["sigma_median_mm"] for r in binned if r["n"]]
        off = dist > off_data
        metrics["posteriors"][name] = {
            "bins": binned,
            "spearman_sigma_error_per_scan": per_scan_err,
            "spearman_sigma_error_median": median_or_none(per_scan_err),
            "spearman_sigma_distance_per_scan": per_scan_dist,
            "spearman_sigma_distance_median": median_or_none(per_scan_dist),
            "sigma_rises_monotonically": bool(np.all(np.diff(sigmas) >= 0)),
            "n_off_data": int(off.sum()),
            "ratio_median_off_data": (
                float(np.median(s_norm[off] / e_norm[off])) if off.any() else None
            ),
            "coverage_all": sigma_coverage(GroupPrediction(truth, mean, var, None, None)),
        }
        entry = metrics["posteriors"][name]
        rho = entry["spearman_sigma_error_median"]
        table.note += (
            f" Median over scans of Spearman(σ_P, |error|): "
            f"{'–' if rho is None else f'{rho:.3f}'}; binned σ_P rises "
            "monotonically with the distance: "
            f"{'yes' if entry['sigma_rises_monotonically'] else 'no'}."
        )
        tables[name] = table
        points[name] = {"distance": dist, "error_norm": e_norm, "sigma_norm": s_norm}
    return SelfMotionResult(metrics, tables, points)
