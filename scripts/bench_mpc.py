"""Solve-time benchmark of the controllers on the same states and references.

1. Runs Hi-MPC in closed loop on the DART backend along the 15 mm circle for ``--steps``
   control steps (after the approach from home to the first point) and records every
   step's measured state, previous command and path time.
2. Replays the recorded steps, each solver warm-started sequentially as in a run:
   the primary MPC alone, the full Hi-MPC step (primary + secondary + logging), and a plain
   reference formulation of the same primary problem (CasADi Opti, MX, IPOPT solved to
   convergence, warm-started from its previous solution).
3. Prints median and p95 per step and the ratios.
4. With ``--posteriors meanfield,laplace``: replays the same recorded steps with the
   primary MPC and the Hi-MPC built on each posterior of the model (both BNN groups) and
   prints their medians and the ratio to the first one.

Models: ``--model ID`` (id, unique prefix or ``latest``) from the artifact store at
``--root``; ``--model none`` uses closed-form stand-in models (``analytic_models``), whose
numbers are not representative.

    PYTHONPATH=. python scripts/bench_mpc.py --root data --model latest --steps 50 \
        --posteriors meanfield,laplace
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np

from himpc_cli.backends.config import DartBackendConfig, NoiseConfig
from himpc_cli.backends.dart import DartBackend
from himpc_cli.control import (
    ControlModels,
    ControlState,
    HiMPC,
    HiMPCConfig,
    MPCConfig,
    PathProgress,
    PrimaryMPC,
    SolverConfig,
    approach_commands,
    make_path,
)
from himpc_cli.control.models import analytic_models
from himpc_cli.control.primary import RHO_UNIT
from himpc_cli.models.artifact import LearnedModel, load_model
from himpc_cli.robot.config import RobotConfig
from himpc_cli.robot.ik import PostureIK
from himpc_cli.robot.model import RobotModel
from himpc_cli.store import ArtifactStore
from himpc_cli.tracking.setup import control_models


def load_models(robot: RobotModel, model: LearnedModel | None, posterior: str | None
                ) -> ControlModels:
    """The model's two groups with ``posterior`` (None: its default), or the stand-ins."""
    if model is None:
        return analytic_models(robot)
    return control_models(model, robot, posterior)


class OptiReference:
    """The primary problem (same cost, constraints, dynamic-model option) in CasADi Opti
    with MX and the model Functions called, solved by IPOPT to convergence."""

    def __init__(self, mpc: PrimaryMPC) -> None:
        m, N, n, dt = mpc.models, mpc.N, mpc.n, mpc.dt
        th_s = ca.SX.sym("th", n)
        tip_f = ca.Function("tip", [th_s], [m.tip_sx(th_s)])
        x_s = ca.SX.sym("x", 2 * n)
        tau_f = ca.Function("tau", [x_s], list(mpc._torque(x_s[:n], x_s[n:], None)))
        opti = ca.Opti()
        u = opti.variable(n, N)
        s = opti.variable(N)
        rho = opti.variable(n, N)
        self.theta0, self.pd, self.dpd = opti.parameter(n), opti.parameter(3, N), opti.parameter(
            3, N)
        self.lin = opti.parameter(max(mpc.problem.n_params - n - 6 * N, 1))
        lin = mpc._lin_split(self.lin) if mpc.linearised else None
        cost = 0
        theta = self.theta0
        for k in range(N):
            if lin is None:
                tau, std = tau_f(ca.vertcat(theta, u[:, k]))
            else:
                x0, t0, dtau, s0, dstd = lin
                dx = ca.vertcat(theta, u[:, k]) - x0
                tau, std = t0 + ca.mtimes(dtau, dx), s0 + ca.mtimes(dstd, dx)
            nxt = theta + u[:, k] * dt
            err = tip_f(nxt) - self.pd[:, k] - s[k] * self.dpd[:, k]
            cost += (ca.dot(mpc.w_p * err, err) + mpc.w_s * (1 - s[k]) ** 2
                     + ca.dot(mpc.w_t * tau, tau) + ca.dot(mpc.w_v * u[:, k], u[:, k])
                     + ca.dot(mpc.w_rho * rho[:, k], rho[:, k]))
            c = mpc.cfg.sigma_factor
            opti.subject_to(-mpc.tau_max - rho[:, k] <= tau - c * std)
            opti.subject_to(tau + c * std <= mpc.tau_max + rho[:, k])
            opti.subject_to(opti.bounded(-mpc.theta_max, nxt, mpc.theta_max))
            opti.subject_to(opti.bounded(-mpc.vel_max, u[:, k], mpc.vel_max))
            theta = nxt
        opti.subject_to(opti.bounded(0, s, 1))
        opti.subject_to(ca.vec(rho) >= 0)
        opti.minimize(0.5 * cost)
        opti.solver("ipopt", {"print_time": False},
                    {"print_level": 0, "sb": "yes", "tol": 1e-8, "max_iter": 500})
        self.opti, self.u, self.s, self.rho = opti, u, s, rho
        self.mpc = mpc
        self.prev: tuple | None = None

    def solve(self, theta0: np.ndarray, pd: np.ndarray, dpd: np.ndarray, lin: np.ndarray
              ) -> tuple[float, bool, float]:
        o = self.opti
        o.set_value(self.theta0, theta0)
        o.set_value(self.pd, pd.T)
        o.set_value(self.dpd, dpd.T)
        o.set_value(self.lin, lin if lin.size else np.zeros(1))
        if self.prev is not None:
            for var, val in zip((self.u, self.s, self.rho), self.prev, strict=True):
                o.set_initial(var, val)
        else:
            o.set_initial(self.s, 1)
        start = time.perf_counter()
        try:
            sol = o.solve()
            ok = True
            self.prev = tuple(sol.value(v) for v in (self.u, self.s, self.rho))
            cost = float(sol.value(o.f))
        except RuntimeError:
            ok, cost = False, float("nan")
        return time.perf_counter() - start, ok, cost


