"""Storage faults, damaged artifacts, signals and config-error causes through the CLI.

* A read-only store (``chmod -R a-w``: refused for every user, root included, by the
  probe in ``store/faults.py``): reuse works and leaves the store untouched; a new
  artifact is refused on one line before any work. The real kernel faults (EROFS on a
  read-only bind mount, ENOSPC on a tiny tmpfs) run in a private mount namespace
  (``unshare -m``), skipped with the reason where that is not allowed.
* A root that is a file, a failing command on a root that does not exist (creates
  nothing), a damaged artifact in the way of its re-creation (the error names the folder
  and ``himpc store repair``), ``store verify`` / ``store repair``.
* SIGTERM (a real signal) like Ctrl-C: exit 143, one line, nothing half-written.
* A composed-config error keeps its cause after the colon.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest
from cli_helpers import assert_user_error, himpc, last_line
from conftest import make_frame
from omegaconf import OmegaConf

import himpc_cli.stages.collect as collect_stage
from himpc_cli.errors import EXIT_STORE_DAMAGED, EXIT_TERMINATED
from himpc_cli.hydra_bridge import compose_config, split_hydra
from himpc_cli.store import ArtifactStore

SMOKE = ["collection=smoke"]
REPO = Path(__file__).resolve().parents[1]


def smoke_id() -> str:
    job, _ = split_hydra(compose_config("collect", SMOKE))
    return ArtifactStore("/unused").dataset_id_for(OmegaConf.to_container(job, resolve=True))


def synthetic_store(root: Path) -> tuple[ArtifactStore, str]:
    """A store holding a (synthetic) dataset under the id of ``collect collection=smoke``."""
    store = ArtifactStore(root)
    dataset_id = smoke_id()
    store.write_dataset(dataset_id, make_frame(50), {"source": "simulation"})
    return store, dataset_id


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.fixture
def no_compute(monkeypatch: pytest.MonkeyPatch) -> None:
    """The collect stage fails the test if it starts simulating."""

    def fail(*args: object, **kwargs: object) -> None:
        raise AssertionError("the stage computed before checking the store")

    monkeypatch.setattr(collect_stage, "plan_commands", fail)


@pytest.fixture
def read_only(tmp_path: Path) -> Iterator[tuple[Path, str]]:
    root = tmp_path / "store"
    _, dataset_id = synthetic_store(root)
    subprocess.run(["chmod", "-R", "a-w", str(root)], check=True)
    try:
        yield root, dataset_id
    finally:
        subprocess.run(["chmod", "-R", "u+w", str(root)], check=True)


def test_read_only_store_reuses_and_refuses_new(
    read_only: tuple[Path, str], no_compute: None
) -> None:
    root, dataset_id = read_only
    before = tree(root)
    reused = himpc("collect", *SMOKE, f"paths.root={root}")
    assert reused.exit_code == 0, reused.stdout + reused.stderr
    assert last_line(reused) == dataset_id and "reusing it" in reused.stdout
    refused = himpc("collect", *SMOKE, "seed=9", f"paths.root={root}")
    assert_user_error(refused, f"{root}/datasets", "permission denied")
    assert tree(root) == before  # no Hydra record, no temp folder


@pytest.mark.slow
def test_multirun_on_a_read_only_store_keeps_its_sweep_record_out(
    runner, fake_stage, read_only: tuple[Path, str]
) -> None:
    app, stage = fake_stage
    root, _ = read_only
    before = tree(root)
    result = runner.invoke(app, ["collect", "-m", "seed=1,2", f"paths.root={root}"])
    assert result.exit_code == 0, result.output
    assert len(stage.calls) == 2 and tree(root) == before


def test_root_that_is_a_file(tmp_path: Path, no_compute: None) -> None:
    file = tmp_path / "file"
    file.write_text("x")
    assert_user_error(
        himpc("collect", *SMOKE, f"paths.root={file}"), str(file), "is a file, not a folder"
    )
    assert_user_error(himpc("datasets", "--root", file), str(file), "not a folder")
    assert_user_error(himpc("store", "verify", "--root", file), str(file), "not a folder")


def test_failing_command_creates_no_store(tmp_path: Path) -> None:
    root = tmp_path / "new" / "store"
    assert_user_error(
        himpc("train-bnn", "dataset=ds-000000000000", f"paths.root={root}"), "ds-000000000000"
    )
    assert not (tmp_path / "new").exists()


def test_damaged_artifact_names_folder_and_fix_then_repair_recreates(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "store"
    store, dataset_id = synthetic_store(root)
    folder = store.path("datasets", dataset_id)
    (folder / "manifest.json").unlink()
    calls: list[int] = []
    real_plan = collect_stage.plan_commands
    monkeypatch.setattr(
        collect_stage, "plan_commands", lambda *a, **k: calls.append(1) or real_plan(*a, **k)
    )
    blocked = himpc("collect", *SMOKE, f"paths.root={root}")
    assert_user_error(blocked, str(folder), f"himpc store repair --root {root}")
    assert calls == []  # refused before any work
    repaired = himpc("store", "repair", "--root", root)
    assert repaired.exit_code == 0, repaired.stdout + repaired.stderr
    assert not folder.exists()
    (aside,) = (root / ".damaged" / "datasets").iterdir()
    assert aside.name.startswith(dataset_id) and (aside / "samples.npz").is_file()
    again = himpc("collect", *SMOKE, f"paths.root={root}")
    assert again.exit_code == 0, again.stdout + again.stderr
    assert last_line(again) == dataset_id and calls == [1]
    assert himpc("store", "verify", "--root", root).exit_code == 0


def test_corrupt_file_blocks_reuse_with_fix(tmp_path: Path, no_compute: None) -> None:
    root = tmp_path / "store"
    store, dataset_id = synthetic_store(root)
    npz = store.path("datasets", dataset_id) / "samples.npz"
    npz.chmod(0o644)
    npz.write_bytes(npz.read_bytes()[:100])
    assert_user_error(
        himpc("collect", *SMOKE, f"paths.root={root}"), str(npz), "corrupt", "himpc store repair"
    )


def test_store_verify_and_repair(tmp_path: Path) -> None:
    root = tmp_path / "store"
    store = ArtifactStore(root)
    frame = make_frame(40)
    for name in ("ds-aaaaaaaaaaaa", "ds-bbbbbbbbbbbb", "ds-cccccccccccc"):
        store.write_dataset(name, frame, {"source": "simulation"})
    store.write_artifact(
        "models",
        "md-dddddddddddd",
        {"w.bin": b"\0" * 8},
        {"lineage": {"dataset": "ds-bbbbbbbbbbbb"}},
    )
    store.write_artifact(
        "models",
        "md-eeeeeeeeeeee",
        {"w.bin": b"\1" * 8},
        {"lineage": {"dataset": "ds-000000000000"}},
    )
    (store.path("datasets", "ds-aaaaaaaaaaaa") / "manifest.json").unlink()
    npz = store.path("datasets", "ds-bbbbbbbbbbbb") / "samples.npz"
    npz.chmod(0o644)
    with open(npz, "r+b") as f:
        f.truncate(10)
    leftover = store.kind_dir("datasets") / ".tmp-ds-ffffffffffff-otherhost-1-abcd"
    leftover.mkdir()
    (leftover / "samples.npz").write_bytes(b"partial")
    os.utime(leftover, (0, 0))  # older than a day: stale on any host

    found = himpc("store", "verify", "--root", root)
    assert found.exit_code == EXIT_STORE_DAMAGED, found.stdout + found.stderr
    text = " ".join(found.stdout.split())
    assert "ds-aaaaaaaaaaaa" in text and "manifest missing" in text
    assert "ds-bbbbbbbbbbbb" in text and "corrupt" in text
    assert ".tmp-ds-ffffffffffff" in text and "leftover temp folder" in text
    assert "md-dddddddddddd" in text and "dataset ds-bbbbbbbbbbbb is damaged" in text
    assert "md-eeeeeeeeeeee" in text and "dataset ds-000000000000 is missing" in text
    assert "5 artifacts checked, 2 damaged, 2 with broken lineage, 1 leftover" in text

    repaired = himpc("store", "repair", "--root", root)
    assert repaired.exit_code == 0, repaired.stdout + repaired.stderr
    assert not leftover.exists()
    moved = sorted(p.name[:15] for p in (root / ".damaged" / "datasets").iterdir())
    assert moved == ["ds-aaaaaaaaaaaa", "ds-bbbbbbbbbbbb"]
    assert store.exists("datasets", "ds-cccccccccccc")
    assert store.exists("models", "md-dddddddddddd")  # broken link only: kept
    after = himpc("store", "verify", "--root", root)
    assert after.exit_code == EXIT_STORE_DAMAGED
    assert "0 damaged, 2 with broken lineage, 0 leftover" in " ".join(after.stdout.split())
    clean = tmp_path / "clean"
    ArtifactStore(clean).write_dataset("ds-cccccccccccc", frame, {"source": "simulation"})
    ok = himpc("store", "verify", "--root", clean)
    assert ok.exit_code == 0 and "1 artifacts verified, no problem found" in ok.stdout


def test_sigterm_is_handled_like_ctrl_c(runner, fake_stage, tmp_path: Path) -> None:
    """A real SIGTERM in the middle of an artifact write: exit 143, one line, no
    artifact, no temp folder."""
    app, stage = fake_stage
    store_root = tmp_path / "store"

    def write_then_die(cfg: object) -> None:
        def writer(path: Path) -> None:
            path.write_bytes(b"half")
            os.kill(os.getpid(), signal.SIGTERM)

        ArtifactStore(store_root).write_artifact(
            "datasets", "ds-123456789abc", {"samples.npz": writer}, {}
        )

    stage.behaviour = write_then_die
    result = runner.invoke(app, ["collect", f"paths.root={store_root}"])
    assert result.exit_code == EXIT_TERMINATED
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "terminated (SIGTERM)" in lines[0] and "not stored" in lines[0]
    assert list((store_root / "datasets").iterdir()) == []
    assert not (store_root / "hydra").exists()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # restored


def test_config_error_keeps_its_cause() -> None:
    line = assert_user_error(
        himpc("track", "model=md-000000000000", "+robot=micro_iges"),
        "robot",
        "Key 'robot' not in 'TrackStageConfig'",
    )
    assert not line.rstrip().endswith(":")


# ---------------------------------------------------------------- real kernel faults
NAMESPACE_SCRIPT = textwrap.dedent("""
    set -e
    mount --make-rprivate /
    mount --bind "$SRC" "$RO"
    mount -o remount,bind,ro "$RO"
    mount -t tmpfs -o size=256k tmpfs "$FULL"
    mount -t tmpfs -o size=2m tmpfs "$SMALL"
    exec "$PYTHON" -c "$CODE" "$@"
