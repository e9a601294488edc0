"""The learned model's tip Jacobian against the robot's along a tracking run (issue 27).

For every ``--every``-th tracking step of a stored run (the measured motor positions θ
[rad] of its ``/motors`` log topic, phase ``track``), the tip Jacobians ∂P/∂θ [mm/rad]
(3, n) of the run's BNN-corrected model P̃ (its ``posterior``) and of the robot's own
kinematics (``robot.true``: the DART robot the emulator plays) are taken by central
differences of step ``--step`` [rad]; printed are their mean singular values and the
mean |∂P/∂θ · v| [mm/rad] per axis of the true tip along v, the model's self-motion
(the right singular vector of its smallest singular value)::

    python scripts/real_jacobian_check.py --root /tmp/s16/real/store run-251d1f92a46d

A model whose singular values are far from the robot's, or along whose self-motion the
true tip moves, corrects its own prediction with the wrong posture change (tip
feedback) and lets the secondary MPC move the true tip while it lowers σ_P.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np


def motor_positions(run_dir: Path) -> np.ndarray:
    """θ [rad] (steps, n) of the tracking steps of the run in ``run_dir``."""
    from mcap.reader import make_reader

    rows = []
    with open(run_dir / "log.mcap", "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=["/motors"]):
            record = json.loads(message.data)
            if record.get("phase") == "track":
                theta = record["theta"]
                rows.append(list(theta.values()) if isinstance(theta, dict) else theta)
    return np.asarray(rows, float)


def jacobian(tip: Callable[[np.ndarray], np.ndarray], theta: np.ndarray, step: float) -> np.ndarray:
    """∂P/∂θ [mm/rad] (3, n) of ``tip`` (θ [rad] (n,) → P [m] (3,)) by central differences."""
    columns = [
        (tip(theta + e * step) - tip(theta - e * step)) / (2.0 * step) for e in np.eye(theta.size)
    ]
    return np.array(columns).T * 1e3


def compare(
    model_tip: Callable[[np.ndarray], np.ndarray],
    true_tip: Callable[[np.ndarray], np.ndarray],
    thetas: np.ndarray,
    step: float,
) -> dict[str, list[float]]:
    """Mean singular values [mm/rad] of both Jacobians over ``thetas`` (k, n) and the mean
    |true tip motion| [mm/rad] (3,) along the model's self-motion."""
    sv_model, sv_true, along = [], [], []
    for theta in thetas:
        jm, jt = jacobian(model_tip, theta, step), jacobian(true_tip, theta, step)
        sv_model.append(np.linalg.svd(jm, compute_uv=False))
        sv_true.append(np.linalg.svd(jt, compute_uv=False))
        along.append(np.abs(jt @ np.linalg.svd(jm)[2][-1]))
    return {
        "model_singular_values_mm_per_rad": np.mean(sv_model, axis=0).tolist(),
        "true_singular_values_mm_per_rad": np.mean(sv_true, axis=0).tolist(),
        "true_tip_along_model_self_motion_mm_per_rad": np.mean(along, axis=0).tolist(),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run ids (run-...) in the store")
    parser.add_argument("--root", required=True, help="artifact store (paths.root)")
    parser.add_argument("--every", type=int, default=5, help="every k-th tracking step [-]")
    parser.add_argument("--step", type=float, default=1e-3, help="difference step [rad]")
    args = parser.parse_args(argv)
    if args.every < 1 or not args.step > 0.0:
        print("error: --every must be >= 1 and --step > 0", file=sys.stderr)
        return 2
    from omegaconf import OmegaConf

    from himpc_cli.models.artifact import load_model
    from himpc_cli.store import ArtifactStore
    from himpc_cli.tracking.setup import control_models, lineage_of

    store = ArtifactStore(args.root)
    for run in args.runs:
        run_dir = Path(store.path("runs", run))
        if not (run_dir / "config.yaml").is_file():
            print(f"error: no run {run} in {args.root}", file=sys.stderr)
            return 2
        cfg = OmegaConf.load(run_dir / "config.yaml")
        model = load_model(store, str(cfg.model))
        robot = lineage_of(model).robot  # the robot of the model's data
        models = control_models(model, robot, cfg.get("posterior"))
        result = compare(
            lambda t, m=models: m.tip_numeric(t)[0],
            lambda t, r=robot: r.true.tip_positions(np.atleast_2d(t))[0],
            motor_positions(run_dir)[:: args.every],
            args.step,
        )
        print(run, json.dumps({k: [round(v, 3) for v in vs] for k, vs in result.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
