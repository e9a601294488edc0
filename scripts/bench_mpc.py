"""Solve-time benchmark of the MPCs on the same recorded closed-loop states.

1. Runs the default Hi-MPC (the ``controller=himpc`` defaults: the paper's weights read in
   mm, this project's SQP) in closed loop on the DART backend along the 15 mm circle for
   ``--steps`` control steps, after the approach to the start posture on the path, and
   records every step's measured state, previous command and path time.
2. Replays the recorded steps, each controller warm-started sequentially as in a run:
   the primary MPC alone, the full Hi-MPC step (primary + secondary + logging), and the
   same Hi-MPC with both MPCs solved to convergence by IPOPT on the same SX problems (the
   baseline of the ratios).
3. Prints median, p95 and max per step, the ratios, the secondary's solver statuses, its
   task-equality violation and the largest plan difference to IPOPT's solution.
4. With ``--qp-solvers casadi_daqp`` (or qrqp, ...): the same Hi-MPC replay with the QPs
   of both MPCs by that solver, its median and the ratio to the configured one.
5. With ``--posteriors laplace,meanfield``: the same replay for each posterior of the
   kinematic group, medians and the
   ratio to the first. The default is the track stage's ``posterior``; the dynamic
   group's is the track stage's ``dynamic_posterior`` unless ``--dynamic-posterior``.
6. Compiled and interpreted side by side: the default Hi-MPC with its per-iteration
   functions as compiled C (``controller.compiled``, cached under ``<root>/.compiled/``;
   ``--compiled off`` skips it) replayed interleaved with the interpreted one (the
   recording and the IPOPT baseline use the interpreted models), wall and CPU time per
   step, the ratios, the largest command difference, and the build time of the
   compiled functions (compiler runs and cache loads). ``--horizons 5,10,20,40``: the
   compiled Hi-MPC replayed at each horizon N (the N-scaling table).
7. Everything runs with numpy's BLAS held to ``--blas-threads`` (default: the track
   stage's ``run.blas_threads``); the Hi-MPC replay is repeated with the library's
   default thread count for the ratio.
8. This machine's speed drifts by up to 1.5x within minutes, so the replays of our
   controller and of its variants (BLAS threads, QP solvers, posteriors) run in
   ``--rounds`` interleaved rounds (A, B, ..., A, B, ...), and each step's time is its
   median over the rounds: every figure and ratio is then read over the same spells.
   IPOPT (about 40x slower) is replayed once.

The model comes from the artifact store (``--root``, ``--model id|prefix|latest``), the
robot and noise from its lineage (the config its data was collected with).

    PYTHONPATH=. python scripts/bench_mpc.py --root data --model latest --steps 50
"""

from __future__ import annotations

import argparse
import copy
import time
from collections import Counter
from collections.abc import Callable

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from himpc_cli.backends.config import DartBackendConfig
from himpc_cli.backends.dart import DartBackend
from himpc_cli.config.schema import TrackStageConfig
from himpc_cli.control import (
    ControlModels,
    ControlState,
    HiMPC,
    HiMPCConfig,
    PathProgress,
    approach_commands,
    make_path,
)
from himpc_cli.control.compiled import CACHE_FOLDER, make_compiler
from himpc_cli.control.config import SolverConfig
from himpc_cli.models.artifact import LearnedModel, load_model
from himpc_cli.store import ArtifactStore
from himpc_cli.tracking.config import ControllerConfig, TrackSettings
from himpc_cli.tracking.setup import (
    Lineage,
    check_workspace,
    control_models,
    lineage_of,
    start_posture,
)


