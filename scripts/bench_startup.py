"""Benchmark: start-up of the command line (issue 29), median wall time over N runs.

Prints the median (and min / max) wall time of

* ``himpc --help`` and ``himpc info`` (fresh interpreters, the console script's
  ``cli.main``), which import neither torch nor CasADi nor dartpy,
* the baseline measured in the same run: ``python -c "import torch, casadi"`` (what
  every command paid before the imports were made lazy) and the old full-import path
  ``python -c "import himpc_cli.commands, himpc_cli.bnn.casadi_export"``,

with the ratio of the baseline to each command. Runs alternate between the commands so
that other load on the machine spreads over all of them.

Run: ``.venv/bin/python scripts/bench_startup.py [-n 5]``
"""

from __future__ import annotations

import argparse
import os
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


def wall(argv: list[str], env: dict[str, str], cwd: str) -> float:
    start = time.perf_counter()
    subprocess.run(
        argv, env=env, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", "--runs", type=int, default=5, help="runs per command (median)")
    args = ap.parse_args()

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
