"""The built wheel installed in a fresh virtual environment, shared by the slow install and
SLURM tests of one pytest session.

``python -m build`` builds the sdist and then the wheel from the sdist (so the sdist is
proven complete); a new venv without system site packages gets ``torch==2.13.0`` and the
wheel with all its declared dependencies from the package index (pip's cache makes a
second install quick). The subprocesses run without ``PYTHONPATH`` so nothing of the
checkout leaks in.
"""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TORCH = "torch==2.13.0"


@dataclass(frozen=True)
class WheelEnv:
    """A venv with the himpc wheel installed."""

    wheel: Path
    sdist: Path
    venv: Path

    @property
    def himpc(self) -> Path:
        return self.venv / "bin" / "himpc"

    def env(self, **extra: str) -> dict[str, str]:
        """The environment for its commands: no PYTHONPATH/HIMPC_ROOT, the venv first."""
        env = {
            k: v
            for k, v in os.environ.items()
            if k not in ("PYTHONPATH", "HIMPC_ROOT", "VIRTUAL_ENV")
        }
        env["PATH"] = f"{self.venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
        env.update(extra)
        return env

    def run(
        self, *args: object, cwd: Path, timeout: float = 900, **env: str
    ) -> subprocess.CompletedProcess[str]:
        """``himpc ARGS...`` in ``cwd``."""
        return subprocess.run(
            [str(self.himpc), *map(str, args)],
            cwd=cwd,
            text=True,
            capture_output=True,
            env=self.env(**env),
            timeout=timeout,
        )


def _check(cmd: list[str], **kwargs: object) -> None:
    result = subprocess.run(cmd, capture_output=True, text=True, **kwargs)  # type: ignore[call-overload]
    output = f"{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    assert result.returncode == 0, f"{' '.join(cmd)}:\n{output}"


def wheel_env(factory: pytest.TempPathFactory) -> WheelEnv:
    """Build and install once per session (the first caller builds, later ones reuse)."""
    base = factory.getbasetemp() / "himpc-wheel"
    done = base / "installed"
    if not done.exists():
        dist = base / "dist"
        _check([sys.executable, "-m", "build", "--outdir", str(dist), str(REPO)], timeout=600)
        venv = base / "venv"
        _check([sys.executable, "-m", "venv", str(venv)], timeout=300)
        (wheel,) = dist.glob("himpc-*.whl")
        _check(
            [str(venv / "bin" / "python"), "-m", "pip", "install", "-q", TORCH, str(wheel)],
            timeout=1200,
            env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
        )
        done.write_text("ok")
    (wheel,) = (base / "dist").glob("himpc-*.whl")
    (sdist,) = (base / "dist").glob("himpc-*.tar.gz")
    return WheelEnv(wheel=wheel, sdist=sdist, venv=base / "venv")


def wheel_names(wheel: Path) -> set[str]:
    with zipfile.ZipFile(wheel) as archive:
        return set(archive.namelist())
