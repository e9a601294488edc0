"""Compiled control functions (``control/compiled.py``): the checked cache, the fallback
without a compiler, and (slow: C builds) the compiled Hi-MPC functions equal to the
interpreted ones on the same inputs."""

from __future__ import annotations

import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from himpc_cli.control.compiled import (
    CompileError,
    FunctionCompiler,
    make_compiler,
)

HAS_CC = shutil.which("gcc") is not None
needs_cc = pytest.mark.skipif(not HAS_CC, reason="no C compiler (gcc) on PATH")


def tiny_function(scale: float = 2.0) -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function("tiny", [x], [scale * ca.sin(x) + ca.dot(x, x)])


@needs_cc
def test_compiled_equals_interpreted_and_the_cache_is_reused(tmp_path: Path, monkeypatch) -> None:
    """The compiled Function gives the interpreted values; a second compiler on the same
    cache loads the library without running the C compiler."""
    fn = tiny_function()
    first = FunctionCompiler(tmp_path)
    compiled = first.compile(fn)
    x = np.array([0.3, -1.2, 2.5])
    np.testing.assert_allclose(np.asarray(compiled(x)), np.asarray(fn(x)), rtol=1e-14)
    assert [r.cached for r in first.records] == [False]
    assert len(list(tmp_path.glob("tiny-*.so"))) == 1

    second = FunctionCompiler(tmp_path)
    monkeypatch.setattr(
        FunctionCompiler, "_build", lambda *a: pytest.fail("the C compiler ran again")
    )
    again = second.compile(fn)
    assert [r.cached for r in second.records] == [True]
    assert second.build_seconds == 0.0
    np.testing.assert_allclose(np.asarray(again(x)), np.asarray(fn(x)), rtol=1e-14)


@needs_cc
def test_key_changes_with_the_function_and_the_flags(tmp_path: Path) -> None:
    """Another model constant or other flags give another library (never a stale one)."""
    a = FunctionCompiler(tmp_path, flags=("-O2",))
    b = FunctionCompiler(tmp_path, flags=("-O1",))
    assert a.key("source") != b.key("source")
    assert a.key("source") != a.key("source 2")
    a.compile(tiny_function(2.0))
    a.compile(tiny_function(3.0))
    assert len(list(tmp_path.glob("tiny-*.so"))) == 2


@needs_cc
def test_corrupt_cached_library_is_rebuilt_not_loaded(tmp_path: Path) -> None:
    """A cached library whose content no longer matches its hash is rebuilt (with a
    note), and the rebuilt one computes the right values."""
    fn = tiny_function()
    FunctionCompiler(tmp_path).compile(fn)
    (library,) = tmp_path.glob("tiny-*.so")
    library.write_bytes(b"not a shared library")
    notes: list[str] = []
    compiler = FunctionCompiler(tmp_path, note=notes.append)
    compiled = compiler.compile(fn)
    assert [r.cached for r in compiler.records] == [False]
    assert notes and "does not match its hash" in notes[0]
    x = np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(np.asarray(compiled(x)), np.asarray(fn(x)), rtol=1e-14)
    # a missing hash file counts as corrupt too
    library.with_suffix(".sha256").unlink()
    notes.clear()
    FunctionCompiler(tmp_path, note=notes.append).compile(fn)
    assert notes and "rebuilt" in notes[0]


def test_no_compiler_falls_back_or_fails_clearly(tmp_path: Path, capsys) -> None:
    """``auto`` without a C compiler: the interpreted path with a one-line note; ``on``:
    a one-line error; ``off``: interpreted without looking for one."""
    assert make_compiler("auto", tmp_path, compiler="no-such-cc-himpc") is None
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-cc-himpc" in err[0] and "interpreted" in err[0]
    with pytest.raises(CompileError, match="no C compiler 'no-such-cc-himpc'"):
        make_compiler("on", tmp_path, compiler="no-such-cc-himpc")
    assert make_compiler("off", tmp_path, compiler="no-such-cc-himpc") is None
    with pytest.raises(ValueError, match="compiled must be one of auto, on, off"):
        make_compiler("yes", tmp_path)
    assert not any(tmp_path.iterdir())


def test_failed_build_is_one_line_and_leaves_no_library(tmp_path: Path) -> None:
    """A compiler that fails on the source gives a one-line CompileError and leaves no
    library or temporary file in the cache."""
    cc = tmp_path / "broken-cc"
    cc.write_text(
        '#!/bin/sh\n[ "$1" = --version ] && echo "broken 1.0" && exit 0\n'
        'echo "error: broken" >&2\nexit 1\n'
    )
    cc.chmod(0o755)
    cache = tmp_path / "cache"
    compiler = FunctionCompiler(cache, compiler=str(cc))
    with pytest.raises(CompileError, match="failed on tiny.c .exit 1.: error: broken"):
        compiler.compile(tiny_function())
    assert not cache.exists() or not list(cache.iterdir())
    # compiled=auto: the same failure leaves the Function interpreted, with a note
    notes: list[str] = []
    auto = FunctionCompiler(cache, compiler=str(cc), fallback=True, note=notes.append)
    fn = tiny_function()
    assert auto.compile(fn) is fn
    assert len(notes) == 1 and "runs interpreted" in notes[0]


def test_controller_setting_is_not_part_of_the_run_id() -> None:
    """``controller.compiled`` changes how, not what, the controller computes: the run
    identity of a controller leaves it out."""
    from dataclasses import asdict

    from himpc_cli.tracking.config import ControllerConfig

    on, off = ControllerConfig(compiled="on"), ControllerConfig(compiled="off")
    assert on.effective(asdict(on)) == off.effective(asdict(off))