def record(robot: RobotModel, models: ControlModels, cfg: HiMPCConfig, steps: int,
           ) -> tuple[list, list]:
    """Closed loop on DART; returns per step (state, tau) and the Hi-MPC step times."""
    backend = DartBackend(robot, DartBackendConfig(servo_stiffness=[5e4] * 7,
                                                   servo_damping=[300.0] * 7), NoiseConfig(), 0)
    path = make_path("circle")
    ik = PostureIK(robot.approx, robot.position_bounds)
    start = ik.solve_path(path.position(0.0).reshape(1, 3), np.zeros(5), far_start=True)[0]
    obs, cmd = backend.reset(), np.zeros(5)
    for c in approach_commands(np.zeros(5), start, cfg.primary.dt, robot.velocity_bounds):
        obs, cmd = backend.step(c, cfg.primary.dt), c
    ctl = HiMPC(models, cfg)
    progress = PathProgress(path)
    recorded, times = [], []
    for _ in range(steps):
        state = ControlState.from_observation(obs, cmd)
        recorded.append((state, progress.tau))
        decision = ctl.step(state, progress)
        times.append(decision.step_time)
        obs, cmd = backend.step(decision.theta_cmd, cfg.primary.dt), decision.theta_cmd
        progress.advance(decision.s, cfg.primary.dt)
    return recorded, times


