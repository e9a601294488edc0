"""Lineage checks: the parents an artifact's manifest names exist and agree with it.

Every manifest records its parents under ``lineage`` (``dataset``, ``model``, ``runs``,
...). A link is only a name, so an edited manifest could name another robot's data: a
model trained on a 5-motor robot claiming a 4-motor dataset would then be tracked and its
runs would record the forged lineage. ``mismatches`` compares an artifact with the
parents it names, from manifests alone (no file is hashed, nothing is recomputed):

* any link: both robots, where both record one, have the same name and motor count;
* a model and its dataset: the model's recorded identity (``config``: the training
  config and the dataset id its id was hashed from) names that dataset; the robot
  descriptions are equal; the dataset's robot and noise config equal what the model
  recorded (``dataset_config``, which ``track`` builds the robot from); the dataset has
  every column a group was trained on;
* a run and its model: the run's robot is the model's and its dataset the model's dataset;
* an evaluation and its model: the evaluation's robot is the model's.

``check_use`` runs the same checks when an artifact is used (``load_model``): a missing
parent or a mismatch is a one-line ``UserError``. ``himpc store verify`` reports a
mismatch as damage of the artifact that names the link (``store/check.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from himpc_cli.errors import UserError
from himpc_cli.store.artifacts import ArtifactStore

LINEAGE_KINDS = {
    "dataset": "datasets",
    "model": "models",
    "models": "models",
    "runs": "runs",
    "evaluations": "evaluations",
    "evaluation": "evaluations",
}
"""Lineage keys that name artifacts, and their kinds."""

Reader = Callable[[str, str], Mapping[str, Any] | None]
"""``read(kind, id)``: the parent's manifest, or None if it is missing or unreadable."""


def links(manifest: Mapping[str, Any]) -> list[tuple[str, str]]:
    """(kind, id) of every artifact ``manifest['lineage']`` names."""
    lineage = manifest.get("lineage")
    if not isinstance(lineage, dict):
        return []
    found = []
    for key, value in lineage.items():
        kind = LINEAGE_KINDS.get(str(key))
        if kind is None:
            continue
        for ref in value if isinstance(value, list) else [value]:
            if isinstance(ref, str) and ref:
                found.append((kind, ref))
    return found


def _singular(kind: str) -> str:
    return kind[:-1] if kind.endswith("s") else kind


def _robot(manifest: Mapping[str, Any]) -> dict[str, Any] | None:
    robot = manifest.get("robot")
    return robot if isinstance(robot, dict) and robot else None


def _motors(robot: Mapping[str, Any]) -> int | None:
    if isinstance(robot.get("n_motors"), int):
        return int(robot["n_motors"])
    names = robot.get("motor_names")
    return len(names) if isinstance(names, list) else None


def _describe(robot: Mapping[str, Any]) -> str:
    motors = _motors(robot)
    return f"'{robot.get('name', '?')}'" + ("" if motors is None else f" ({motors} motors)")


def _robot_mismatch(
    child: Mapping[str, Any], parent: Mapping[str, Any], what: str, exact: bool
) -> str | None:
    mine, theirs = _robot(child), _robot(parent)
    if mine is None or theirs is None:
        return None
    motors = (_motors(mine), _motors(theirs))
    same = (
        mine == theirs
        if exact
        else (mine.get("name") == theirs.get("name") and (None in motors or motors[0] == motors[1]))
    )
    if same:
        return None
    if _describe(mine) == _describe(theirs):
        return f"{what} records another description of robot {_describe(theirs)}"
    return f"{what} is of robot {_describe(theirs)}, not {_describe(mine)}"


def _group_columns(model: Mapping[str, Any]) -> dict[str, list[str]]:
    out = {}
    groups = model.get("groups")
    for name, meta in groups.items() if isinstance(groups, dict) else []:
        columns = meta.get("columns") if isinstance(meta, dict) else None
        if isinstance(columns, dict):
            out[str(name)] = [
                str(c) for key in ("inputs", "targets", "baseline") for c in columns.get(key) or []
            ]
    return out


def _model_dataset(model: Mapping[str, Any], dataset: Mapping[str, Any], ref: str) -> list[str]:
    problems = []
    identity = model.get("config")
    if isinstance(identity, dict) and identity.get("dataset") not in (None, ref):
        problems.append(
            f"its lineage names dataset {ref} but it was trained on {identity['dataset']}"
        )
    recorded = model.get("dataset_config")
    config = dataset.get("config") if isinstance(dataset.get("config"), dict) else {}
    if isinstance(recorded, dict):
        differ = [k for k in ("robot", "noise") if recorded.get(k) != config.get(k)]
        if differ:
            problems.append(
                f"dataset {ref} has another {' and '.join(differ)} config than the model records"
            )
    columns = dataset.get("columns")
    if isinstance(columns, list):
        for group, wanted in _group_columns(model).items():
            missing = [c for c in wanted if c not in columns]
            if missing:
                problems.append(
                    f"dataset {ref} has no column(s) {', '.join(missing[:6])}"
                    f"{' …' if len(missing) > 6 else ''} that its {group} group "
                    "was trained on"
                )
    return problems


def mismatches(kind: str, manifest: Mapping[str, Any], read: Reader) -> list[str]:
    """Where the parents named in ``manifest`` (an artifact of ``kind``) disagree with it
    (module docstring); parents that ``read`` cannot give are not checked here."""
    problems: list[str] = []
    lineage = manifest.get("lineage") if isinstance(manifest.get("lineage"), dict) else {}
    for link_kind, ref in links(manifest):
        parent = read(link_kind, ref)
        if parent is None:
            continue
        what = f"{_singular(link_kind)} {ref}"
        exact = (kind, link_kind) in {
            ("models", "datasets"),
            ("runs", "models"),
            ("evaluations", "models"),
        }
        robot = _robot_mismatch(manifest, parent, what, exact)
        if robot is not None:
            problems.append(robot)
        if kind == "models" and link_kind == "datasets":
            problems += _model_dataset(manifest, parent, ref)
        if kind == "runs" and link_kind == "models":
            parent_lineage = parent.get("lineage")
            theirs = (
                (parent_lineage or {}).get("dataset") if isinstance(parent_lineage, dict) else None
            )
            if theirs is not None and lineage.get("dataset") not in (None, theirs):
                problems.append(
                    f"it names dataset {lineage.get('dataset')} but {what} was trained on {theirs}"
                )
    return problems


def check_use(store: ArtifactStore, kind: str, manifest: Mapping[str, Any]) -> None:
    """UserError (one line) if a parent ``manifest`` names is missing, unreadable or
    disagrees with it: called before an artifact is used. Reads manifests only."""
    artifact = f"{_singular(kind)} {manifest.get('id')}"
    read: dict[tuple[str, str], Mapping[str, Any]] = {}
    for link_kind, ref in links(manifest):
        if not store.exists(link_kind, ref):
            raise UserError(
                f"{artifact}: its {_singular(link_kind)} {ref} is not in "
                f"{store.kind_dir(link_kind)} (broken lineage: re-create it with "
                "the command that made it)"
            )
        try:
            read[(link_kind, ref)] = store.read_manifest(link_kind, ref)
        except UserError as exc:
            raise UserError(
                f"{artifact}: its {_singular(link_kind)} {ref} is damaged: {exc}"
            ) from None
    problems = mismatches(kind, manifest, lambda k, r: read.get((k, r)))
    if problems:
        raise UserError(
            f"{artifact}: forged or inconsistent lineage: {'; '.join(problems)}"
            f"; damaged artifact: {store.repair_hint()}"
        )