def record(lineage: Lineage, models: ControlModels, cfg: HiMPCConfig, steps: int) -> list:
    """Closed loop on DART from the start posture; returns per step (state, τ)."""
    robot, dt = lineage.robot, cfg.primary.dt
    backend = DartBackend(robot, DartBackendConfig(), lineage.noise, 0)
    path = make_path("circle")
    settings = TrackSettings()
    guess = check_workspace(path, robot, 0.0)
    start, _ = start_posture(path, robot, models, guess, settings)
    obs, cmd = backend.reset(), np.zeros(robot.n_motors)
    for c in approach_commands(
        obs.theta, start, dt, robot.velocity_bounds, settings.approach_speed
    ):
        obs, cmd = backend.step(c, dt), c
    ctl = HiMPC(models, cfg)
    progress = PathProgress(path)
    recorded = []
    for _ in range(steps):
        state = ControlState.from_observation(obs, cmd)
        recorded.append((state, progress.tau))
        decision = ctl.step(state, progress)
        obs, cmd = backend.step(decision.theta_cmd, dt), decision.theta_cmd
        progress.advance(decision.s, dt)
    backend.close()
    return recorded


def ipopt_config(cfg: HiMPCConfig) -> HiMPCConfig:
    """``cfg`` with both MPCs solved by IPOPT to convergence (tol 1e-8)."""
    out = copy.deepcopy(cfg)
    for mpc in (out.primary, out.secondary):
        mpc.solver = SolverConfig(method="ipopt")
    return out


def replay(models: ControlModels, cfg: HiMPCConfig, recorded: list) -> dict:
    """Step times and outcomes of a controller replayed on the recorded steps."""
    path = make_path("circle")
    ctl = HiMPC(models, cfg)
    out: dict = {
        "step": [],
        "primary": [],
        "secondary": [],
        "status": Counter(),
        "violation": [],
        "plans": [],
    }
    out["cpu"] = []
    for state, tau in recorded:
        cpu = time.process_time()
        d = ctl.step(state, PathProgress(path, tau=tau))
        out["cpu"].append(time.process_time() - cpu)
        out["step"].append(d.step_time)
        out["primary"].append(d.primary_time)
        out["secondary"].append(d.secondary_time)
        out["status"][str(d.secondary_status)] += 1
        out["violation"].append(d.secondary_violation)
        out["plans"].append(d.theta_cmd)
    return out


def interleaved(variants: dict[str, Callable[[], dict]], rounds: int) -> dict[str, dict]:
    """Each variant's ``replay`` run ``rounds`` times, the variants alternating within
    every round; the times ("step", "primary", "secondary") are each step's median over
    the rounds, the outcomes those of the first round (replays are deterministic)."""
    runs: dict[str, list[dict]] = {name: [] for name in variants}
    for _ in range(max(1, rounds)):
        for name, run in variants.items():
            runs[name].append(run())
    out = {}
    for name, results in runs.items():
        combined = dict(results[0])
        for key in ("step", "primary", "secondary", "cpu"):
            combined[key] = list(np.nanmedian(np.array([r[key] for r in results], float), 0))
        out[name] = combined
    return out


def stats(name: str, t: list[float]) -> float:
    """Print median, p95 and max of times ``t`` [s] in ms; returns the median [ms]."""
    return stats_p95(name, t)[0]


