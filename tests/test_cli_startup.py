"""The command line starts without the heavy libraries (issue 29): ``himpc --help``, every
``himpc <command> --help``, ``himpc info`` and the store listings import neither torch nor
CasADi nor dartpy (only a stage's body does; ``scripts/bench_startup.py`` times it).

Each check runs ``cli.main`` (the console script's entry point) in a fresh interpreter and
reads ``sys.modules`` after the command returned.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("torch", "casadi", "dartpy")
SCHEMA = "himpc_cli.config.schema"
"""The config schemas (registered in Hydra's ConfigStore on import, a third of a second):
only a composition needs them, so plain ``himpc --help`` does not load them."""

_RUN = """
import contextlib, io, json, sys
from himpc_cli.cli import main

HEAVY = {heavy!r}
SCHEMA = {schema!r}
results = []
for argv in json.loads(sys.argv[1]):
    if argv == ["*"]:  # every command and sub-command with --help
        import typer.main
        from himpc_cli.commands import app

        def walk(group, path):
            for name, command in sorted(group.commands.items()):
                yield [*path, name]
                if hasattr(command, "commands"):
                    yield from walk(command, [*path, name])

        todo = [[*path, "--help"] for path in walk(typer.main.get_command(app), [])]
    else:
        todo = [argv]
    for args in todo:
        sys.argv = ["himpc", *args]
        out = io.StringIO()
        code = 0
        with contextlib.redirect_stdout(out):
            try:
                main()
            except SystemExit as exc:
                code = exc.code or 0
        results.append({{"argv": args, "code": code, "stdout": out.getvalue(),
                         "heavy": [m for m in HEAVY if m in sys.modules],
                         "schema": SCHEMA in sys.modules}})
print(json.dumps(results))
"""


def run_cli(tmp_path: Path, *commands: list[str]) -> list[dict]:
    """Run the commands one after another in one fresh interpreter (working directory
    ``tmp_path``); per command its exit code, stdout and the heavy modules loaded so far."""
    proc = subprocess.run(
        [sys.executable, "-c", _RUN.format(heavy=HEAVY, schema=SCHEMA), json.dumps(list(commands))],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "HIMPC_ROOT": str(tmp_path / "store"), "COLUMNS": "120"},
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def assert_light(results: list[dict]) -> None:
    for result in results:
        command = "himpc " + " ".join(result["argv"])
        assert result["code"] == 0, (command, result)
        assert not result["heavy"], f"`{command}` imported {', '.join(result['heavy'])}"


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["info"],
        ["track", "--help"],
        ["runs"],
        ["datasets", "--json"],
    ],
    ids=" ".join,
)
def test_command_imports_no_heavy_library(tmp_path: Path, argv: list[str]) -> None:
    (tmp_path / "store").mkdir()
    results = run_cli(tmp_path, argv)
    assert_light(results)
    out = results[0]["stdout"]
    if argv == ["--help"]:
        assert not results[0]["schema"], f"`himpc --help` imported {SCHEMA}"
    if "--help" in argv:
        assert "Usage" in out
    elif argv == ["info"]:
        assert "search path" in out and str(tmp_path / "store") in out
    elif argv == ["datasets", "--json"]:
        assert json.loads(out) == []


def test_every_help_and_listing_imports_no_heavy_library(tmp_path: Path) -> None:
    """Every command's ``--help``, every listing, ``show --help`` and ``store verify`` on
    an empty store, in one interpreter: none of them loads torch, CasADi or dartpy."""
    (tmp_path / "store").mkdir()
    results = run_cli(
        tmp_path,
        ["*"],
        ["--version"],
        *[[kind] for kind in ("datasets", "models", "evaluations", "runs", "comparisons")],
        ["store", "verify"],
    )
    helped = {" ".join(r["argv"][:-1]) for r in results if r["argv"][-1] == "--help"}
    assert {
        "collect",
        "train-bnn",
        "track",
        "reproduce",
        "info",
        "runs",
        "show",
        "store",
        "store verify",
    } <= helped, helped
    assert_light(results)
