"""Hostile artifacts: a store never reads outside itself and never trusts a forged link.

Each case writes small real artifacts with the store API and then tampers with them the
way an attacker (or a careless copy) could: a manifest naming ``../../../outside/...`` or
an absolute path, a file or the whole artifact folder replaced by a symlink to a copy
outside the store (so the checksums still match), a fifo in the folder, an extra symlink
not in the manifest, and a model manifest edited to name another robot's 4-motor dataset.
For each: loading is a one-line error naming the culprit and the repair command,
``himpc show`` refuses too, ``himpc store verify`` exits 3 naming it, ``himpc store
repair`` moves it aside (the outside file stays as it was), and while the commands run no
file outside the store is opened and the outside file's sha256 is never printed.
"""

from __future__ import annotations

import builtins
import hashlib
import io
import json
import os
import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import assert_user_error, himpc
from conftest import make_frame

from himpc_cli.bnn import BNNSpec, TrainConfig, TrainedBNN, TrainingCurves
from himpc_cli.errors import EXIT_STORE_DAMAGED, UserError
from himpc_cli.models.artifact import LearnedGroup, load_model, write_model
from himpc_cli.models.columns import GroupColumns
from himpc_cli.store import ArtifactStore, content_id
from himpc_cli.store.artifacts import MANIFEST

DATASET = "ds-aaaaaaaaaaaa"
OTHER_DATASET = "ds-bbbbbbbbbbbb"
ROBOT = {"name": "alpha", "n_motors": 5, "motor_names": [f"m{i}" for i in range(5)]}
OTHER_ROBOT = {"name": "beta", "n_motors": 4, "motor_names": [f"m{i}" for i in range(4)]}
NOISE = {"tip_position_std": 1e-4, "motor_torque_std": 0.01}


@dataclass
class Hostile:
    """A store with one tampered artifact."""

    root: Path
    store: ArtifactStore
    kind: str
    artifact: str
    named: str
    """What every error must name (the bad file name, the symlink, ...)."""
    outside: Path
    """The outside folder (its files must never be opened)."""

    @property
    def secrets(self) -> list[str]:
        """Prefixes of the sha256 of every outside file (never to be printed)."""
        out = []
        for path in self.outside.rglob("*"):
            if path.is_file() and not path.is_symlink():
                digest = hashlib.sha256(path.read_bytes()).hexdigest()
                out += [digest[:12], digest[:16]]
        return out


def writable(path: Path) -> None:
    path.chmod(0o644)


def edit_manifest(folder: Path, edit: Callable[[dict], None]) -> None:
    path = folder / MANIFEST
    manifest = json.loads(path.read_text())
    edit(manifest)
    writable(path)
    path.write_text(json.dumps(manifest, indent=2))
    path.chmod(0o444)


def dataset_store(tmp_path: Path) -> tuple[Path, ArtifactStore, Path, Path]:
    """(root, store, dataset folder, outside folder holding outside.txt)."""
    root = tmp_path / "store"
    store = ArtifactStore(root)
    store.write_dataset(
        DATASET,
        make_frame(40),
        {
            "source": "simulation",
            "robot": ROBOT,
            "config": {"robot": {"name": "alpha"}, "noise": NOISE},
        },
    )
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "outside.txt").write_bytes(b"secret outside the store\n")
    return root, store, store.path("datasets", DATASET), outside


def _entry(path: Path) -> dict[str, object]:
    data = path.read_bytes()
    return {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}


def traversal(tmp_path: Path) -> Hostile:
    root, store, folder, outside = dataset_store(tmp_path)
    name = "../../../outside/outside.txt"
    assert (folder / name).resolve() == (outside / "outside.txt").resolve()
    edit_manifest(folder, lambda m: m["files"].__setitem__(name, _entry(outside / "outside.txt")))
    return Hostile(root, store, "datasets", DATASET, name, outside)


def absolute(tmp_path: Path) -> Hostile:
    root, store, folder, outside = dataset_store(tmp_path)
    name = str(outside / "outside.txt")
    edit_manifest(folder, lambda m: m["files"].__setitem__(name, _entry(outside / "outside.txt")))
    return Hostile(root, store, "datasets", DATASET, name, outside)