# ----------------------------------------------------------------- slow: C builds
@pytest.fixture(scope="module")
def compiled_pair(tmp_path_factory):
    """(interpreted, compiled) Hi-MPC of tiny trained Laplace groups, horizon 4."""
    from himpc_cli.bnn import BNNSpec, TrainConfig, fit_laplace, train_bnn_group
    from himpc_cli.control import ControlModels, HiMPC, HiMPCConfig, MPCConfig
    from himpc_cli.control.config import secondary_defaults
    from himpc_cli.robot.config import RobotConfig
    from himpc_cli.robot.model import RobotModel

    robot = RobotModel(RobotConfig(link_lengths=[0.003, 0.008, 0.010, 0.008, 0.010, 0.006, 0.005]))
    theta_nom = np.array([43.27, -3.09, -12.69, 35.36, -6.46])
    rng = np.random.default_rng(0)
    theta = theta_nom + rng.normal(size=(200, 5)) * np.array([20, 1, 1, 2, 2])
    theta_dot = rng.normal(size=(200, 5))
    p_err = robot.true.tip_positions(theta) - robot.approx.tip_positions(theta)
    tau = 0.2 * theta_dot + 0.01 * rng.normal(size=(200, 5))
    tc = TrainConfig(max_epochs=5, batch_size=64, progress=False, min_train_samples=20)
    kin = train_bnn_group(theta, p_err, BNNSpec(5, (8,), 3, noise_var=1e-8), tc, seed=0)
    dyn = train_bnn_group(
        np.hstack([theta, theta_dot]), tau, BNNSpec(10, (8, 4), 5, noise_var=1e-4), tc, seed=0
    )
    kin = fit_laplace(kin, theta, p_err)
    dyn = fit_laplace(dyn, np.hstack([theta, theta_dot]), tau)
    prim = MPCConfig(horizon=4)
    sec = secondary_defaults()
    sec.horizon = 4
    cfg = HiMPCConfig(primary=prim, secondary=sec)
    compiler = FunctionCompiler(tmp_path_factory.mktemp("compiled"))
    plain = ControlModels(robot, kin, dyn, posterior="laplace")
    fast = ControlModels(robot, kin, dyn, posterior="laplace", compiler=compiler)
    return HiMPC(plain, cfg), HiMPC(fast, cfg), theta_nom, compiler


def close(a, b, rtol: float = 1e-12) -> None:
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(float(np.max(np.abs(a), initial=0.0)), 1e-300)
    np.testing.assert_allclose(b, a, rtol=0, atol=rtol * scale)


@pytest.mark.slow
@needs_cc
def test_compiled_functions_equal_the_interpreted_ones(compiled_pair) -> None:
    """On the same inputs, every per-iteration function of both MPCs (QP data, values,
    numeric σ_P² rows, curvature, the BNN sweeps) agrees to 1e-12 of its scale."""
    plain, fast, theta_nom, compiler = compiled_pair
    assert compiler.records and all(not r.cached for r in compiler.records)
    n, n_h = 5, 4
    rng = np.random.default_rng(3)
    for a, b in ((plain.primary, fast.primary), (plain.secondary, fast.secondary)):
        nx, n_p = a.problem.nx, a.problem.n_params
        x = 0.1 * rng.standard_normal(nx)
        lin = a.linearisation_params(theta_nom, np.zeros(n))
        p = np.concatenate([theta_nom, 1e-3 * rng.standard_normal(n_p - n - lin.size), lin])
        for u, v in zip(a.solver._qp_data(x, p)[:4], b.solver._qp_data(x, p)[:4], strict=True):
            close(u, v)
        assert a.solver._values(x, p)[0] == pytest.approx(b.solver._values(x, p)[0], rel=1e-12)
        if a.problem.curvature is not None:
            lam = rng.standard_normal(a.problem.ng)
            close(a.problem.curvature(x, p, lam), b.problem.curvature(x, p, lam))
    th = theta_nom[:, None] + rng.standard_normal((n, n_h))
    xs = np.vstack([th, rng.standard_normal((n, n_h))])
    for grp, pts in (("kin", th), ("dyn", xs)):
        ba, bb = getattr(plain.models, grp).var_batch, getattr(fast.models, grp).var_batch
        for u, v in zip(ba.mean_jacobian_var(pts), bb.mean_jacobian_var(pts), strict=True):
            close(u, v)
    ka, kb = plain.models.kin.var_batch, fast.models.kin.var_batch
    for u, v in zip(ka.derivatives(th), kb.derivatives(th), strict=True):
        close(u, v)
    close(ka.mean_hessian(th), kb.mean_hessian(th))


@pytest.mark.slow
@needs_cc
def test_compiled_steps_follow_the_interpreted_ones(compiled_pair) -> None:
    """Closed-loop steps from the same states: the same plans (to round-off)."""
    from himpc_cli.control import ControlState, PathProgress, make_path

    plain, fast, theta_nom, _ = compiled_pair
    plain.reset()
    fast.reset()
    prog_a, prog_b = PathProgress(make_path("circle")), PathProgress(make_path("circle"))
    state = ControlState(theta_nom.copy(), np.zeros(5), theta_nom.copy())
    for _ in range(3):
        da, db = plain.step(state, prog_a), fast.step(state, prog_b)
        assert da.source == db.source
        np.testing.assert_allclose(db.theta_cmd, da.theta_cmd, rtol=0, atol=1e-9)
        state = ControlState(da.theta_cmd, da.theta_dot_cmd, da.theta_cmd)
        prog_a.advance(da.s, 0.2)
        prog_b.advance(da.s, 0.2)
