"""Where himpc finds its config tree and its store, and user config folders (fast).

The installed-wheel path (a fresh virtual environment, the smoke reproduction from outside
the checkout) is tested in ``test_package_install.py`` (slow)."""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import assert_user_error, himpc

from himpc_cli.config.sources import CONF, CONF_DIR
from himpc_cli.sweeps import SACCT_MARKER, quiet_sacct

REPO = Path(__file__).resolve().parents[1]

USER_PATH = """\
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


@pytest.fixture
def user_conf(tmp_path: Path) -> Path:
    """A user config folder with one new path option, ``circle12``."""
    folder = tmp_path / "my-conf"
    (folder / "path").mkdir(parents=True)
    (folder / "path" / "circle12.yaml").write_text(USER_PATH)
    return folder


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "HIMPC_ROOT")}
    env.update(extra)
    return env


def test_checkout_runs_its_own_conf_tree() -> None:
    assert CONF.origin == "checkout"
    assert CONF_DIR == REPO / "conf"
    assert (CONF_DIR / "__init__.py").is_file() and (CONF_DIR / "collect.yaml").is_file()


def _editable_install_of_this_checkout() -> bool:
    """True when the environment's ``himpc`` distribution is ``pip install -e`` of REPO."""
    import json
    from importlib.metadata import distributions

    # every "himpc" distribution on the path (a source tree's egg-info has no direct_url)
    for dist in distributions(name="himpc"):
        info = json.loads(dist.read_text("direct_url.json") or "{}")
        if (
            info.get("dir_info", {}).get("editable", False)
            and Path(info.get("url", "").removeprefix("file://")).resolve() == REPO
        ):
            return True
    return False


def test_editable_install_maps_himpc_conf_to_the_checkout() -> None:
    """Installed with ``pip install -e .`` (as the README and CI do), the package name
    ``himpc_conf`` is this checkout's ``conf/``: the same tree a wheel carries a copy of."""
    if not _editable_install_of_this_checkout():
        pytest.skip("himpc is not installed editable from this checkout here")
    import importlib.resources

    assert Path(str(importlib.resources.files("himpc_conf"))).resolve() == CONF_DIR


def test_wheel_layout_finds_himpc_conf(tmp_path: Path) -> None:
    """Laid out as a wheel installs it (``himpc_cli`` and ``himpc_conf`` side by side, no
    ``conf/``), the package finds ``himpc_conf`` and composes a stage from any directory."""
    site = tmp_path / "site"
    shutil.copytree(
        REPO / "himpc_cli", site / "himpc_cli", ignore=shutil.ignore_patterns("__pycache__")
    )
    shutil.copytree(
        REPO / "conf", site / "himpc_conf", ignore=shutil.ignore_patterns("__pycache__")
    )
    work = tmp_path / "elsewhere"
    work.mkdir()
    code = "from himpc_cli.config.sources import CONF; print(CONF.origin, CONF.path)"
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=work,
        capture_output=True,
        text=True,
        env=_clean_env(PYTHONPATH=str(site)),
        timeout=60,
        check=True,
    )
    assert out.stdout.split() == ["package", str(site / "himpc_conf")]
    cfg = subprocess.run(
        [sys.executable, "-m", "himpc_cli.cli", "collect", "--cfg", "job", "--resolve"],
        cwd=work,
        capture_output=True,
        text=True,
        env=_clean_env(PYTHONPATH=str(site)),
        timeout=120,
    )
    assert cfg.returncode == 0, cfg.stderr
    assert f"root: {work / 'data'}" in cfg.stdout


