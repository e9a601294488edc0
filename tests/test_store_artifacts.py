"""The artifact store: atomic writes, immutability, verification, resolution."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from himpc_cli.errors import UserError
from himpc_cli.store import ArtifactStore, canonical_json, content_id
from himpc_cli.store.artifacts import MANIFEST, TMP_PREFIX, sha256_file


def snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Bytes and mtime (ns) of every file below ``folder``."""
    return {
        str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_write_then_verify(store):
    path = store.write_artifact(
        "models", "md-1", {"a.bin": b"abc", "b.txt": lambda p: p.write_text("hello")}, {"note": 1}
    )
    assert path == store.root / "models" / "md-1"
    manifest = store.verify("models", "md-1")
    assert manifest["id"] == "md-1" and manifest["kind"] == "models" and manifest["note"] == 1
    assert manifest["files"]["a.bin"]["sha256"] == sha256_file(path / "a.bin")
    assert manifest["files"]["b.txt"]["bytes"] == 5
    assert "python" in manifest["software"] and manifest["created"].endswith("Z")
    assert not any(p.name.startswith(TMP_PREFIX) for p in path.parent.iterdir())


def test_crash_mid_write_leaves_nothing_visible(store):
    def boom(path: Path) -> None:
        path.write_bytes(b"half")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        store.write_artifact("datasets", "ds-x", {"a": b"1", "b": boom}, {})
    assert not store.exists("datasets", "ds-x")
    assert list((store.root / "datasets").iterdir()) == []
    assert store.list("datasets") == []


KILLED_WRITER = textwrap.dedent("""
    import sys, time
    from himpc_cli.store import ArtifactStore

    def slow(path):
        path.write_bytes(b"partial")
        print("writing", flush=True)
        time.sleep(60)

    ArtifactStore(sys.argv[1]).write_artifact("datasets", "ds-killed", {"a": slow}, {})
""")


def test_killed_writer_leaves_only_stale_tmp_which_is_cleaned(store):
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, str(store.root)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "writing"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    kind_dir = store.root / "datasets"
    leftovers = list(kind_dir.iterdir())
    assert len(leftovers) == 1 and leftovers[0].name.startswith(TMP_PREFIX + "ds-killed")
    assert not store.exists("datasets", "ds-killed")
    assert store.list("datasets") == []
    with pytest.raises(UserError, match="no dataset 'ds-killed'"):
        store.resolve("datasets", "ds-killed")
    store.write_artifact("datasets", "ds-other", {"a": b"x"}, {})
    assert [p.name for p in kind_dir.iterdir()] == ["ds-other"]


def test_live_tmp_of_another_writer_is_kept(store):
    kind_dir = store.root / "datasets"
    kind_dir.mkdir(parents=True)
    from himpc_cli.store.artifacts import _host

    live = kind_dir / f"{TMP_PREFIX}ds-a-{_host()}-{os.getpid()}-abcd"
    live.mkdir()
    store.write_artifact("datasets", "ds-b", {"a": b"x"}, {})
    assert live.is_dir()


def test_existing_id_is_reused_not_rewritten(store):
    path = store.write_artifact("runs", "run-1", {"a": b"first"}, {"v": 1})
    before = snapshot(path)
    time.sleep(0.01)
    again = store.write_artifact("runs", "run-1", {"a": b"second"}, {"v": 2})
    assert again == path and snapshot(path) == before
    assert store.read_manifest("runs", "run-1")["v"] == 1


def test_files_are_read_only(store):
    path = store.write_artifact("runs", "run-ro", {"a": b"x"}, {})
    assert not os.access(path / "a", os.W_OK) or os.geteuid() == 0
    assert (path / "a").stat().st_mode & 0o222 == 0


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete"])
def test_corrupt_file_named_and_nothing_modified(store, damage):
    path = store.write_artifact("datasets", "ds-c", {"data.bin": b"0123456789"}, {})
    target = path / "data.bin"
    target.chmod(0o644)
    if damage == "flip":
        target.write_bytes(b"0123456780")
    elif damage == "truncate":
        target.write_bytes(b"01234")
    else:
        target.unlink()
    before = snapshot(store.root)
    with pytest.raises(UserError) as info:
        store.verify("datasets", "ds-c")
    assert str(target) in str(info.value)
    assert snapshot(store.root) == before


def test_bad_manifest_named(store):
    path = store.write_artifact("datasets", "ds-m", {"a": b"x"}, {})
    manifest = path / MANIFEST
    manifest.chmod(0o644)
    manifest.write_text("{not json")
    before = snapshot(store.root)
    with pytest.raises(UserError, match="manifest.json: manifest unreadable"):
        store.verify("datasets", "ds-m")
    listed = store.list("datasets")
    assert listed[0]["id"] == "ds-m" and "manifest unreadable" in listed[0]["error"]
    manifest.unlink()
    with pytest.raises(UserError, match="manifest missing"):
        store.verify("datasets", "ds-m")
    assert snapshot(store.root) == {k: v for k, v in before.items() if MANIFEST not in k}


def test_tampered_manifest_hash_mismatch(store):
    path = store.write_artifact("datasets", "ds-h", {"a": b"x"}, {})
    manifest_path = path / MANIFEST
    manifest = json.loads(manifest_path.read_text())
    manifest["files"]["a"]["sha256"] = "0" * 64
    manifest_path.chmod(0o644)
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(UserError, match=r"/a: corrupt"):
        store.verify("datasets", "ds-h")


def test_missing_id_names_id_and_store(store):
    with pytest.raises(UserError) as info:
        store.verify("datasets", "ds-nope")
    assert "ds-nope" in str(info.value) and str(store.root / "datasets") in str(info.value)
    with pytest.raises(UserError, match="latest"):
        store.resolve("datasets", "latest")


def test_latest_and_prefix_resolution(store):
    store.write_artifact("datasets", "ds-aaaa1111", {"a": b"1"}, {})
    time.sleep(0.002)
    store.write_artifact("datasets", "ds-bbbb2222", {"a": b"2"}, {})
    assert store.resolve("datasets", "latest") == "ds-bbbb2222"
    assert store.resolve("datasets", "ds-aaaa") == "ds-aaaa1111"
    assert [m["id"] for m in store.list("datasets")] == ["ds-aaaa1111", "ds-bbbb2222"]
    with pytest.raises(UserError, match="ambiguous"):
        store.resolve("datasets", "ds-")


def test_canonical_json_and_content_id():
    a = {"b": [1, 2.5, (3, 4)], "a": {"y": 1e-9, "x": "s"}}
    b = {"a": {"x": "s", "y": 1e-9}, "b": [1, 2.5, [3, 4]]}
    assert canonical_json(a) == canonical_json(b)
    assert content_id("datasets", a) == content_id("datasets", b)
    assert content_id("datasets", a).startswith("ds-") and len(content_id("datasets", a)) == 15
    assert content_id("datasets", {"a": 1}) != content_id("datasets", {"a": 1.0000000001})
    with pytest.raises(ValueError):
        canonical_json({"a": float("nan")})


def test_store_root_expands_user():
    assert ArtifactStore("~/x").root == Path.home() / "x"
