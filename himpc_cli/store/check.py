"""Find and repair damaged artifacts (``himpc store verify`` / ``himpc store repair``).

``scan`` checks every artifact of every kind in a store: its manifest (present, JSON,
with a ``files`` table and its own id), every file against the manifest's sha256, and
its lineage links (``lineage: {dataset, model, models, runs, evaluations}`` must name
artifacts that exist and are intact, and agree with them: ``store/lineage.py``). An
artifact folder that is a symlink, a manifest naming a file outside its folder and an
entry that is a symlink, folder or special file are damage (``ArtifactStore.verify``),
as is a lineage link that disagrees with its parent (a forged or edited manifest). It
also lists the leftover ``.tmp-*`` folders of interrupted writes. ``repair`` then

* moves every damaged artifact aside to ``<root>/.damaged/<kind>/<id>-<UTC time>/`` (one
  rename on the same file system, of the symlink itself for a symlinked folder; never
  deleted, listings ignore dot folders), so the stage that made it can re-create it with
  the same command;
* removes leftover temp folders whose writer is gone (a live writer's folder is kept and
  reported): they are incomplete by construction, never data;
* leaves artifacts whose only problem is a broken lineage link (a parent that is missing
  or damaged) where they are (their own files are intact; the link is reported).

``move_aside_id`` moves one named artifact aside the same way (``himpc store
move-aside <id>``), e.g. a run stopped by a fault that should run again.
"""

from __future__ import annotations

import datetime as dt
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from himpc_cli.errors import UserError
from himpc_cli.store.artifacts import TMP_PREFIX, ArtifactStore
from himpc_cli.store.faults import is_storage_error, storage_error
from himpc_cli.store.lineage import links, mismatches

KNOWN_KINDS = ("datasets", "models", "evaluations", "runs", "comparisons")
"""Artifact kinds the stages write (any other root folder holding a manifest counts too)."""
NOT_KINDS = frozenset({"hydra", "sweeps", "results"})
"""Root folders that hold no artifacts (Hydra's records, study results)."""
DAMAGED_DIR = ".damaged"
"""Folder under the root that repair moves damaged artifacts to."""


@dataclass(frozen=True)
class Finding:
    """One problem in a store."""

    kind: str
    """Artifact kind (``datasets``, ...)."""
    name: str
    """The artifact id or the temp folder's name."""
    path: Path
    """The folder."""
    problem: str
    """``damaged``, ``lineage`` (a broken link only) or ``temp`` (a leftover temp folder)."""
    reason: str
    """What is wrong, in words."""
    writer_alive: bool = False
    """``temp`` only: whether its writer process still runs (then it is kept)."""


def artifact_kinds(store: ArtifactStore) -> list[str]:
    """The kind folders of ``store``: the known kinds that exist plus any other root
    folder holding an artifact dir or a temp dir."""
    store.check_root()
    if not store.root.is_dir():
        return []
    kinds = [k for k in KNOWN_KINDS if store.kind_dir(k).is_dir()]
    for folder in sorted(store.root.iterdir()):
        if (
            folder.is_dir()
            and folder.name not in kinds
            and folder.name not in NOT_KINDS
            and not folder.name.startswith(".")
            and any(
                c.name.startswith(TMP_PREFIX)
                or (not c.name.startswith(".") and store.exists(folder.name, c.name))
                for c in folder.iterdir()
                if c.is_dir() and not c.is_symlink()
            )
        ):
            kinds.append(folder.name)
    return kinds


def _short(message: str) -> str:
    """A damage message without the repair hint (the table says what to do)."""
    return message.split("; damaged artifact:")[0]