def symlinked_file(tmp_path: Path) -> Hostile:
    """samples.npz -> an identical copy outside (the checksum matches)."""
    root, store, folder, outside = dataset_store(tmp_path)
    shutil.copyfile(folder / "samples.npz", outside / "samples.npz")
    (folder / "samples.npz").unlink()
    (folder / "samples.npz").symlink_to(outside / "samples.npz")
    return Hostile(root, store, "datasets", DATASET, "samples.npz", outside)


def symlinked_folder(tmp_path: Path) -> Hostile:
    """The artifact folder itself -> an intact copy outside the store."""
    root, store, folder, outside = dataset_store(tmp_path)
    shutil.move(str(folder), str(outside / DATASET))
    folder.symlink_to(outside / DATASET, target_is_directory=True)
    return Hostile(root, store, "datasets", DATASET, "symlink", outside)


def extra_symlink(tmp_path: Path) -> Hostile:
    """A symlink to the outside file beside the listed files (not in the manifest)."""
    root, store, folder, outside = dataset_store(tmp_path)
    (folder / "notes.txt").symlink_to(outside / "outside.txt")
    return Hostile(root, store, "datasets", DATASET, "notes.txt", outside)


def extra_fifo(tmp_path: Path) -> Hostile:
    root, store, folder, outside = dataset_store(tmp_path)
    os.mkfifo(folder / "pipe")
    return Hostile(root, store, "datasets", DATASET, "pipe", outside)


def listed_fifo(tmp_path: Path) -> Hostile:
    """A listed file replaced by a fifo: opening it for reading would block forever."""
    root, store, folder, outside = dataset_store(tmp_path)
    (folder / "samples.mcap").unlink()
    os.mkfifo(folder / "samples.mcap")
    return Hostile(root, store, "datasets", DATASET, "samples.mcap", outside)


CASES = {
    "traversal": traversal,
    "absolute": absolute,
    "symlinked_file": symlinked_file,
    "symlinked_folder": symlinked_folder,
    "extra_symlink": extra_symlink,
    "extra_fifo": extra_fifo,
    "listed_fifo": listed_fifo,
}


