"""Benchmark: start-up of the command line (issue 29), median wall time over N runs.

Prints the median (and min / max) wall time of

* ``himpc --help`` and ``himpc info`` (fresh interpreters, the console script's
  ``cli.main``), which import neither torch nor CasADi nor dartpy,
* the baseline measured in the same run: ``python -c "import torch, casadi"`` (what
  every command paid before the imports were made lazy) and the old full-import path
  ``python -c "import himpc_cli.commands, himpc_cli.bnn.casadi_export"``,

with the ratio of the baseline to each command. Runs alternate between the commands so
that other load on the machine spreads over all of them.

With ``--track-store ROOT`` (a store holding a trained model) it then times the phases of a
short ``himpc track`` (``--duration`` s of path, per ``--controllers``) up to its first
control step and to the end: each run in a fresh interpreter against a fresh store that
holds (hard links to) only ROOT's datasets and models, so nothing is reused. Each phase
is reported in wall and CPU seconds (CPU time is what an idle machine's wall time would
be, near enough, on a loaded one). The phases are marked by wrapping the stage's
functions in the child process (``TRACK_DRIVER``), not by changing the stage. With
``--baseline-path DIR`` (e.g. a git worktree of an older commit) the same runs are made
with ``PYTHONPATH=DIR`` in the same benchmark, and the ratio of each phase is printed.

Run: ``.venv/bin/python scripts/bench_startup.py [-n 5] [--track-store ROOT
[--baseline-path DIR]]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CLI = "import sys; from himpc_cli.cli import main; sys.argv = ['himpc', *sys.argv[1:]]; main()"

HEAVY_CHECK = """
import contextlib, io, sys
from himpc_cli.cli import main
sys.argv = ['himpc', *sys.argv[1:]]
with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
    main()
print(' '.join(m for m in ('torch', 'casadi', 'dartpy') if m in sys.modules))
"""


TRACK_DRIVER = r"""
import json, os, sys, time

MARKS = [("interpreter", time.time(), time.process_time())]


def mark(name):
    MARKS.append((name, time.time(), time.process_time()))


def after(module, name, label, first_only=True):
    original = getattr(module, name, None)
    if original is None:
        return
    seen = []

    def wrapped(*args, **kwargs):
        result = original(*args, **kwargs)
        if not (first_only and seen):
            seen.append(1)
            mark(label)
        if name == "make_controller":
            step = result.step

            def first_step(*a, **k):
                out = step(*a, **k)
                if not any(m[0] == "first control step" for m in MARKS):
                    mark("first control step")
                return out

            result.step = first_step
        return result

    setattr(module, name, wrapped)


import himpc_cli.hydra_bridge as bridge
from himpc_cli.cli import main

mark("CLI imports")
after(bridge, "validate_stage", "compose + check (validation)")
load_target = bridge.load_target


def traced_load_target(target):
    mark("compose + check (Hydra job)")
    function = load_target(target)
    mark("stage module imports")
    import himpc_cli.stages.track as track

    for name, label in [
        ("load_model", "load model"),
        ("control_models", "BNN models (export)"),
        ("make_controller", "controller construction"),
        ("check_workspace", "workspace check"),
        ("start_posture", "start posture"),
        ("_reach_checks", "reach checks"),
        ("home_posture", "home posture"),
        ("motor_limit_check", "motor-limit check"),
        ("data_coverage", "data coverage"),
        ("make_backend", "backend"),
        ("run_track_loop", "closed loop (after the first step)"),
        ("_files", "files and figures"),
    ]:
        after(track, name, label)
    return function


bridge.load_target = traced_load_target
sys.argv = ["himpc", "track", *sys.argv[1:]]
try:
    main()
except SystemExit:
    pass
mark("store write and report")
with open(os.environ["HIMPC_BENCH_MARKS"], "w") as out:
    json.dump(MARKS, out)
