"""A 2-job ``himpc track`` sweep through a real one-node SLURM cluster
(``scripts/slurm_cluster.sh``) with the installed wheel, then ``himpc compare
sweep_dir=...`` on it. Slow; skipped (with the reason) when SLURM cannot run here: not
root, or slurm-wlm/munge not installed (``scripts/slurm_cluster.sh install``)."""

from __future__ import annotations

import json
import os
import random
import shutil
import socket
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from wheel_env import REPO, WheelEnv, wheel_env

pytestmark = pytest.mark.slow

SCRIPT = REPO / "scripts" / "slurm_cluster.sh"
PARTITION = "himpctest"


def _why_not() -> str | None:
    if os.geteuid() != 0:
        return "needs root (munged --force, slurmd)"
    missing = [
        p for p in ("slurmctld", "slurmd", "munged", "sbatch", "sinfo") if shutil.which(p) is None
    ]
    if missing:
        return (
            f"SLURM not installed ({', '.join(missing)} missing): scripts/slurm_cluster.sh install"
        )
    return None


def _free_port_pair() -> int:
    """A port p with p and p + 1 free on 127.0.0.1 (slurmctld, slurmd)."""
    for _ in range(50):
        port = random.randint(20000, 40000)
        try:
            with socket.socket() as a, socket.socket() as b:
                a.bind(("127.0.0.1", port))
                b.bind(("127.0.0.1", port + 1))
            return port
        except OSError:
            continue
    raise RuntimeError("no free port pair")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    reason = _why_not()
    if reason:
        pytest.skip(reason)
    env = {
        **os.environ,
        "HIMPC_SLURM_DIR": str(tmp_path_factory.mktemp("slurm")),
        "HIMPC_SLURM_PARTITION": PARTITION,
        "HIMPC_SLURM_PORT": str(_free_port_pair()),
    }
    env.pop("SLURM_CONF", None)
    up = subprocess.run(
        ["bash", str(SCRIPT), "up"], env=env, capture_output=True, text=True, timeout=180
    )
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        yield {"SLURM_CONF": f"{env['HIMPC_SLURM_DIR']}/slurm.conf"}
    finally:
        down = subprocess.run(
            ["bash", str(SCRIPT), "down"], env=env, capture_output=True, text=True, timeout=120
        )
        assert down.returncode == 0, down.stdout + down.stderr
        for name in ("munged", "slurmctld", "slurmd"):
            assert not Path(env["HIMPC_SLURM_DIR"], f"{name}.pid").exists()


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> WheelEnv:
    if _why_not():
        pytest.skip(_why_not() or "")
    return wheel_env(tmp_path_factory)


def test_track_sweep_on_slurm_then_compare(
    cluster: dict[str, str], installed: WheelEnv, tmp_path: Path
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    for args in (["collect", "collection=smoke"], ["train-bnn", "bnn=smoke"]):
        result = installed.run(*args, cwd=work)
        assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    sweep_dir = work / "sweep"
    sweep = installed.run(
        "track",
        "-m",
        "hydra/launcher=submitit_slurm",
        f"hydra.launcher.partition={PARTITION}",
        "hydra.launcher.cpus_per_task=1",
        "hydra.launcher.timeout_min=15",
        f"hydra.sweep.dir={sweep_dir}",
        "controller=primary,pinv",
        "path.duration=4",
        cwd=work,
        timeout=900,
        **cluster,
    )
    assert sweep.returncode == 0, sweep.stdout[-3000:] + sweep.stderr[-3000:]
    assert "track: 2 of 2 jobs succeeded" in sweep.stdout
    # the jobs ran under SLURM: submitit's per-job folders with SLURM job ids and results
    results = sorted((sweep_dir / ".submitit").glob("*/*_result.pkl"))
    assert len(results) == 2, sorted((sweep_dir / ".submitit").rglob("*"))
    assert sweep.stderr.count("Bypassing sacct error") == 0  # reduced to one note
    runs = sorted(p.name for p in (work / "data" / "runs").iterdir())
    assert len(runs) == 2
    assert not list((work / "data").glob(".himpc-jobs-*"))

    compare = installed.run("compare", f"sweep_dir={sweep_dir}", cwd=work, timeout=600)
    assert compare.returncode == 0, compare.stdout[-3000:] + compare.stderr[-3000:]
    cmp_id = compare.stdout.strip().splitlines()[-1]
    summary = json.loads((work / "data" / "comparisons" / cmp_id / "comparison.json").read_text())
    assert sorted(r["id"] for r in summary["runs"]) == runs
    assert {r["controller"] for r in summary["runs"]} == {"primary", "pinv"}
