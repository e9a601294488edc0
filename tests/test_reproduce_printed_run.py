"""reproduce's track step finds a reused run by the id the stage printed when no stored
config equals the job's (a run stored before the config schema grew a key)."""

from __future__ import annotations

from pathlib import Path

from himpc_cli.stages.reproduce import _printed_run
from himpc_cli.store import ArtifactStore
from himpc_cli.store.artifacts import MANIFEST


def test_the_printed_id_of_an_existing_run_is_taken(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    folder = store.path("runs", "run-0123456789ab")
    folder.mkdir(parents=True)
    (folder / MANIFEST).write_text("{}", encoding="utf-8")
    log = (
        "# himpc track ...\n"
        "run run-0123456789ab exists: reused (nothing computed)\n"
        "run-0123456789ab\n"
    )
    assert _printed_run(log, store) == "run-0123456789ab"


def test_no_run_for_a_missing_or_unprinted_id(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    assert _printed_run("run-ffffffffffff\n", store) is None  # not in the store
    assert _printed_run("", store) is None
    assert _printed_run("error: something\n", store) is None