"""


def compile_package(py: str, pythonpath: str | None) -> None:
    """Byte-compile the ``himpc_cli`` that ``pythonpath`` (None: the installed one)
    imports, so that no timed run compiles it."""
    env = {**os.environ, **({"PYTHONPATH": pythonpath} if pythonpath else {})}
    where = subprocess.run(
        [py, "-c", "import himpc_cli, os; print(os.path.dirname(himpc_cli.__file__))"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    subprocess.run([py, "-m", "compileall", "-q", where], env=env, check=True)


def fresh_store(source: Path, target: Path) -> None:
    """A store with (hard links to, else copies of) ``source``'s datasets and models."""
    for kind in ("datasets", "models"):
        if (source / kind).is_dir():
            try:
                shutil.copytree(source / kind, target / kind, copy_function=os.link)
            except OSError:
                shutil.copytree(source / kind, target / kind)


def track_phases(
    py: str, pythonpath: str | None, source: Path, tmp: Path, overrides: list[str]
) -> list[tuple[str, float, float]]:
    """(phase, wall s, CPU s) of one short track run in a fresh interpreter and store;
    the first phase starts at the launch of the interpreter."""
    store = Path(tempfile.mkdtemp(dir=tmp, prefix="store-"))
    fresh_store(source, store)
    marks_file = store / "marks.json"
    env = {**os.environ, "HIMPC_BENCH_MARKS": str(marks_file), "HIMPC_ROOT": str(store)}
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    launched = time.time()
    subprocess.run(
        [py, "-c", TRACK_DRIVER, *overrides, f"paths.root={store}"],
        env=env,
        cwd=tmp,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    marks = json.loads(marks_file.read_text())
    shutil.rmtree(store, ignore_errors=True)
    phases, last_wall, last_cpu = [], launched, 0.0
    for name, wall_at, cpu_at in marks:
        phases.append((name, wall_at - last_wall, cpu_at - last_cpu))
        last_wall, last_cpu = wall_at, cpu_at
    return phases


def print_track(label: str, runs: list[list[tuple[str, float, float]]], base: list | None) -> None:
    """Median per phase over ``runs`` and the time to the first step and to the end."""
    names = [name for name, _, _ in runs[0]]

    def med(rs: list, i: int, k: int) -> float:
        return statistics.median(r[i][k] for r in rs if len(r) > i)

    print(f"  {label}: phase, median wall / CPU s" + ("  (baseline wall / CPU s)" if base else ""))
    totals = {"first": [0.0, 0.0], "end": [0.0, 0.0]}
    base_totals = {"first": [0.0, 0.0], "end": [0.0, 0.0]}
    base_names = [name for name, _, _ in base[0]] if base else []
    reached_first = False
    for i, name in enumerate(names):
        wall_s, cpu_s = med(runs, i, 1), med(runs, i, 2)
        line = f"    {name:38s} {wall_s:6.2f} / {cpu_s:6.2f}"
        keys = ["end"] if reached_first else ["first", "end"]
        for key in keys:
            totals[key][0] += wall_s
            totals[key][1] += cpu_s
        if base and name in base_names:
            j = base_names.index(name)
            bw, bc = med(base, j, 1), med(base, j, 2)
            line += f"  ({bw:6.2f} / {bc:6.2f})"
            for key in keys:
                base_totals[key][0] += bw
                base_totals[key][1] += bc
        print(line)
        if name == "first control step":
            reached_first = True
    for key, what in (("first", "start to first control step"), ("end", "start to end")):
        line = f"    {what:38s} {totals[key][0]:6.2f} / {totals[key][1]:6.2f}"
        if base:
            bw, bc = base_totals[key]
            line += (
                f"  ({bw:6.2f} / {bc:6.2f}; ratio baseline / now: wall "
                f"{bw / totals[key][0]:.2f}x, CPU {bc / totals[key][1]:.2f}x)"
            )
        print(line)


def wall(argv: list[str], env: dict[str, str], cwd: str) -> float:
    start = time.perf_counter()
    subprocess.run(
        argv, env=env, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", "--runs", type=int, default=5, help="runs per command (median)")
    ap.add_argument("--track-store", type=Path, help="store with a trained model: time a track")
    ap.add_argument("--track-runs", type=int, default=3, help="short track runs per controller")
    ap.add_argument("--duration", type=float, default=2.0, help="path duration of the track [s]")
    ap.add_argument("--controllers", default="pinv,primary,himpc", help="comma-separated")
    ap.add_argument("--baseline-path", help="PYTHONPATH of the baseline checkout (same runs)")
    ap.add_argument("--skip-cli", action="store_true", help="only the track phases")
    args = ap.parse_args()
    if not args.skip_cli:
        cli_startup(args)
    if args.track_store is not None:
        py = sys.executable
        compile_package(py, None)  # bytecode compiled before timing
        if args.baseline_path:
            compile_package(py, args.baseline_path)
        with tempfile.TemporaryDirectory(prefix="himpc-bench-track-") as tmp:
            for controller in args.controllers.split(","):
                overrides = [f"controller={controller}", f"path.duration={args.duration:g}"]
                runs, base = [], []
                for _ in range(args.track_runs):  # alternate: load spreads over both
                    runs.append(track_phases(py, None, args.track_store, Path(tmp), overrides))
                    if args.baseline_path:
                        base.append(
                            track_phases(
                                py, args.baseline_path, args.track_store, Path(tmp), overrides
                            )
                        )
                print(
                    f"short track ({' '.join(overrides)}), median of {args.track_runs} runs "
                    f"({os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f})"
                )
                print_track(controller, runs, base or None)


def cli_startup(args: argparse.Namespace) -> None:
    """The command-line start-up section (module docstring)."""

    py = sys.executable
    with tempfile.TemporaryDirectory(prefix="himpc-bench-startup-") as tmp:
        store = Path(tmp) / "store"
        store.mkdir()
        env = {**os.environ, "HIMPC_ROOT": str(store)}
        commands = {
            "himpc --help": [py, "-c", CLI, "--help"],
            "himpc info": [py, "-c", CLI, "info"],
            "himpc runs (empty store)": [py, "-c", CLI, "runs"],
            "baseline: import torch, casadi": [py, "-c", "import torch, casadi"],
            "baseline: old full import": [
                py,
                "-c",
                "import himpc_cli.commands, himpc_cli.bnn.casadi_export",
            ],
        }
        for argv in commands.values():  # warm the file cache (not timed)
            wall(argv, env, tmp)
        times: dict[str, list[float]] = {name: [] for name in commands}
        for _ in range(args.runs):
            for name, argv in commands.items():
                times[name].append(wall(argv, env, tmp))
        heavy = {
            name: subprocess.run(
                [py, "-c", HEAVY_CHECK, *argv[3:]], env=env, cwd=tmp, capture_output=True, text=True
            ).stdout.strip()
            for name, argv in commands.items()
            if name.startswith("himpc")
        }

    median = {name: statistics.median(ts) for name, ts in times.items()}
    print(
        f"start-up wall time, median of {args.runs} runs ({os.cpu_count()} CPUs, "
        f"Python {sys.version.split()[0]})"
    )
    for name, ts in times.items():
        note = ""
        if name in heavy:
            note = f"  heavy imported: {heavy[name] or 'none'}"
        print(f"  {name:32s} {median[name]:6.2f} s  (min {min(ts):.2f}, max {max(ts):.2f}){note}")
    for base in ("baseline: import torch, casadi", "baseline: old full import"):
        for name in ("himpc --help", "himpc info"):
            print(f"  {base[len('baseline: ') :]} / {name}: {median[base] / median[name]:.1f}x")


if __name__ == "__main__":
    main()
