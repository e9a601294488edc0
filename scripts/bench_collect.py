"""Benchmark of the default ``collect`` (11,500 samples): wall time per phase.

Prints the time of the IK planning, the DART simulation and the store write of the
default collection, the ratio of simulated to wall time, and, as a baseline measured in
the same run, the posture IK solved per point by CasADi's IPOPT (the obvious library
alternative to the hand-written Newton-KKT solver) on the first points of the path,
extrapolated to the whole collection.

    python scripts/bench_collect.py [--ipopt-points 200]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import casadi as ca
import numpy as np
from hydra import compose, initialize_config_dir

from himpc_cli.backends.factory import make_backend
from himpc_cli.collection.circles import collection_segments
from himpc_cli.config.schema import CONF_DIR
from himpc_cli.robot.mathops import CASADI
from himpc_cli.robot.model import RobotModel
from himpc_cli.stages.collect import _as_object, plan_commands, simulate
from himpc_cli.store import ArtifactStore


def ipopt_ik_seconds(robot: RobotModel, targets: np.ndarray, weights: np.ndarray) -> float:
    """Seconds per point of IPOPT solving min h(θ) s.t. P_app(θ) = p, warm-started."""
    theta = ca.SX.sym("theta", robot.n_motors)
    target = ca.SX.sym("target", 3)
    h = 0.5 * ca.sumsqr(ca.sqrt(ca.DM(weights)) * theta / ca.DM(robot.position_bounds))
    nlp = {"x": theta, "p": target, "f": h, "g": robot.approx.tip_position(theta, CASADI) - target}
    options = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-12}
    solver = ca.nlpsol("ik", "ipopt", nlp, options)
    start = np.full(robot.n_motors, 1.0)
    t0 = time.perf_counter()
    for p in targets:
        sol = solver(
            x0=start, p=p, lbg=0, ubg=0, lbx=-robot.position_bounds, ubx=robot.position_bounds
        )
        start = np.asarray(sol["x"]).ravel()
    return (time.perf_counter() - t0) / len(targets)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ipopt-points", type=int, default=200)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as root:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="collect", overrides=[f"paths.root={root}"])
        robot = RobotModel(_as_object(cfg.robot))
        collection = _as_object(cfg.collection)
        ik_settings = _as_object(cfg.ik)
        t0 = time.perf_counter()
        segments = collection_segments(collection)
        plans = plan_commands(robot, segments, ik_settings, collection.sample_period)
        t_ik = time.perf_counter() - t0
        n_points = sum(len(p) for p in plans)
        backend = make_backend(_as_object(cfg.backend), robot, _as_object(cfg.noise), 0)
        t0 = time.perf_counter()
        frame = simulate(
            robot, backend, segments, plans, collection.sample_period, collection.approach_duration
        )
        t_sim = time.perf_counter() - t0
        sim_seconds = backend.time
        backend.close()
        store = ArtifactStore(root)
        t0 = time.perf_counter()
        frame.insert(2, "split", "train")
        store.write_dataset("ds-benchmark", frame, {"source": "benchmark"})
        t_write = time.perf_counter() - t0
        weights = np.asarray([ik_settings.posture_weights[i] for i in robot.cfg.active_motors])
        per_point = ipopt_ik_seconds(robot, segments[0].targets[: args.ipopt_points], weights)
    total = t_ik + t_sim + t_write
    print(f"samples                 {len(frame)}  (IK points incl. blends: {n_points})")
    print(f"IK planning             {t_ik:7.2f} s  ({t_ik / n_points * 1e6:.0f} us/point)")
    print(
        f"DART simulation         {t_sim:7.2f} s  ({sim_seconds:.0f} s simulated, "
        f"{sim_seconds / t_sim:.1f}x real time)"
    )
    print(f"store write             {t_write:7.2f} s")
    print(f"total                   {total:7.2f} s  (target < 60 s)")
    print(
        f"baseline: IPOPT IK      {per_point * 1e6:7.0f} us/point -> "
        f"{per_point * n_points:.1f} s for the plan; Newton-KKT is "
        f"{per_point * n_points / t_ik:.1f}x faster"
    )


if __name__ == "__main__":
    main()