def scan(store: ArtifactStore) -> tuple[list[Finding], int]:
    """Every problem in ``store`` and the number of artifacts checked."""
    from himpc_cli.store.artifacts import _host, _pid_alive

    findings: list[Finding] = []
    manifests: dict[tuple[str, str], dict[str, object]] = {}
    damaged: set[tuple[str, str]] = set()
    checked = 0
    for kind in artifact_kinds(store):
        for folder in sorted(store.kind_dir(kind).iterdir()):
            if folder.is_symlink() and not folder.name.startswith("."):
                checked += 1  # never followed: the link itself is the damage
                damaged.add((kind, folder.name))
                findings.append(
                    Finding(
                        kind,
                        folder.name,
                        folder,
                        "damaged",
                        f"{folder}: the artifact folder is a symlink (an "
                        "artifact is a real folder of the store)",
                    )
                )
                continue
            if not folder.is_dir() or folder.is_symlink():
                continue
            if folder.name.startswith(TMP_PREFIX):
                parts = folder.name.rsplit("-", 3)
                alive = (
                    len(parts) == 4
                    and parts[1] == _host()
                    and parts[2].isdigit()
                    and _pid_alive(int(parts[2]))
                )
                findings.append(
                    Finding(
                        kind,
                        folder.name,
                        folder,
                        "temp",
                        "leftover temp folder of an interrupted write"
                        + (" (its writer is still running)" if alive else ""),
                        alive,
                    )
                )
                continue
            if folder.name.startswith("."):
                continue
            checked += 1
            try:
                manifests[(kind, folder.name)] = store.verify(kind, folder.name)
            except UserError as exc:
                damaged.add((kind, folder.name))
                findings.append(Finding(kind, folder.name, folder, "damaged", _short(str(exc))))

    def parent(link_kind: str, ref: str) -> dict[str, object] | None:
        return manifests.get((link_kind, ref))

    for (kind, name), manifest in manifests.items():
        forged = mismatches(kind, manifest, parent)
        if forged:
            findings.append(
                Finding(
                    kind,
                    name,
                    store.path(kind, name),
                    "damaged",
                    "forged or inconsistent lineage: " + "; ".join(forged),
                )
            )
            continue
        broken = []
        for link_kind, ref in links(manifest):
            if (link_kind, ref) in damaged:
                broken.append(f"{link_kind[:-1]} {ref} is damaged")
            elif not store.exists(link_kind, ref):
                broken.append(f"{link_kind[:-1]} {ref} is missing")
        if broken:
            findings.append(
                Finding(
                    kind, name, store.path(kind, name), "lineage", "lineage: " + "; ".join(broken)
                )
            )
    return findings, checked


def move_aside(store: ArtifactStore, finding: Finding) -> Path:
    """Rename a damaged artifact to ``<root>/.damaged/<kind>/<id>-<UTC time>``."""
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S%fZ")
    target = store.root / DAMAGED_DIR / finding.kind / f"{finding.name}-{stamp}"
    target.parent.mkdir(parents=True, exist_ok=True)
    os.rename(finding.path, target)
    return target


def move_aside_id(store: ArtifactStore, artifact_id: str) -> tuple[str, Path]:
    """Move the artifact named ``artifact_id`` (any kind, exact id) aside, e.g. an
    incomplete run so that the same ``track`` command runs it again; returns (kind, new
    place)."""
    kinds = [k for k in artifact_kinds(store) if os.path.lexists(store.path(k, artifact_id))]
    if not kinds:
        raise UserError(f"no artifact '{artifact_id}' in {store.root} (give the exact id)")
    kind = kinds[0]
    finding = Finding(kind, artifact_id, store.path(kind, artifact_id), "aside", "asked")
    try:
        return kind, move_aside(store, finding)
    except OSError as exc:
        if is_storage_error(exc):
            raise storage_error(exc, f"store move-aside of {finding.path}") from None
        raise


def repair(store: ArtifactStore, findings: list[Finding]) -> list[tuple[Finding, str]]:
    """Act on ``findings`` (module docstring); returns (finding, what was done)."""
    done = []
    for finding in findings:
        try:
            if finding.problem == "damaged":
                target = move_aside(store, finding)
                done.append((finding, f"moved aside to {target}"))
            elif finding.problem == "temp" and not finding.writer_alive:
                shutil.rmtree(finding.path)
                done.append((finding, "removed (incomplete write)"))
            elif finding.problem == "temp":
                done.append((finding, "kept (its writer is still running)"))
            else:
                done.append(
                    (
                        finding,
                        "kept (its own files are intact; re-create the "
                        "parent with its stage command, or `himpc store "
                        f"move-aside {finding.name}`)",
                    )
                )
        except OSError as exc:
            if is_storage_error(exc):
                raise storage_error(exc, f"store repair of {finding.path}") from None
            raise
    return done