class OpenSpy:
    """Records every file or folder opened (``open``, ``io.open``, ``os.open``: the
    successful calls) whose real path lies under ``folder``."""

    def __init__(self, folder: Path) -> None:
        self.folder = str(folder.resolve())
        self.hits: list[str] = []

    def _check(self, path: object, dir_fd: int | None = None) -> None:
        if isinstance(path, int):
            return
        text = os.fsdecode(os.fspath(path))  # type: ignore[arg-type]
        if dir_fd is not None and not os.path.isabs(text):
            text = os.path.join(os.readlink(f"/proc/self/fd/{dir_fd}"), text)
        real = os.path.realpath(text)
        if real == self.folder or real.startswith(self.folder + os.sep):
            self.hits.append(real)

    def install(self, monkeypatch: pytest.MonkeyPatch) -> None:
        real_open, real_os_open = builtins.open, os.open

        def spy_open(file, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
            opened = real_open(file, *args, **kwargs)
            self._check(file)
            return opened

        def spy_os_open(path, flags, mode=0o777, *, dir_fd=None):  # noqa: ANN001, ANN202
            opened = real_os_open(path, flags, mode, dir_fd=dir_fd)
            self._check(path, dir_fd)
            return opened

        monkeypatch.setattr(builtins, "open", spy_open)
        monkeypatch.setattr(io, "open", spy_open)
        monkeypatch.setattr(os, "open", spy_os_open)


@pytest.fixture(params=sorted(CASES))
def hostile(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Hostile]:
    case = CASES[request.param](tmp_path)
    yield case
    for path in tmp_path.rglob("*"):  # let tmp_path be removed
        if not path.is_symlink():
            path.chmod(0o755 if path.is_dir() else 0o644)


def no_secret(hostile: Hostile, *outputs: str) -> None:
    for secret in hostile.secrets:
        for output in outputs:
            assert secret not in output, (secret, output)


@pytest.mark.timeout(60)  # a fifo opened for reading would block: fail, do not hang
def test_load_refuses_on_one_line(hostile: Hostile) -> None:
    with pytest.raises(UserError) as caught:
        hostile.store.load_dataset(hostile.artifact)
    message = str(caught.value)
    assert "\n" not in message and hostile.named in message, message
    assert f"himpc store repair --root {hostile.root}" in message
    no_secret(hostile, message)


@pytest.mark.timeout(60)
def test_commands_refuse_and_read_nothing_outside(
    hostile: Hostile, monkeypatch: pytest.MonkeyPatch
) -> None:
    spy = OpenSpy(hostile.outside)
    spy.install(monkeypatch)
    trained = himpc("train-bnn", f"dataset={hostile.artifact}", f"paths.root={hostile.root}")
    line = assert_user_error(trained, hostile.named, "himpc store repair")
    shown = himpc("show", hostile.artifact, "--root", hostile.root)
    assert_user_error(shown, hostile.named)
    assert "sha256" not in shown.stdout
    listed = himpc("datasets", "--root", hostile.root)
    found = himpc("store", "verify", "--root", hostile.root)
    assert found.exit_code == EXIT_STORE_DAMAGED, found.stdout + found.stderr
    text = " ".join(found.stdout.split())
    assert hostile.artifact in text and "1 damaged" in text, text
    assert hostile.named.split("/")[-1] in found.stdout
    monkeypatch.undo()
    assert spy.hits == []
    no_secret(hostile, line, shown.stdout, shown.stderr, listed.stdout, found.stdout)


@pytest.mark.timeout(60)
def test_repair_moves_it_aside(hostile: Hostile) -> None:
    outside_before = {
        p: p.read_bytes() for p in hostile.outside.rglob("*") if p.is_file() and not p.is_symlink()
    }
    repaired = himpc("store", "repair", "--root", hostile.root)
    assert repaired.exit_code == 0, repaired.stdout + repaired.stderr
    assert "1 moved aside" in " ".join(repaired.stdout.split())
    assert not os.path.lexists(hostile.store.path(hostile.kind, hostile.artifact))
    (aside,) = (hostile.root / ".damaged" / hostile.kind).iterdir()
    assert aside.name.startswith(hostile.artifact)
    assert {p: p.read_bytes() for p in outside_before} == outside_before
    again = himpc("store", "verify", "--root", hostile.root)
    assert again.exit_code == 0, again.stdout
    no_secret(hostile, repaired.stdout)


def test_intact_store_verifies_and_loads(tmp_path: Path) -> None:
    """The control: the untampered artifacts of the cases above are fine."""
    root, store, _, _ = dataset_store(tmp_path)
    frame, manifest = store.load_dataset(DATASET)
    assert len(frame) == 40 and manifest["id"] == DATASET
    ok = himpc("store", "verify", "--root", root)
    assert ok.exit_code == 0 and "no problem found" in ok.stdout


def test_written_file_names_must_stay_inside(store: ArtifactStore) -> None:
    for name in ("../x", "/tmp/x", "a/b", "..", ".hidden", "a\\b", ""):
        with pytest.raises(ValueError, match="bad artifact file name"):
            store.write_artifact("datasets", "ds-cccccccccccc", {name: b"x"}, {})
    assert not store.kind_dir("datasets").exists() or not any(store.kind_dir("datasets").iterdir())


# --------------------------------------------------------------------------- lineage
def _linear_model(store: ArtifactStore, dataset: str, robot: dict, n_motors: int) -> str:
    """A real (loadable) model of θ_0..θ_{n-1} -> p_x/y/z, recorded like train-bnn does:
    lineage, robot, dataset_config and the identity its id is hashed from."""
    n_in, n_out = n_motors, 3
    rng = np.random.default_rng(0)
    spec = BNNSpec(
        n_inputs=n_in,
        hidden=(),
        n_networks=n_out,
        noise_var=(1e-4,) * n_out,
        input_names=tuple(f"theta_{i}" for i in range(n_in)),
        output_names=("p_x", "p_y", "p_z"),
    )
    curves = TrainingCurves(*(np.zeros((1, n_out)) for _ in TrainingCurves.NAMES))
    bnn = TrainedBNN(
        spec,
        TrainConfig(),
        [rng.normal(size=(n_out, n_in, 1))],
        [np.full((n_out, n_in, 1), 0.1)],
        [np.zeros((n_out, 1))],
        [np.full((n_out, 1), 0.1)],
        np.zeros(n_in),
        np.ones(n_in),
        np.zeros(n_out),
        np.ones(n_out),
        np.full(n_out, 1e-4),
        curves,
        np.zeros(n_out),
        0,
    )
    columns = GroupColumns([f"theta_{i}" for i in range(n_in)], ["p_x", "p_y", "p_z"], [])
    identity = {"bnn": {"hidden": []}, "dataset": dataset, "seed": 0, "drop_nonfinite": False}
    model_id = content_id("models", identity)
    data_config = store.read_manifest("datasets", dataset)["config"]
    write_model(
        store,
        model_id,
        {"kinematic": LearnedGroup(bnn, columns)},
        {
            "lineage": {"dataset": dataset},
            "robot": robot,
            "config": identity,
            "dataset_config": {k: data_config.get(k) for k in ("robot", "noise")},
        },
    )
    return model_id


@pytest.fixture
def forged(tmp_path: Path) -> Iterator[tuple[Path, ArtifactStore, str]]:
    """A 5-motor model of robot alpha whose manifest was edited to name the 4-motor
    dataset of robot beta."""
    root = tmp_path / "store"
    store = ArtifactStore(root)
    store.write_dataset(
        DATASET,
        make_frame(40, n_motors=5),
        {
            "source": "simulation",
            "robot": ROBOT,
            "config": {"robot": {"name": "alpha"}, "noise": NOISE},
        },
    )
    store.write_dataset(
        OTHER_DATASET,
        make_frame(40, n_motors=4, seed=1),
        {
            "source": "simulation",
            "robot": OTHER_ROBOT,
            "config": {"robot": {"name": "beta"}, "noise": NOISE},
        },
    )
    model_id = _linear_model(store, DATASET, ROBOT, 5)
    assert load_model(store, model_id).dataset_id == DATASET  # intact: loads
    assert himpc("store", "verify", "--root", root).exit_code == 0
    edit_manifest(
        store.path("models", model_id), lambda m: m["lineage"].__setitem__("dataset", OTHER_DATASET)
    )
    yield root, store, model_id
    for path in tmp_path.rglob("*"):
        path.chmod(0o755 if path.is_dir() else 0o644)


def test_forged_lineage_refused_when_used(forged: tuple[Path, ArtifactStore, str]) -> None:
    root, store, model_id = forged
    with pytest.raises(UserError) as caught:
        load_model(store, model_id)
    message = str(caught.value)
    assert "\n" not in message and model_id in message and OTHER_DATASET in message
    assert "robot 'beta' (4 motors), not 'alpha' (5 motors)" in message, message
    assert "theta_4" in message and f"trained on {DATASET}" in message
    tracked = himpc("track", f"model={model_id}", f"paths.root={root}")
    assert_user_error(
        tracked, model_id, "forged or inconsistent lineage", "'beta'", "himpc store repair"
    )
    assert not store.kind_dir("runs").exists()  # nothing ran, nothing recorded
    evaluated = himpc("evaluate-model", f"model={model_id}", f"paths.root={root}")
    assert_user_error(evaluated, model_id, "forged or inconsistent lineage")


def test_forged_lineage_verify_and_repair(forged: tuple[Path, ArtifactStore, str]) -> None:
    root, store, model_id = forged
    found = himpc("store", "verify", "--root", root)
    assert found.exit_code == EXIT_STORE_DAMAGED, found.stdout + found.stderr
    text = " ".join(found.stdout.split())
    assert model_id in text and "forged or inconsistent lineage" in text, text
    assert "3 artifacts checked, 1 damaged" in text
    repaired = himpc("store", "repair", "--root", root)
    assert repaired.exit_code == 0, repaired.stdout + repaired.stderr
    assert not store.exists("models", model_id)
    (aside,) = (root / ".damaged" / "models").iterdir()
    assert aside.name.startswith(model_id)
    assert store.exists("datasets", DATASET) and store.exists("datasets", OTHER_DATASET)
    assert himpc("store", "verify", "--root", root).exit_code == 0


def test_model_of_a_missing_dataset_is_refused_when_used(tmp_path: Path) -> None:
    root = tmp_path / "store"
    store = ArtifactStore(root)
    store.write_dataset(
        DATASET,
        make_frame(40),
        {"source": "simulation", "robot": ROBOT, "config": {"robot": {"name": "alpha"}}},
    )
    model_id = _linear_model(store, DATASET, ROBOT, 5)
    shutil.rmtree(store.path("datasets", DATASET))
    assert_user_error(
        himpc("track", f"model={model_id}", f"paths.root={root}"),
        model_id,
        f"dataset {DATASET} is not in {root / 'datasets'}",
    )
    found = himpc("store", "verify", "--root", root)  # a broken link: reported, kept
    assert found.exit_code == EXIT_STORE_DAMAGED
    assert f"dataset {DATASET} is missing" in " ".join(found.stdout.split())


def test_forged_run_lineage_reported(tmp_path: Path) -> None:
    """A run whose manifest names another robot than its model's is damage too."""
    root = tmp_path / "store"
    store = ArtifactStore(root)
    store.write_dataset(DATASET, make_frame(40), {"source": "simulation", "robot": ROBOT})
    store.write_artifact(
        "models",
        "md-cccccccccccc",
        {"w.bin": b"w"},
        {"lineage": {"dataset": DATASET}, "robot": ROBOT},
    )
    store.write_artifact(
        "runs",
        "run-dddddddddddd",
        {"metrics.json": b"{}"},
        {"lineage": {"model": "md-cccccccccccc", "dataset": OTHER_DATASET}, "robot": OTHER_ROBOT},
    )
    found = himpc("store", "verify", "--root", root)
    assert found.exit_code == EXIT_STORE_DAMAGED
    text = " ".join(found.stdout.split())
    assert "run-dddddddddddd" in text and "model md-cccccccccccc is of robot 'alpha'" in text
    assert f"trained on {DATASET}" in text and "1 damaged" in text


@pytest.mark.parametrize(
    "name", ["sub/samples.npz", "..", ".", ".hidden", "a\\b", "x\0y", MANIFEST]
)
def test_manifest_names_outside_a_plain_file_are_damage(tmp_path: Path, name: str) -> None:
    root, store, folder, _ = dataset_store(tmp_path)
    edit_manifest(folder, lambda m: m["files"].__setitem__(name, {"sha256": "0", "bytes": 1}))
    with pytest.raises(UserError, match="manifest names file") as caught:
        store.verify("datasets", DATASET)
    assert f"himpc store repair --root {root}" in str(caught.value)
    assert store.list("datasets")[0]["error"] == str(caught.value)


def test_every_special_file_kind_is_named() -> None:
    import stat

    from himpc_cli.store.artifacts import mode_problem

    assert mode_problem(stat.S_IFREG | 0o444) is None
    for mode, word in (
        (stat.S_IFLNK, "symlink"),
        (stat.S_IFDIR, "folder"),
        (stat.S_IFIFO, "fifo"),
        (stat.S_IFSOCK, "socket"),
        (stat.S_IFCHR, "device"),
        (stat.S_IFBLK, "device"),
    ):
        assert word in (mode_problem(mode | 0o644) or ""), mode


def test_socket_and_subfolder_in_an_artifact_are_damage(tmp_path: Path) -> None:
    import socket

    root, store, folder, _ = dataset_store(tmp_path)
    (folder / "sub").mkdir()
    with pytest.raises(UserError, match="sub: is a folder"):
        store.verify("datasets", DATASET)
    (folder / "sub").rmdir()
    cwd = os.getcwd()
    os.chdir(folder)  # a short relative path: AF_UNIX paths are limited to 108 bytes
    try:
        with socket.socket(socket.AF_UNIX) as sock:
            sock.bind("sock")
            with pytest.raises(UserError, match="sock: is a socket"):
                store.verify("datasets", DATASET)
    finally:
        os.chdir(cwd)
