"""A stored run's solver-status counts in the current form, whatever code wrote them.

``metrics.json`` counts each MPC's tracking steps under the ``SolveStatus`` values
(``tracking/metrics.py``). Runs stored before the enum counted classes by text prefix:
``line_search`` lumped an exhausted line search with a collapsed trust region and
``failed`` lumped every failure. ``solver_counts`` reads both: an older entry's
``line_search`` count goes to the one status its MPC's globalisation can end with (the
run's resolved ``controller.<mpc>.solver.globalisation``, else that MPC's default), and
its ``failed`` count is split by ``parse_status`` of each kept failure text.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from himpc_cli.control.config import primary_defaults, secondary_defaults
from himpc_cli.control.status import FAILED, SolveStatus, parse_status, status_text
from himpc_cli.tracking.metrics import STATUS_CLASSES

LEGACY_KEY = "line_search"
"""The class only an older ``metrics.json`` has (no ``SolveStatus`` value is named so)."""
DEFAULT_GLOBALISATION = {
    "primary": primary_defaults().solver.globalisation,
    "secondary": secondary_defaults().solver.globalisation,
}


def is_legacy(counts: dict[str, Any]) -> bool:
    """Whether a ``solver_status`` entry was written before the enum."""
    return LEGACY_KEY in counts


def globalisation(config: dict[str, Any], mpc: str) -> str:
    """``controller.<mpc>.solver.globalisation`` of a resolved run config (the MPC's
    default where the config does not say)."""
    section = ((config.get("controller") or {}).get(mpc) or {}).get("solver") or {}
    return str(section.get("globalisation") or DEFAULT_GLOBALISATION.get(mpc, "line_search"))


def upgrade_counts(counts: dict[str, Any], globalisation_: str) -> dict[str, Any]:
    """An older ``solver_status`` entry in the current form (see module docstring); an
    entry already in it is returned unchanged."""
    if not is_legacy(counts):
        return counts
    out: dict[str, Any] = {"steps": int(counts.get("steps", 0))}
    out.update(dict.fromkeys(STATUS_CLASSES, 0))
    for key in ("converged", "max_iter", "skipped", "other"):
        out[key] = int(counts.get(key, 0))
    searched = (
        SolveStatus.TRUST_REGION_COLLAPSED
        if globalisation_ == "trust_region"
        else SolveStatus.LINE_SEARCH_EXHAUSTED
    )
    out[searched.value] = int(counts.get(LEGACY_KEY, 0))
    messages: Counter[str] = Counter()
    unparsed = int(counts.get("failed", 0))
    for text, n in (counts.get("failure_messages") or {}).items():
        member, detail = parse_status(text)
        if member not in FAILED:  # a text the old prefix rule called a failure
            member, detail = SolveStatus.SOLVER_FAILED, str(text)
        out[member.value] += int(n)
        messages[status_text(member, detail)] += int(n)
        unparsed -= int(n)
    if unparsed > 0:  # failures counted without a kept text
        out[SolveStatus.SOLVER_FAILED.value] += unparsed
    out["failed"] = sum(out[s.value] for s in FAILED)
    out["failure_messages"] = dict(sorted(messages.items()))
    out["other_statuses"] = dict(counts.get("other_statuses") or {})
    out["max_iter_violation"] = counts.get("max_iter_violation")
    return out
