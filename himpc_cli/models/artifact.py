"""Model artifacts: trained BNN groups, the columns they learnt, and their lineage.

Layout under ``<paths.root>/models/<id>/``: one ``<group>.npz`` per trained group (every
posterior mean and std, the normalisation, β⁻¹ and the training curves as float64 arrays,
loaded with ``allow_pickle=False``) and ``manifest.json`` (architecture and training config
per group, the columns, the robot and dataset lineage, training times). Written atomically
and immutable, like every artifact of the store.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from himpc_cli.bnn import TrainedBNN
from himpc_cli.errors import UserError
from himpc_cli.models.columns import GroupColumns
from himpc_cli.store import ArtifactStore
from himpc_cli.store.lineage import check_use

KIND = "models"
GROUPS = ("kinematic", "dynamic")


@dataclass
class LearnedGroup:
    """A trained group and the dataset columns it maps (x = inputs, y = targets − baseline)."""

    bnn: TrainedBNN
    columns: GroupColumns


@dataclass
class LearnedModel:
    """The kinematic error model and (if the data had torques) the dynamic model."""

    model_id: str
    groups: dict[str, LearnedGroup]
    manifest: dict[str, Any] = field(default_factory=dict)

    @property
    def dataset_id(self) -> str:
        return str(self.manifest["lineage"]["dataset"])

    @property
    def robot_name(self) -> str:
        return str(self.manifest.get("robot", {}).get("name", "unknown"))


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def write_model(
    store: ArtifactStore,
    model_id: str,
    groups: dict[str, LearnedGroup],
    manifest_extra: dict[str, Any],
) -> None:
    """Write the groups and the manifest as model ``model_id`` (reused if it exists)."""
    files: dict[str, bytes] = {}
    group_meta: dict[str, Any] = {}
    for name, group in groups.items():
        arrays, meta = group.bnn.to_state()
        files[f"{name}.npz"] = _npz_bytes(arrays)
        group_meta[name] = {"bnn": meta, "columns": group.columns.to_dict()}
    manifest = dict(manifest_extra)
    manifest["groups"] = group_meta
    store.write_artifact(KIND, model_id, files, manifest)


def load_model(store: ArtifactStore, ref: str) -> LearnedModel:
    """The verified model ``ref`` (id, unique prefix or ``latest``); UserError naming the
    file for a missing, corrupt or inconsistent artifact, and naming the link when its
    dataset is missing or disagrees with it (robot, columns: ``store.lineage``)."""
    model_id = store.resolve(KIND, ref)
    manifest = store.verify(KIND, model_id)
    check_use(store, KIND, manifest)
    folder = store.path(KIND, model_id)
    groups: dict[str, LearnedGroup] = {}
    for name, meta in manifest.get("groups", {}).items():
        path = folder / f"{name}.npz"
        weights = store.read_file(KIND, model_id, f"{name}.npz", manifest)
        try:
            with np.load(io.BytesIO(weights), allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
            bnn = TrainedBNN.from_state(arrays, meta["bnn"])
            columns = GroupColumns(**meta["columns"])
        except Exception as exc:  # noqa: BLE001 - any unreadable stored file is bad input
            raise UserError(f"{path}: unreadable model weights: {exc}") from None
        groups[name] = LearnedGroup(bnn, columns)
    if "kinematic" not in groups:
        raise UserError(f"{folder / 'manifest.json'}: model has no kinematic group")
    return LearnedModel(model_id, groups, manifest)
