"""User config folders: ``--config-dir DIR`` and ``hydra.searchpath=[...]``.

A user folder laid out like ``conf/`` (``path/my_path.yaml``, ``robot/my_robot.yaml``,
``experiment/my_study.yaml`` ...) adds options to the packaged groups without editing the
package. Both spellings end up as one ``hydra.searchpath`` override (Hydra appends its
entries after the packaged tree, so a packaged option keeps its name: give yours a new
one). The override is part of the job's Hydra config, so multirun jobs (any launcher) and
the stages ``reproduce`` composes see the same folders.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from himpc_cli.errors import UserError

SEARCHPATH_KEY = "hydra.searchpath"


def _entry_dir(entry: str) -> Path | None:
    """The local folder a search-path entry names (None for ``pkg://``/other schemes)."""
    if entry.startswith("file://"):
        return Path(entry[len("file://") :])
    if "://" in entry:
        return None
    return Path(entry)


def _check_dir(entry: str, culprit: str) -> None:
    folder = _entry_dir(entry)
    if folder is not None and not folder.is_dir():
        raise UserError(f"{culprit}: no such directory '{folder}'")


def _searchpath_value(text: str) -> list[str]:
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        (override,) = OverridesParser.create().parse_overrides([text])
        value = override.value()
    except Exception as exc:  # grammar errors
        raise UserError(f"bad override '{text}': {str(exc).strip().splitlines()[0]}") from None
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise UserError(
            f"{SEARCHPATH_KEY}: must be a list of folders, e.g. "
            f"{SEARCHPATH_KEY}=[file:///home/me/himpc_conf]"
        )
    return value


def with_config_dirs(config_dirs: Sequence[Path] | None, overrides: Sequence[str]) -> list[str]:
    """``overrides`` with ``config_dirs`` merged into one ``hydra.searchpath`` override
    (after any entries the user gave there); every local folder must exist.

    Raises ``UserError`` naming the missing folder or the malformed override."""
    entries: list[str] = []
    rest: list[str] = []
    for text in overrides:
        if text.split("=", 1)[0].strip() == SEARCHPATH_KEY:
            entries.extend(_searchpath_value(text))
        else:
            rest.append(text)
    for entry in entries:
        _check_dir(entry, SEARCHPATH_KEY)
    for folder in config_dirs or []:
        folder = Path(folder).expanduser()
        _check_dir(str(folder), "--config-dir")
        entries.append(f"file://{folder.resolve()}")
    if not entries:
        return list(rest)
    quoted = ",".join(f"'{e}'" for e in entries)
    return [f"{SEARCHPATH_KEY}=[{quoted}]", *rest]


def job_searchpath_overrides() -> list[str]:
    """The running Hydra job's ``hydra.searchpath`` (user config folders, ``--config-dir``)
    as one override, so configs composed inside a stage find the user's yamls too; empty
    outside a Hydra job or without user folders."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized() or not HydraConfig.get().searchpath:
        return []
    entries = ",".join(f"'{entry}'" for entry in HydraConfig.get().searchpath)
    return [f"{SEARCHPATH_KEY}=[{entries}]"]
