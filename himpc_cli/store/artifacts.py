"""Immutable, atomically written, content-addressed artifacts.

Layout: ``<root>/<kind>/<id>/`` holding the artifact's files and ``manifest.json``
(kinds: ``datasets``; later ``models`` and ``runs``).

Write protocol (``write_artifact``):

1. create ``<root>/<kind>/.tmp-<id>-<host>-<pid>-<random>/`` and write every file there,
   fsynced, read-only;
2. write ``manifest.json`` LAST, holding the sha256 and size of every file;
3. rename the temp dir to ``<root>/<kind>/<id>/`` (one atomic ``rename``; it fails if
   the id exists, so two concurrent writers cannot mix files).

A crash at any point leaves at most a ``.tmp-*`` dir, which listing ignores and a later
write removes once stale (its writer process is gone, or it is older than a day). An
artifact that exists is never rewritten: writing an existing id verifies it and reuses it.

Loading never modifies anything; it verifies every file against the manifest and raises
``UserError`` naming the id, file or manifest that is missing, unparsable or corrupt.

Containment: an artifact is a real folder of plain, regular files. Every read goes through
the folder opened with ``O_NOFOLLOW | O_DIRECTORY`` and each file is ``lstat``-ed and
then opened relative to it with ``O_NOFOLLOW`` (``O_NONBLOCK``, so a fifo cannot block),
and must be a regular file both times. A manifest naming a file with a directory part,
``..``, an absolute path or a hidden name, an artifact folder that is a symlink, and any
entry of the folder that is a symlink, a folder or a special file (fifo, socket, device),
listed or not, is damage: nothing outside the folder is ever opened.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import errno
import hashlib
import importlib.metadata as metadata
import json
import math
import os
import platform
import secrets
import shutil
import socket
import stat
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from himpc_cli.errors import UserError
from himpc_cli.store.faults import is_storage_error, storage_error, write_problem

if TYPE_CHECKING:
    import pandas as pd

MANIFEST = "manifest.json"
"""Name of the manifest inside every artifact dir."""
TMP_PREFIX = ".tmp-"
"""Prefix of in-progress (or crashed) artifact dirs; never listed."""
STALE_TMP_AGE_S = 24 * 3600.0
"""Age after which a temp dir of another host counts as stale [s]."""
ID_PREFIX: dict[str, str] = {"datasets": "ds", "models": "md", "evaluations": "ev", "runs": "run"}
"""Id prefix per artifact kind."""
SCHEMA_VERSION = 1
"""Version of the manifest layout written here."""
VERSIONED_PACKAGES = (
    "himpc",
    "numpy",
    "pandas",
    "torch",
    "casadi",
    "dartpy",
    "mcap",
    "hydra-core",
    "omegaconf",
)
"""Packages whose versions every manifest records."""

FileSource = bytes | Callable[[Path], None]
"""Content of one artifact file: the bytes, or a writer called with the target path."""
_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC
"""Flags opening an artifact folder: a symlink fails (ELOOP), so does a non-folder."""
_FILE_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
"""Flags opening a file inside an artifact folder (no symlink; a fifo does not block)."""


class UnsafeEntry(Exception):
    """An entry of an artifact folder that must not be read (``str``: why)."""


def name_problem(name: object) -> str | None:
    """Why ``name`` cannot name a file inside an artifact folder (a plain, visible file
    name: no directory part, not ``.``/``..``, not absolute), or None if it can."""
    if not isinstance(name, str) or not name:
        return "is not a file name"
    if "/" in name or "\\" in name or "\0" in name or name in (".", ".."):
        return "points outside the artifact folder (a plain file name is required)"
    if name.startswith("."):
        return "is a hidden name (artifacts hold no hidden files)"
    return None


def mode_problem(mode: int) -> str | None:
    """Why an entry of this ``st_mode`` must not be in an artifact folder, or None for a
    regular file."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISLNK(mode):
        return "is a symlink (an artifact holds regular files only)"
    if stat.S_ISDIR(mode):
        return "is a folder (an artifact holds regular files only)"
    what = (
        "a fifo"
        if stat.S_ISFIFO(mode)
        else "a socket"
        if stat.S_ISSOCK(mode)
        else "a device"
        if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
        else "not a regular file"
    )
    return f"is {what} (an artifact holds regular files only)"