def stats(name: str, t: np.ndarray) -> tuple[float, float]:
    med, p95 = float(np.median(t)) * 1e3, float(np.percentile(t, 95)) * 1e3
    print(f"{name:<34s} median {med:8.2f} ms   p95 {p95:8.2f} ms   max {t.max() * 1e3:8.2f} ms")
    return med, p95


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default="data", help="artifact store (paths.root)")
    ap.add_argument("--model", default="latest", help="model id/prefix/latest, or none")
    ap.add_argument("--posteriors", default="",
                    help="comma-separated posteriors to compare (e.g. meanfield,laplace)")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--dynamic-model", default="linearised", choices=["linearised", "full"])
    ap.add_argument("--qp-solver", default="daqp", choices=["daqp", "qrqp", "osqp", "proxqp"])
    ap.add_argument("--max-iterations", type=int, default=3, help="SQP iterations per step")
    ap.add_argument("--skip-opti", action="store_true")
    args = ap.parse_args()
    robot = RobotModel(RobotConfig(joint_damping=[100, 120, 120, 120, 120, 250, 250]))
    model = (None if args.model == "none"
             else load_model(ArtifactStore(args.root), args.model))
    posteriors = [p for p in args.posteriors.split(",") if p] or [None]
    models = load_models(robot, model, posteriors[0])
    def mpc_config() -> MPCConfig:
        return MPCConfig(dynamic_model=args.dynamic_model,
                         solver=SolverConfig(qp_solver=args.qp_solver,
                                             max_iterations=args.max_iterations))

    mpc_cfg = mpc_config()
    cfg = HiMPCConfig(primary=mpc_cfg, secondary=mpc_config())
    recorded, _ = record(robot, models, cfg, args.steps)
    path = make_path("circle")
    N, dt = mpc_cfg.horizon, mpc_cfg.dt

    primary = PrimaryMPC(models, mpc_cfg)
    himpc = HiMPC(models, cfg)
    opti = None if args.skip_opti else OptiReference(PrimaryMPC(models, mpc_cfg))
    t_prim, t_him, t_opti, gaps = [], [], [], []
    for state, tau in recorded:
        progress = PathProgress(path, tau=tau)
        pd, dpd = progress.reference(N, dt, primary.predicted_scaling())
        start = time.perf_counter()
        sol = primary.solve(state.theta, pd, dpd, state.theta_dot)
        t_prim.append(time.perf_counter() - start)
        t_him.append(himpc.step(state, PathProgress(path, tau=tau)).step_time)
        if opti is not None:
            elapsed, ok, cost = opti.solve(state.theta, pd, dpd, primary.last_lin)
            t_opti.append(elapsed)
            if ok:
                gaps.append(sol.cost - cost)
    print(f"{len(recorded)} closed-loop steps on the 15 mm circle (DART), N = {N}, dt = {dt}"
          f" s, dynamic model {args.dynamic_model}, solver {mpc_cfg.solver.method}/"
          f"{mpc_cfg.solver.qp_solver}, <= {mpc_cfg.solver.max_iterations} SQP iterations")
    pm, pp = stats("primary MPC (GN-SQP)", np.asarray(t_prim))
    hm, hp = stats("Hi-MPC step (primary+secondary)", np.asarray(t_him))
    if t_opti:
        om, op = stats("Opti + IPOPT (primary, converged)", np.asarray(t_opti))
        print(f"ratios: Opti/primary median {om / pm:.1f}x (p95 {op / pp:.1f}x), "
              f"Opti/Hi-MPC median {om / hm:.1f}x; Hi-MPC/primary {hm / pm:.2f}x")
        if gaps:
            g = np.asarray(gaps)
            print(f"cost gap GN-SQP - IPOPT (same problem): median {np.median(g):.3g}, "
                  f"max {g.max():.3g} (ρ unit {RHO_UNIT:g} τ_M)")
    if len(posteriors) > 1:
        compare_posteriors(robot, model, posteriors, recorded, mpc_cfg, cfg)


def compare_posteriors(robot: RobotModel, model: LearnedModel | None, posteriors: list,
                       recorded: list, mpc_cfg: MPCConfig, cfg: HiMPCConfig) -> None:
    """Primary and Hi-MPC step times on the recorded steps for each posterior."""
    path = make_path("circle")
    N, dt = mpc_cfg.horizon, mpc_cfg.dt
    base: tuple[float, float] | None = None
    for post in posteriors:
        start = time.perf_counter()
        models = load_models(robot, model, post)
        primary, himpc = PrimaryMPC(models, mpc_cfg), HiMPC(models, cfg)
        build = time.perf_counter() - start
        t_prim, t_him = [], []
        for state, tau in recorded:
            progress = PathProgress(path, tau=tau)
            pd, dpd = progress.reference(N, dt, primary.predicted_scaling())
            start = time.perf_counter()
            primary.solve(state.theta, pd, dpd, state.theta_dot)
            t_prim.append(time.perf_counter() - start)
            t_him.append(himpc.step(state, PathProgress(path, tau=tau)).step_time)
        print(f"posterior {post}: models + MPC build {build:.1f} s")
        pm, _ = stats(f"  primary MPC ({post})", np.asarray(t_prim))
        hm, _ = stats(f"  Hi-MPC step ({post})", np.asarray(t_him))
        if base is None:
            base = (pm, hm)
        else:
            print(f"  ratio {post}/{posteriors[0]}: primary {pm / base[0]:.2f}x, "
                  f"Hi-MPC {hm / base[1]:.2f}x")


if __name__ == "__main__":
    main()