def test_default_store_is_cwd_data_or_himpc_root(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("HIMPC_ROOT", raising=False)
    monkeypatch.chdir(tmp_path)
    for expected in (tmp_path / "data", tmp_path / "elsewhere" / "store"):
        if expected != tmp_path / "data":
            monkeypatch.setenv("HIMPC_ROOT", str(expected))
        for stage in ("collect", "track", "reproduce"):
            result = himpc(stage, "--cfg", "job", "--resolve")
            assert result.exit_code == 0, result.stderr
            assert f"root: {expected}\n" in result.stdout, (stage, result.stdout)
        listing = himpc("datasets")
        assert f"nodatasetsin{expected / 'datasets'}" in "".join(listing.stdout.split())
        info = himpc("info")
        assert f"store  {expected} (" in info.stdout
        assert not expected.exists()  # nothing is written by a listing or info


def test_version_and_info() -> None:
    from importlib.metadata import version

    result = himpc("--version")
    assert result.exit_code == 0 and result.stdout.strip() == f"himpc {version('himpc')}"
    info = himpc("info")
    assert info.exit_code == 0, info.stderr
    assert f"config tree  {CONF_DIR} (checkout)" in info.stdout
    assert f"file://{CONF_DIR}  [main]" in info.stdout


def test_user_path_via_config_dir_and_searchpath(user_conf: Path) -> None:
    for spelling in (["--config-dir", str(user_conf)], [f"hydra.searchpath=[file://{user_conf}]"]):
        result = himpc("track", *spelling, "path=circle12", "--cfg", "job")
        assert result.exit_code == 0, result.stderr
        assert "size: 0.012" in result.stdout and "z: 0.046" in result.stdout
    info = himpc("info", "--config-dir", user_conf)
    assert f"file://{user_conf}  [hydra.searchpath in command-line]" in info.stdout
    # without the folder the option does not exist; a missing folder is named
    assert_user_error(himpc("track", "path=circle12", "--cfg", "job"), "path", "circle12")
    assert_user_error(
        himpc("track", "--config-dir", user_conf / "nope", "--cfg", "job"), "--config-dir", "nope"
    )
    assert_user_error(
        himpc("track", "hydra.searchpath=[/no/such/dir]", "--cfg", "job"),
        "hydra.searchpath",
        "/no/such/dir",
    )
    # a wrong value in the user's yaml is reported like one in the package's
    (user_conf / "path" / "bad.yaml").write_text(USER_PATH.replace("size: 0.012", "size: big"))
    assert_user_error(
        himpc("track", "--config-dir", user_conf, "path=bad", "--cfg", "job"), "path.size"
    )


def test_user_config_reaches_multirun_jobs(fake_stage, runner, tmp_path: Path) -> None:
    """Every job of a sweep composes with the user folder; the job reports go to a hidden
    folder under the store root (shared by cluster nodes) and are removed afterwards."""
    app, stage = fake_stage
    folder = tmp_path / "my-conf" / "collection"
    folder.mkdir(parents=True)
    (folder / "tiny.yaml").write_text("defaults:\n  - smoke\n  - _self_\n\nn_samples: 42\n")
    root = tmp_path / "store"
    result = runner.invoke(
        app,
        [
            "collect",
            "-m",
            "--config-dir",
            str(tmp_path / "my-conf"),
            "collection=tiny",
            "seed=1,2",
            f"paths.root={root}",
        ],
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "fake-42-1" in result.stdout and "fake-42-2" in result.stdout
    assert [c["cfg"]["collection"]["n_samples"] for c in stage.calls] == [42, 42]
    assert not list(root.glob(".himpc-jobs-*"))


def test_sacct_warning_shown_once(capsys: pytest.CaptureFixture[str]) -> None:
    logger = logging.getLogger("submitit")
    records: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record.getMessage())

    handler = Keep()
    logger.addHandler(handler)
    # submitit configures its logger at import; earlier Hydra runs in this process may have
    # disabled it or raised the root level, so set what submitit would
    disabled, level = logger.disabled, logger.level
    logger.disabled = False
    logger.setLevel(logging.INFO)
    try:
        with quiet_sacct() as flt:
            for number in range(3):
                logger.warning(f"Call #{number} - {SACCT_MARKER} boom, status may be inaccurate.")
            logger.warning("something else")
        logger.warning(f"{SACCT_MARKER} after")
    finally:
        logger.removeHandler(handler)
        logger.disabled = disabled
        logger.setLevel(level)
    assert flt.seen == 3
    assert records == ["something else", f"{SACCT_MARKER} after"]
    assert capsys.readouterr().err.count("note: sacct failed") == 1