@contextlib.contextmanager
def open_folder(folder: Path) -> Iterator[int]:
    """A descriptor of the artifact folder ``folder``, which must be a real folder (not a
    symlink). ``FileNotFoundError`` if it is gone, ``UnsafeEntry`` if it is a symlink or
    not a folder, other ``OSError`` as raised."""
    try:
        fd = os.open(folder, _DIR_FLAGS)
    except OSError as exc:
        if exc.errno not in (errno.ELOOP, errno.ENOTDIR):
            raise
        try:
            mode = os.lstat(folder).st_mode
        except OSError:
            raise exc from None
        if stat.S_ISDIR(mode):
            raise
        kind = "is a symlink" if stat.S_ISLNK(mode) else "is not a folder"
        raise UnsafeEntry(f"{kind} (an artifact is a real folder of the store)") from None
    try:
        yield fd
    finally:
        os.close(fd)


def open_member(dir_fd: int, name: str) -> int:
    """A read descriptor of the regular file ``name`` in the folder ``dir_fd``: checked
    with ``lstat`` before it is opened (no symlink, fifo, device, socket or folder is ever
    opened), opened without following symlinks and checked again.
    ``FileNotFoundError`` if missing, ``UnsafeEntry`` if not a plain regular file."""
    problem = name_problem(name)
    if problem is not None:
        raise UnsafeEntry(problem)
    problem = mode_problem(os.stat(name, dir_fd=dir_fd, follow_symlinks=False).st_mode)
    if problem is not None:
        raise UnsafeEntry(problem)
    try:
        fd = os.open(name, _FILE_FLAGS, dir_fd=dir_fd)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UnsafeEntry(mode_problem(stat.S_IFLNK) or "") from None
        raise
    problem = mode_problem(os.fstat(fd).st_mode)
    if problem is not None:
        os.close(fd)
        raise UnsafeEntry(problem)
    return fd


def read_member(dir_fd: int, name: str) -> bytes:
    """The bytes of the regular file ``name`` in the folder ``dir_fd`` (``open_member``)."""
    with os.fdopen(open_member(dir_fd, name), "rb") as f:
        return f.read()