""")
PROBE_CODE = textwrap.dedent("""
    import json, sys
    from himpc_cli.errors import UserError
    from himpc_cli.store import ArtifactStore
    ro, full, small = sys.argv[1:4]
    out = {}
    def attempt(name, fn):
        try:
            fn()
            out[name] = "no error"
        except UserError as exc:
            out[name] = str(exc)
    attempt("ro_check", lambda: ArtifactStore(ro).require_writable("runs", "run-x"))
    attempt("ro_write", lambda: ArtifactStore(ro).write_artifact(
        "runs", "run-x", {"a.bin": b"1"}, {}))
    out["ro_reuse"] = sorted(ArtifactStore(ro).verify("datasets", sys.argv[4])["files"])
    attempt("full_check", lambda: ArtifactStore(full).require_writable("runs", "run-x"))
    attempt("small_write", lambda: ArtifactStore(small).write_artifact(
        "runs", "run-y", {"big.bin": b"0" * (3 << 20)}, {}))
    import os
    out["small_left"] = sorted(os.listdir(os.path.join(small, "runs")))
    print(json.dumps(out))
""")


def namespace_env(tmp_path: Path) -> dict[str, str]:
    if shutil.which("unshare") is None or shutil.which("mount") is None:
        pytest.skip("no unshare/mount on this machine: the EROFS/ENOSPC tests need them")
    probe = subprocess.run(
        [
            "unshare",
            "-m",
            "sh",
            "-c",
            f"mount --make-rprivate / && mount -t tmpfs -o size=64k tmpfs {tmp_path}",
        ],
        capture_output=True,
        text=True,
    )
    if probe.returncode != 0:
        pytest.skip(
            "a private mount namespace is not allowed here (unshare -m + mount "
            f"need CAP_SYS_ADMIN): {probe.stderr.strip()}"
        )
    dirs = {k: tmp_path / k.lower() for k in ("SRC", "RO", "FULL", "SMALL")}
    for d in dirs.values():
        d.mkdir()
    return {
        **os.environ,
        **{k: str(v) for k, v in dirs.items()},
        "PYTHON": sys.executable,
        "PYTHONPATH": str(REPO),
    }


def test_kernel_storage_faults_in_a_private_mount_namespace(tmp_path: Path) -> None:
    env = namespace_env(tmp_path)
    _, dataset_id = synthetic_store(Path(env["SRC"]))
    env["CODE"] = PROBE_CODE
    result = subprocess.run(
        [
            "unshare",
            "-m",
            "sh",
            "-c",
            NAMESPACE_SCRIPT,
            "sh",
            env["RO"],
            env["FULL"],
            env["SMALL"],
            dataset_id,
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert "read-only file system" in out["ro_check"] and env["RO"] in out["ro_check"]
    assert "read-only file system" in out["ro_write"]
    assert out["ro_reuse"] == ["samples.mcap", "samples.npz"]
    assert "no space left on device" in out["full_check"]
    assert "no space left on device" in out["small_write"]
    assert "nothing was stored" in out["small_write"]
    assert out["small_left"] == []  # the temp folder was removed
    assert not list(Path(env["RO"]).iterdir())  # the mounts lived in the namespace only


@pytest.mark.slow
def test_cli_on_a_read_only_mount(tmp_path: Path) -> None:
    """The real CLI on a read-only bind mount: reuse exits 0, a new dataset exits 2."""
    env = namespace_env(tmp_path)
    _, dataset_id = synthetic_store(Path(env["SRC"]))
    himpc_bin = str(Path(sys.executable).parent / "himpc")
    env["CODE"] = textwrap.dedent(f"""
        import subprocess, sys
        for extra in ([], ["seed=9"]):
            r = subprocess.run([{himpc_bin!r}, "collect", "collection=smoke", *extra,
                                "paths.root=" + sys.argv[1]], capture_output=True, text=True)
            print(r.returncode, r.stdout.strip().splitlines()[-1] if r.stdout.strip() else "",
                  "|", r.stderr.strip().replace("\\n", " "))
    """)
    result = subprocess.run(
        ["unshare", "-m", "sh", "-c", NAMESPACE_SCRIPT, "sh", env["RO"]],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    reuse, refused = result.stdout.strip().splitlines()[-2:]
    assert reuse.startswith(f"0 {dataset_id}"), reuse
    assert refused.startswith("2 ") and "read-only file system" in refused, refused
