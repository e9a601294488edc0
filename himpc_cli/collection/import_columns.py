"""The column mapping of ``import-data`` resolved against the file's header.

Each entry of a list field of ``columns`` (``motors``, ``motor_velocities``, ``torques``,
``tip``, ``approx_tip``) is a column name of the file or, if no column has that name, a
regular expression matched in full against every column name, expanding to the matching
columns in the file's order (as ``bnn.*.inputs`` do): ``columns.motors=[servo_.*]``.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from himpc_cli.config.import_data import ImportColumns
from himpc_cli.config.validate_import import check_mapped_once
from himpc_cli.errors import UserError
from himpc_cli.models.columns import match_columns

LIST_FIELDS = ("motors", "motor_velocities", "torques", "tip", "approx_tip")
"""Fields of ``columns`` holding lists of names or patterns."""


def expand(entries: list[str], header: list[str], field: str, path: Path) -> list[str]:
    """The file columns named or matched by ``entries``, each once, in entry order (a
    pattern's matches in the file's order); UserError naming an entry that matches none."""
    out: list[str] = []
    for entry in entries:
        if entry in header:
            found = [entry]
        elif re.escape(entry) == entry:  # a plain name, not a pattern
            raise UserError(
                f"columns.{field}: {path.name} has no column(s) {entry} "
                f"(it has: {', '.join(header)})"
            )
        else:
            try:
                found = match_columns(header, [entry])
            except re.error as exc:
                raise UserError(
                    f"columns.{field}: '{entry}' is neither a column of {path.name} nor a "
                    f"valid regular expression ({exc})"
                ) from None
            if not found:
                raise UserError(
                    f"columns.{field}: no column of {path.name} matches '{entry}' "
                    f"(it has: {', '.join(header)})"
                )
        out += [c for c in found if c not in out]
    return out


def resolve_mapping(columns: Any, header: list[str], path: Path) -> ImportColumns:
    """``columns`` (the ``columns`` config) with every list field expanded against the
    file's ``header``; UserError if a column ends up mapped twice."""
    plain = OmegaConf.to_container(columns) if isinstance(columns, DictConfig) else columns
    given = plain if isinstance(plain, dict) else dataclasses.asdict(plain)
    resolved = ImportColumns(**given)
    for field in LIST_FIELDS:
        entries = [str(e) for e in getattr(resolved, field)]
        setattr(resolved, field, expand(entries, header, field, path) if entries else [])
    check_mapped_once(resolved)
    return resolved
