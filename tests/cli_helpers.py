"""Helpers shared by the stage tests: run the CLI in-process and check user errors."""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

from typer.testing import CliRunner, Result

from himpc_cli.cli import app

RUNNER = CliRunner()


def himpc(*args: object) -> Result:
    """``himpc ARGS...`` in-process."""
    return RUNNER.invoke(app, [str(a) for a in args])


def last_line(result: Result) -> str:
    """The last stdout line (where every stage prints its artifact id)."""
    return result.stdout.strip().splitlines()[-1]


def assert_user_error(result: Result, *parts: str) -> str:
    """Exit 2, one ``error:`` line on stderr naming every part, no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: "), lines
    for part in parts:
        assert part in lines[0], (part, lines[0])
    assert "Traceback" not in result.stdout + result.stderr
    return lines[0]


_SMOKE_CACHE: list[Path] = []
"""The smoke store built once per test session (its folder), copied for each user."""


def smoke_store(path: object) -> None:
    """A store at ``path`` with one smoke dataset and one smoke model, the default robot
    (alternating link-length errors; a smoke-size BNN cannot learn the all-positive set's
    13 mm azimuth-dependent error well enough to finish a short circle). Built through
    the CLI once per session and copied (deterministic: every build has the same ids;
    the dataset manifest keeps the first build's ``paths.root``)."""
    if not _SMOKE_CACHE:
        folder = tempfile.mkdtemp(prefix="himpc-smoke-")
        atexit.register(shutil.rmtree, folder, True)
        built = Path(folder) / "store"
        for args in (["collect", "collection=smoke"], ["train-bnn", "bnn=smoke"]):
            result = himpc(*args, f"paths.root={built}")
            assert result.exit_code == 0, result.stdout + result.stderr
        _SMOKE_CACHE.append(built)
    shutil.copytree(_SMOKE_CACHE[0], Path(str(path)), dirs_exist_ok=True)