def sha256_member(dir_fd: int, name: str) -> str:
    """Hex sha256 of the regular file ``name`` in the folder ``dir_fd`` (``open_member``)."""
    digest = hashlib.sha256()
    with os.fdopen(open_member(dir_fd, name), "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def folder_problems(dir_fd: int) -> list[tuple[str, str]]:
    """(name, why) of every entry of the folder ``dir_fd`` that is not a regular file
    (checked with ``lstat``, nothing is opened)."""
    found = []
    for name in sorted(os.listdir(dir_fd)):
        try:
            mode = os.stat(name, dir_fd=dir_fd, follow_symlinks=False).st_mode
        except FileNotFoundError:
            continue
        problem = mode_problem(mode)
        if problem is not None:
            found.append((name, problem))
    return found


def to_plain(obj: Any) -> Any:
    """JSON-able plain data from dataclasses, OmegaConf containers, tuples, paths."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(obj, DictConfig | ListConfig):
            return to_plain(OmegaConf.to_container(obj, resolve=True))
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        pass
    if is_dataclass(obj) and not isinstance(obj, type):
        return to_plain(asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_plain(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return obj.item()
    return obj


def canonical_json(obj: Any) -> bytes:
    """Canonical UTF-8 JSON of ``obj``: sorted keys, no whitespace, floats as ``repr``
    (exact), tuples as lists. Non-finite floats are rejected (no canonical form)."""
    plain = to_plain(obj)

    def check(value: Any) -> None:
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"non-finite float {value!r} has no canonical JSON form")
        if isinstance(value, dict):
            for v in value.values():
                check(v)
        elif isinstance(value, list):
            for v in value:
                check(v)

    check(plain)
    return json.dumps(plain, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode()


def content_id(kind: str, content: Any) -> str:
    """``<prefix>-<12 hex>``: the first 48 bits of sha256(canonical_json(content))."""
    prefix = ID_PREFIX.get(kind, kind.rstrip("s"))
    return f"{prefix}-{hashlib.sha256(canonical_json(content)).hexdigest()[:12]}"


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def package_versions(names: tuple[str, ...] = VERSIONED_PACKAGES) -> dict[str, str]:
    """Installed versions of ``names`` (``"not installed"`` if absent) and of Python."""
    versions = {"python": platform.python_version()}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def utc_now() -> str:
    """ISO-8601 UTC timestamp with microseconds, e.g. ``2025-01-31T12:00:00.123456Z``."""
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _host() -> str:
    """Host name without '-' (the temp-dir name separator)."""
    return socket.gethostname().replace("-", "_") or "host"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def read_artifact_file(folder: Path, name: str, manifest: Mapping[str, Any] | None = None) -> bytes:
    """``ArtifactStore.read_file`` for the artifact folder ``folder``
    (``<root>/<kind>/<id>``), for code that holds the folder rather than the store."""
    folder = Path(folder)
    store = ArtifactStore(folder.parent.parent)
    return store.read_file(folder.parent.name, folder.name, name, manifest)


class ArtifactStore:
    """Artifacts of every kind under one root directory (``paths.root``)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root).expanduser().absolute()

    def __repr__(self) -> str:
        return f"ArtifactStore({str(self.root)!r})"

    # ----------------------------------------------------------------- locations
    def kind_dir(self, kind: str) -> Path:
        """``<root>/<kind>``."""
        if not kind or "/" in kind or kind.startswith("."):
            raise ValueError(f"bad artifact kind {kind!r}")
        return self.root / kind

    def path(self, kind: str, artifact_id: str) -> Path:
        """``<root>/<kind>/<id>`` (whether or not it exists)."""
        if not artifact_id or "/" in artifact_id or artifact_id.startswith("."):
            raise UserError(f"bad {kind} id {artifact_id!r}")
        return self.kind_dir(kind) / artifact_id

    def exists(self, kind: str, artifact_id: str) -> bool:
        """Whether a complete artifact (its dir with a manifest) exists; a symlinked
        folder or manifest does not count (``lstat``, nothing followed)."""
        folder = self.path(kind, artifact_id)
        try:
            return stat.S_ISDIR(os.lstat(folder).st_mode) and stat.S_ISREG(
                os.lstat(folder / MANIFEST).st_mode
            )
        except OSError:
            return False

    def repair_hint(self) -> str:
        """The command that moves damaged artifacts aside (named in every damage error)."""
        return f"`himpc store repair --root {self.root}` moves it aside"

    def _damaged(self, message: str) -> UserError:
        return UserError(
            f"{message}; damaged artifact: {self.repair_hint()} so the same "
            "command can re-create it"
        )

    def check_root(self) -> None:
        """UserError if ``paths.root`` exists but is not a folder."""
        if self.root.exists() and not self.root.is_dir():
            raise UserError(f"paths.root {self.root}: is a file, not a folder")

    def require_writable(self, kind: str, artifact_id: str | None = None) -> None:
        """Check, before any work, that artifact ``artifact_id`` of ``kind`` can be
        written: the root is a folder, no damaged folder of that id is in the way, and a
        probe file can be written (read-only file system, permissions, full disk).
        Creates nothing; raises a one-line ``UserError`` naming the path and the cause."""
        self.check_root()
        if artifact_id is not None:
            folder = self.path(kind, artifact_id)
            if os.path.lexists(folder) and not self.exists(kind, artifact_id):
                raise self._damaged(
                    f"{folder}: in the way of the new artifact (no "
                    f"{MANIFEST}: an incomplete or damaged folder)"
                )
        problem = write_problem(self.kind_dir(kind))
        if problem is not None:
            raise UserError(f"cannot write {kind} to the store: {problem}")

    # ----------------------------------------------------------------- writing
    def write_artifact(
        self,
        kind: str,
        artifact_id: str,
        files: Mapping[str, FileSource],
        manifest: Mapping[str, Any],
    ) -> Path:
        """Write an artifact atomically (see module docstring); returns its dir.

        ``files`` maps file names (no directories) to bytes or to a writer
        ``f(path) -> None``. ``manifest`` is extended with ``id``, ``kind``,
        ``created``, ``schema_version``, ``software`` (unless given) and ``files``
        ({name: {sha256, bytes}}). If the id already exists the existing artifact is
        verified and reused (nothing is written).
        """
        final = self.path(kind, artifact_id)
        if self.exists(kind, artifact_id):
            self.verify(kind, artifact_id)
            return final
        for name in files:
            if name == MANIFEST or name_problem(name) is not None:
                raise ValueError(f"bad artifact file name {name!r}")
        self.require_writable(kind, artifact_id)
        try:
            return self._write_new(kind, artifact_id, files, manifest)
        except OSError as exc:
            if is_storage_error(exc):
                raise storage_error(
                    exc, f"cannot write {kind} '{artifact_id}' (nothing was stored)", final
                ) from None
            raise

    def _write_new(
        self,
        kind: str,
        artifact_id: str,
        files: Mapping[str, FileSource],
        manifest: Mapping[str, Any],
    ) -> Path:
        final = self.path(kind, artifact_id)
        kind_dir = self.kind_dir(kind)
        kind_dir.mkdir(parents=True, exist_ok=True)
        self.clean_stale_tmp(kind)
        tmp = kind_dir / (
            f"{TMP_PREFIX}{artifact_id}-{_host()}-{os.getpid()}-{secrets.token_hex(4)}"
        )
        tmp.mkdir()
        try:
            entries = {}
            for name, source in files.items():
                target = tmp / name
                if callable(source):
                    source(target)
                else:
                    target.write_bytes(bytes(source))
                with open(target, "rb+") as f:
                    os.fsync(f.fileno())
                entries[name] = {"sha256": sha256_file(target), "bytes": target.stat().st_size}
                target.chmod(0o444)
            full = dict(manifest)
            full.update(
                {
                    "id": artifact_id,
                    "kind": kind,
                    "schema_version": SCHEMA_VERSION,
                    "created": utc_now(),
                    "files": entries,
                }
            )
            full.setdefault("software", package_versions())
            text = json.dumps(to_plain(full), indent=2, sort_keys=False) + "\n"
            manifest_path = tmp / MANIFEST
            with open(manifest_path, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            manifest_path.chmod(0o444)
            _fsync_dir(tmp)
            try:
                os.rename(tmp, final)
            except OSError as exc:
                if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                    raise
                if not self.exists(kind, artifact_id):
                    raise self._damaged(
                        f"{final}: in the way of the new artifact (no "
                        f"{MANIFEST}: an incomplete or damaged folder)"
                    ) from None
                # a concurrent writer of the same content finished first: reuse its result
                shutil.rmtree(tmp, ignore_errors=True)
                self.verify(kind, artifact_id)
                return final
            _fsync_dir(kind_dir)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return final

    def clean_stale_tmp(self, kind: str) -> list[Path]:
        """Remove temp dirs left by crashed writers (their process on this host is gone,
        or they are older than ``STALE_TMP_AGE_S``); returns the removed dirs."""
        kind_dir = self.kind_dir(kind)
        if not kind_dir.is_dir():
            return []
        host = _host()
        removed = []
        for tmp in kind_dir.glob(f"{TMP_PREFIX}*"):
            parts = tmp.name.rsplit("-", 3)
            stale = False
            try:
                age = time.time() - tmp.stat().st_mtime
            except OSError:
                continue
            if len(parts) == 4 and parts[1] == host and parts[2].isdigit():
                stale = not _pid_alive(int(parts[2]))
            if age > STALE_TMP_AGE_S:
                stale = True
            if stale:
                shutil.rmtree(tmp, ignore_errors=True)
                removed.append(tmp)
        return removed

    # ----------------------------------------------------------------- reading
    def _no_artifact(self, kind: str, artifact_id: str) -> UserError:
        return UserError(
            f"no {kind[:-1] if kind.endswith('s') else kind} "
            f"'{artifact_id}' in {self.kind_dir(kind)}"
        )

    @contextlib.contextmanager
    def _folder(self, kind: str, artifact_id: str) -> Iterator[int]:
        """The artifact folder opened without following symlinks (``open_folder``);
        UserError if it is missing, a symlink or not a folder."""
        folder = self.path(kind, artifact_id)
        try:
            with open_folder(folder) as fd:
                yield fd
        except FileNotFoundError:
            raise self._no_artifact(kind, artifact_id) from None
        except UnsafeEntry as exc:
            if not os.path.islink(folder):  # e.g. a file named like an id
                raise self._no_artifact(kind, artifact_id) from None
            raise self._damaged(f"{folder}: the artifact folder {exc}") from None
        except OSError as exc:
            raise self._damaged(f"{folder}: unreadable: {exc.strerror or exc}") from None

    def read_manifest(self, kind: str, artifact_id: str) -> dict[str, Any]:
        """The parsed manifest of an artifact (files are not checked, only their names:
        each must be a plain file name inside the folder, see ``name_problem``)."""
        folder = self.path(kind, artifact_id)
        path = folder / MANIFEST
        with self._folder(kind, artifact_id) as fd:
            try:
                text = read_member(fd, MANIFEST)
            except FileNotFoundError:
                raise self._damaged(
                    f"{path}: manifest missing (incomplete or damaged artifact)"
                ) from None
            except UnsafeEntry as exc:
                raise self._damaged(f"{path}: manifest {exc}") from None
            except OSError as exc:
                raise self._damaged(f"{path}: manifest unreadable: {exc.strerror or exc}") from None
        try:
            manifest = json.loads(text.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise self._damaged(f"{path}: manifest unreadable: {exc}") from None
        if not isinstance(manifest, dict) or not isinstance(manifest.get("files"), dict):
            raise self._damaged(f"{path}: manifest malformed (no 'files' table)")
        if manifest.get("id") != artifact_id:
            raise self._damaged(
                f"{path}: manifest id {manifest.get('id')!r} does not match "
                f"the directory name '{artifact_id}'"
            )
        for name in manifest["files"]:
            problem = name_problem(name) or (None if name != MANIFEST else "is the manifest itself")
            if problem is not None:
                raise self._damaged(f"{path}: manifest names file {name!r}, which {problem}")
        return manifest

    def verify(self, kind: str, artifact_id: str) -> dict[str, Any]:
        """Check the artifact folder (every entry a regular file: no symlink, folder or
        special file, listed or not) and every file against the manifest's sha256;
        returns the manifest."""
        manifest = self.read_manifest(kind, artifact_id)
        folder = self.path(kind, artifact_id)
        with self._folder(kind, artifact_id) as fd:
            for name, problem in folder_problems(fd):
                raise self._damaged(f"{folder / name}: {problem}")
            for name, entry in manifest["files"].items():
                path = folder / name
                expected = entry.get("sha256") if isinstance(entry, dict) else None
                with self._member_errors(kind, artifact_id, path):
                    actual = sha256_member(fd, name)
                if actual != expected:
                    raise self._damaged(
                        f"{path}: corrupt (sha256 {actual[:12]}… does not "
                        f"match the manifest's {str(expected)[:12]}…)"
                    )
        return manifest

    @contextlib.contextmanager
    def _member_errors(self, kind: str, artifact_id: str, path: Path) -> Iterator[None]:
        """Reading file ``path`` of an artifact: a missing, unsafe or unreadable file is
        damage (one-line ``UserError`` with the repair hint)."""
        try:
            yield
        except FileNotFoundError:
            raise self._damaged(f"{path}: file missing from {kind} '{artifact_id}'") from None
        except UnsafeEntry as exc:
            raise self._damaged(f"{path}: {exc}") from None
        except OSError as exc:
            raise self._damaged(f"{path}: unreadable: {exc.strerror or exc}") from None

    def read_file(
        self, kind: str, artifact_id: str, name: str, manifest: Mapping[str, Any] | None = None
    ) -> bytes:
        """The bytes of file ``name`` of an artifact, read through the checked folder
        (``open_member``: a plain regular file inside it) and checked against the
        manifest's sha256 (``manifest``: the artifact's, read if not given). The one way
        stages read an artifact's files."""
        if manifest is None:
            manifest = self.read_manifest(kind, artifact_id)
        path = self.path(kind, artifact_id) / name
        entry = manifest.get("files", {}).get(name)
        if not isinstance(entry, dict):
            raise self._damaged(
                f"{path}: not a file of {kind} '{artifact_id}' (its manifest does not list it)"
            )
        with self._folder(kind, artifact_id) as fd, self._member_errors(kind, artifact_id, path):
            data = read_member(fd, name)
        actual = hashlib.sha256(data).hexdigest()
        if actual != entry.get("sha256"):
            raise self._damaged(
                f"{path}: corrupt (sha256 {actual[:12]}… does not match the "
                f"manifest's {str(entry.get('sha256'))[:12]}…)"
            )
        return data

    def list(self, kind: str) -> list[dict[str, Any]]:
        """Manifests of every complete artifact of ``kind``, oldest first by ``created``.

        Temp dirs are skipped; an artifact whose manifest cannot be read is listed as
        ``{"id": <dir name>, "error": <message>}`` (sorted first) so it stays visible.
        """
        self.check_root()
        kind_dir = self.kind_dir(kind)
        if not kind_dir.is_dir():
            return []
        out = []
        for folder in sorted(kind_dir.iterdir()):
            if folder.name.startswith(".") or not (folder.is_dir() or folder.is_symlink()):
                continue
            try:
                out.append(self.read_manifest(kind, folder.name))
            except UserError as exc:
                out.append({"id": folder.name, "error": str(exc)})
        return sorted(out, key=lambda m: (str(m.get("created", "")), m["id"]))

    def resolve(self, kind: str, ref: str) -> str:
        """The id meant by ``ref``: ``latest`` (newest ``created``), an exact id, or a
        unique prefix of one."""
        ref = ref.strip()
        if ref == "latest":
            valid = [m for m in self.list(kind) if "error" not in m]
            if not valid:
                raise UserError(
                    f"no {kind} in {self.kind_dir(kind)} ('latest' resolves to nothing)"
                )
            return str(valid[-1]["id"])
        if os.path.lexists(self.path(kind, ref)):  # a symlink too: verify names it
            return ref
        kind_dir = self.kind_dir(kind)
        matches = (
            sorted(
                p.name
                for p in kind_dir.glob(f"{ref}*")
                if p.is_dir() and not p.name.startswith(".")
            )
            if kind_dir.is_dir()
            else []
        )
        if len(matches) == 1 and len(ref) >= 4:
            return matches[0]
        if len(matches) > 1:
            raise UserError(
                f"{kind} id '{ref}' is ambiguous in {kind_dir}: {', '.join(matches[:5])}"
            )
        raise UserError(f"no {kind[:-1] if kind.endswith('s') else kind} '{ref}' in {kind_dir}")

    # ----------------------------------------------------------------- datasets
    def dataset_id_for(self, config: Any) -> str:
        """Content-derived dataset id of a resolved stage config (``paths`` and
        ``hydra`` excluded): same config and seed -> same id."""
        from himpc_cli.store.datasets import dataset_id_for

        return dataset_id_for(config)

    def write_dataset(
        self, dataset_id: str, frame: pd.DataFrame, manifest_extra: Mapping[str, Any]
    ) -> Path:
        """Write ``frame`` as dataset ``dataset_id`` (MCAP + exact columnar copy +
        manifest); reuses an existing one. Returns the dataset dir."""
        from himpc_cli.store.datasets import write_dataset

        return write_dataset(self, dataset_id, frame, manifest_extra)

    def load_dataset(self, ref: str) -> tuple[pd.DataFrame, dict[str, Any]]:
        """The verified samples and manifest of dataset ``ref`` (id, prefix or ``latest``)."""
        from himpc_cli.store.datasets import load_dataset

        return load_dataset(self, ref)