def stats_p95(name: str, t: list[float]) -> tuple[float, float]:
    """As ``stats``; returns (median, p95) [ms]."""
    a = np.asarray(t, float) * 1e3
    med, p95 = float(np.nanmedian(a)), float(np.nanpercentile(a, 95))
    print(f"{name:<42s} median {med:8.2f} ms   p95 {p95:8.2f} ms   max {np.nanmax(a):8.2f} ms")
    return med, p95


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default="data", help="artifact store (paths.root)")
    ap.add_argument("--model", default="latest", help="model id, unique prefix or latest")
    ap.add_argument(
        "--posteriors",
        default=str(TrackStageConfig().posterior),
        help="comma-separated posteriors to compare (e.g. meanfield,laplace)",
    )
    ap.add_argument(
        "--dynamic-posterior",
        default=TrackStageConfig().dynamic_posterior,
        help="posterior of the dynamic group (σ_τ); default the track stage's "
        "(unset: each compared posterior's own)",
    )
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="interleaved replays of our controller and its variants; each "
        "step's time is its median over the rounds",
    )
    ap.add_argument("--skip-ipopt", action="store_true")
    ap.add_argument(
        "--compiled",
        default="auto",
        choices=("auto", "on", "off"),
        help="the compiled Hi-MPC beside the interpreted one (controller.compiled; off: "
        "interpreted only)",
    )
    ap.add_argument(
        "--compile-flags", default="-O2", help="C compiler flags (controller.compile_flags)"
    )
    ap.add_argument(
        "--horizons",
        default="",
        help="comma-separated horizons N for the N-scaling table of the compiled Hi-MPC "
        "(e.g. 5,10,20,40; empty: none)",
    )
    ap.add_argument(
        "--qp-solvers",
        default="",
        help="comma-separated other QP solvers of gn_sqp to replay beside the "
        "configured one (e.g. casadi_daqp: CasADi's daqp plugin)",
    )
    ap.add_argument(
        "--blas-threads",
        type=int,
        default=TrackSettings().blas_threads,
        help="numpy's BLAS threads while replaying (run.blas_threads of track; "
        "0: the library default); the default is also replayed for the ratio",
    )
    args = ap.parse_args()
    default = max(
        (i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"), default=1
    )
    with threadpool_limits(limits=args.blas_threads or None, user_api="blas"):
        _compare(args, default)


def _compare(args: argparse.Namespace, default_threads: int) -> None:
    model: LearnedModel = load_model(ArtifactStore(args.root), args.model)
    lineage = lineage_of(model)
    cfg = ControllerConfig().himpc_config()
    posteriors = [p for p in args.posteriors.split(",") if p] or [None]
    dynamic = args.dynamic_posterior
    models = control_models(model, lineage.robot, posteriors[0], dynamic)
    recorded = record(lineage, models, cfg, args.steps)
    print(
        f"model {model.model_id}: {len(recorded)} closed-loop steps on the 15 mm circle "
        f"(DART), N = {cfg.primary.horizon}, dt = {cfg.primary.dt} s, weights read in "
        f"{cfg.primary.weights.length_unit}, posteriors {posteriors[0]} (σ_P) / "
        f"{dynamic or posteriors[0]} (σ_τ)"
    )
    variants: dict[str, Callable[[], dict]] = {"ours": lambda: replay(models, cfg, recorded)}
    store = ArtifactStore(args.root)
    compiler = make_compiler(
        args.compiled,
        store.root / CACHE_FOLDER / model.model_id,
        args.compile_flags.split(),
    )
    compiled_models = None
    if compiler is not None:
        start = time.perf_counter()
        compiled_models = control_models(model, lineage.robot, posteriors[0], dynamic, compiler)
        HiMPC(compiled_models, cfg)  # builds (or loads) every compiled function
        built = time.perf_counter() - start
        runs = [r for r in compiler.records if not r.cached]
        print(
            f"compiled: {len(compiler.records)} functions, {len(runs)} built by the C compiler "
            f"in {compiler.build_seconds:.1f} s ({' '.join(compiler.flags)}), "
            f"{len(compiler.records) - len(runs)} loaded from the cache; controller "
            f"construction {built:.1f} s"
        )
        variants["compiled"] = lambda: replay(compiled_models, cfg, recorded)
    if args.blas_threads and args.blas_threads != default_threads:

        def blas_default() -> dict:
            with threadpool_limits(limits=default_threads, user_api="blas"):
                return replay(models, cfg, recorded)

        variants["blas"] = blas_default
    for name in [q for q in args.qp_solvers.split(",") if q]:
        other_cfg = copy.deepcopy(cfg)
        for mpc in (other_cfg.primary, other_cfg.secondary):
            mpc.solver.qp_solver = name
        variants[f"qp:{name}"] = lambda c=other_cfg: replay(models, c, recorded)
    for post in posteriors[1:]:
        start = time.perf_counter()
        other = control_models(model, lineage.robot, post, dynamic)
        print(f"posterior {post}: models built in {time.perf_counter() - start:.1f} s")
        variants[f"posterior:{post}"] = lambda m=other: replay(m, cfg, recorded)
    results = interleaved(variants, args.rounds)
    ours = results["ours"]
    print(f"step times: median over {max(1, args.rounds)} interleaved rounds per step")
    sm = stats("primary MPC (SQP)", ours["primary"])
    hm, hp = stats_p95("Hi-MPC step (primary + secondary + log)", ours["step"])
    stats("  of which the secondary", ours["secondary"])
    viol = np.nanmax(np.asarray(ours["violation"], float))
    print(
        f"secondary statuses {dict(ours['status'])}; largest task-equality / constraint "
        f"violation {viol:.2g} (scaled, mm rows)"
    )
    stats("  CPU time of a step", ours["cpu"])
    cm = cp = None
    if "compiled" in results:
        comp = results["compiled"]
        cm, cp = stats_p95("compiled Hi-MPC step", comp["step"])
        stats("  CPU time of a step (compiled)", comp["cpu"])
        stats("  primary MPC (compiled)", comp["primary"])
        gap = np.max(np.abs(np.asarray(ours["plans"]) - np.asarray(comp["plans"])))
        print(
            f"ratios interpreted / compiled: median {hm / cm:.2f}x, p95 {hp / cp:.2f}x; "
            f"secondary statuses (compiled) {dict(comp['status'])}; largest command "
            f"difference {gap:.3g} rad"
        )
    if not args.skip_ipopt:
        ref = replay(models, ipopt_config(cfg), recorded)
        im = stats("Hi-MPC step, both MPCs by IPOPT", ref["step"])
        if cm is not None:
            print(f"ratio IPOPT / compiled Hi-MPC step: {im / cm:.1f}x")
        stats("  of which the secondary (IPOPT)", ref["secondary"])
        gap = np.max(np.abs(np.asarray(ours["plans"]) - np.asarray(ref["plans"])))
        print(f"IPOPT statuses {dict(ref['status'])}; largest command difference {gap:.3g} rad")
        print(
            f"ratios: IPOPT / ours, Hi-MPC step {im / hm:.1f}x; ours Hi-MPC / primary "
            f"{hm / sm:.2f}x"
        )
    horizons = [int(h) for h in args.horizons.split(",") if h]
    if horizons:
        if compiler is None:
            print("N-scaling: interpreted (no compiler)")
        print("N-scaling of the Hi-MPC step (compiled unless stated):")
        medians: dict[int, float] = {}
        for n in horizons:
            cfg_n = copy.deepcopy(cfg)
            cfg_n.primary.horizon = cfg_n.secondary.horizon = n
            models_n = control_models(model, lineage.robot, posteriors[0], dynamic, compiler)
            before = 0.0 if compiler is None else compiler.build_seconds
            start = time.perf_counter()
            HiMPC(models_n, cfg_n)
            built = time.perf_counter() - start
            build = 0.0 if compiler is None else compiler.build_seconds - before
            res = interleaved({"n": lambda c=cfg_n, m=models_n: replay(m, c, recorded)}, 1)["n"]
            medians[n], _ = stats_p95(
                f"  N = {n:3d} (construction {built:5.1f} s, C compiler {build:5.1f} s)",
                res["step"],
            )
            print(f"    secondary statuses {dict(res['status'])}")
        if 10 in medians:
            ratios = ", ".join(f"N={n}: {m / medians[10]:.2f}x" for n, m in medians.items())
            print(f"  median step relative to N = 10: {ratios}")
    if "blas" in results:
        om = stats(
            f"  Hi-MPC step (BLAS default, {default_threads} threads)", results["blas"]["step"]
        )
        print(f"  ratio BLAS default / {args.blas_threads} thread(s): {om / hm:.2f}x")
    for key, res in results.items():
        if key.startswith("qp:"):
            name = key[3:]
            om = stats(f"  Hi-MPC step (QPs by {name})", res["step"])
            gap = np.max(np.abs(np.asarray(ours["plans"]) - np.asarray(res["plans"])))
            print(
                f"  ratio {name}/{cfg.primary.solver.qp_solver}: {om / hm:.2f}x; secondary "
                f"statuses {dict(res['status'])}; largest command difference {gap:.3g} rad"
            )
        elif key.startswith("posterior:"):
            post = key[len("posterior:") :]
            om = stats(f"  Hi-MPC step ({post})", res["step"])
            print(
                f"  ratio {post}/{posteriors[0] or 'default'}: {om / hm:.2f}x; secondary "
                f"statuses {dict(res['status'])}"
            )


if __name__ == "__main__":
    main()
