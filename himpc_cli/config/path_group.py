"""Reference paths by name: the options of the ``path`` config group.

A name is looked up as ``track`` looks up ``path=<name>``: in the packaged ``conf/path/``
and in the user's config folders (``--config-dir``, ``hydra.searchpath``), so a stage that
covers or checks several paths (``collect collection=cover``) takes every path ``track``
takes: the presets, the shapes (polygon, lemniscate, waypoints, ...) and the user's own.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from omegaconf import OmegaConf

from himpc_cli.control.config import PathConfig
from himpc_cli.errors import UserError

PAPER_PATHS = ("circle", "square", "circle10")
"""The paper's tracking paths (options of the ``path`` group)."""


def load_path_config(name: str, field: str, searchpath: Sequence[str] | None = None) -> PathConfig:
    """The checked ``PathConfig`` of path option ``name``.

    ``searchpath``: ``hydra.searchpath`` overrides, added to the running Hydra job's
    search path (``compose_in_job``; outside a job, to the packaged tree). ``field`` names
    the config key in error messages, e.g.
    ``collection.paths[2]``. Raises a one-line ``UserError`` for an unknown name or an
    invalid path (shape keys, waypoints file)."""
    from himpc_cli.config.validate import check_path
    from himpc_cli.hydra_bridge import compose_in_job

    if not isinstance(name, str) or not name.strip() or "=" in name or "/" in name:
        raise UserError(f"{field}: must be the name of a path config, got {name!r}")
    try:
        composed = compose_in_job("track", [*(searchpath or []), f"path={name}"])
    except UserError as exc:
        raise UserError(f"{field}: {exc}") from None
    try:
        check_path(composed.path)
    except UserError as exc:
        raise UserError(f"{field} ({name}): {exc}") from None
    path: PathConfig = OmegaConf.to_object(composed.path)
    return path


def load_path_configs(
    names: Sequence[str], field: str, searchpath: Sequence[str] | None = None
) -> dict[str, PathConfig]:
    """``load_path_config`` of every name, by name in order (``field[i]`` in messages)."""
    return {
        name: load_path_config(name, f"{field}[{i}]", searchpath) for i, name in enumerate(names)
    }


def path_identities(paths: dict[str, PathConfig]) -> dict[str, dict[str, Any]]:
    """What identifies each path's geometry and timing (``path_identity``: the keys its
    shape uses, a waypoints file by its sha256), by name: part of an artifact id, so
    a user path of the same name but another shape gets another id."""
    from dataclasses import asdict

    from himpc_cli.control.shapes import path_identity

    out = {}
    for name, cfg in paths.items():
        try:
            out[name] = path_identity(cfg, asdict(cfg))
        except (OSError, ValueError) as exc:
            raise UserError(f"path {name}: {exc}") from None
    return out
