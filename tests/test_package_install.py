"""The built wheel in a fresh virtual environment, used as a user would: from a folder
outside the checkout, the smoke reproduction, then the user-config example of
docs/tutorials/own_path.md (a new path yaml in a user folder, used by ``himpc track`` and
by a user experiment of ``himpc reproduce``). Slow: the build and the install (torch
included) take 2-4 min, the smoke study 1-4 min on 2 cores."""

from __future__ import annotations

import tarfile
from pathlib import Path

import pytest
from wheel_env import REPO, WheelEnv, wheel_env, wheel_names

pytestmark = pytest.mark.slow

USER_PATH = """\
# My path: a 12 mm circle at z = 46 mm, 8 s.
defaults:
  - path_schema
  - _self_

shape: circle
center: [0.0, 0.0]
size: 0.012
z: 0.046
duration: 8.0
start: on_path
"""
USER_EXPERIMENT = """\
# The smoke study on my path only, with the pseudo-inverse baseline.
defaults:
  - smoke
  - _self_

name: smoke_circle12
controllers: [pinv]
tracks: [circle12]
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> WheelEnv:
    return wheel_env(tmp_path_factory)


def test_wheel_and_sdist_hold_the_config_tree(installed: WheelEnv) -> None:
    yamls = sorted(p.relative_to(REPO / "conf").as_posix() for p in (REPO / "conf").rglob("*.yaml"))
    names = wheel_names(installed.wheel)
    assert {f"himpc_conf/{y}" for y in yamls} <= names
    assert "himpc_conf/__init__.py" in names and "himpc_cli/cli.py" in names
    with tarfile.open(installed.sdist) as sdist:
        members = {m.name.split("/", 1)[1] for m in sdist.getmembers() if "/" in m.name}
    assert {f"conf/{y}" for y in yamls} <= members
    assert {
        "setup.py",
        "pyproject.toml",
        "README.md",
        "mkdocs.yml",
        "docs/index.md",
        "tests/test_package_install.py",
        "scripts/slurm_cluster.sh",
    } <= members


def test_smoke_reproduction_from_outside_the_checkout(installed: WheelEnv, tmp_path: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    version = installed.run("--version", cwd=work)
    assert version.returncode == 0 and version.stdout.startswith("himpc "), version.stderr
    info = installed.run("info", cwd=work)
    assert info.returncode == 0, info.stderr
    site = next(installed.venv.glob("lib/python*/site-packages"))
    assert f"config tree  {site / 'himpc_conf'} (package)" in info.stdout
    assert f"store  {work / 'data'} (./data in the working directory" in info.stdout
    assert str(REPO) not in info.stdout

    study = installed.run("reproduce", "experiment=smoke", cwd=work)
    assert study.returncode == 0, study.stdout[-3000:] + study.stderr[-3000:]
    report = Path(study.stdout.strip().splitlines()[-1])
    assert report == work / "data" / "results" / "smoke" / "report.md" and report.is_file()
    assert "Table II" in report.read_text()

    # the user-config example of docs/tutorials/own_path.md
    (work / "my-conf" / "path").mkdir(parents=True)
    (work / "my-conf" / "path" / "circle12.yaml").write_text(USER_PATH)
    (work / "my-conf" / "experiment").mkdir()
    (work / "my-conf" / "experiment" / "smoke_circle12.yaml").write_text(USER_EXPERIMENT)
    missing = installed.run("track", "path=circle12", cwd=work)
    assert missing.returncode == 2 and "circle12" in missing.stderr
    track = installed.run("track", "--config-dir", "my-conf", "path=circle12", cwd=work)
    assert track.returncode == 0, track.stdout[-3000:] + track.stderr[-3000:]
    run_id = track.stdout.strip().splitlines()[-1]
    config = (work / "data" / "runs" / run_id / "config.yaml").read_text()
    assert "size: 0.012" in config and "z: 0.046" in config
    mine = installed.run(
        "reproduce", "--config-dir", "my-conf", "experiment=smoke_circle12", cwd=work
    )
    assert mine.returncode == 0, mine.stdout[-3000:] + mine.stderr[-3000:]
    assert "track pinv circle12" in mine.stdout
    assert (work / "data" / "results" / "smoke_circle12" / "report.md").is_file()
