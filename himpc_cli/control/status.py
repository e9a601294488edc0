"""The outcome of one MPC solve: a ``SolveStatus`` class plus a free detail text.

The solvers (``sqp.py``), the controllers (``primary.py``, ``secondary.py``,
``himpc.py``) and the accounting (``tracking/metrics.py``, ``comparison/``) compare
members of ``SolveStatus``; the detail text (a QP solver's return code, an exception's
message) is only shown and counted, never matched. A step record stores the member's
value as ``<mpc>_status`` and the detail as ``<mpc>_detail``.

Records and metrics written before the enum existed hold one combined text
(``line_search_failed: trust region collapsed``, ``failed: QP daqp -1``...):
``parse_status`` maps such a text onto (member, detail).
"""

from __future__ import annotations

import re
from enum import StrEnum


class SolveStatus(StrEnum):
    """Class of a solve's outcome (the value is what records and metrics store)."""

    CONVERGED = "converged"
    """KKT and constraint tolerances met."""
    MAX_ITER = "max_iter"
    """Iteration limit reached first (the primary's fixed budget ends here by design)."""
    LINE_SEARCH_EXHAUSTED = "line_search_exhausted"
    """Backtracking found no point that decreases the merit; the last iterate is kept."""
    TRUST_REGION_COLLAPSED = "trust_region_collapsed"
    """The trust radius fell below ``trust_radius_min``; the last iterate is kept."""
    QP_FAILED = "qp_failed"
    """No QP step (not even the elastic one); detail: the QP solver's status."""
    NON_FINITE = "non_finite"
    """The model's output (cost, constraints or gradient) was not finite."""
    SOLVER_FAILED = "solver_failed"
    """An ``nlpsol`` solver did not succeed; detail: its return status."""
    RAISED = "raised"
    """The solve raised a solver or model error; detail: ``<Type>: <message>``."""
    SKIPPED = "skipped"
    """Not solved (the secondary after a failed primary); detail: why."""

    @property
    def failed(self) -> bool:
        """Whether the solve produced no iterate to use or warm start from."""
        return self in FAILED

    @property
    def stopped(self) -> bool:
        """Whether the solve ended unconverged but kept a (possibly feasible) iterate."""
        return self in STOPPED


FAILED = frozenset(
    {
        SolveStatus.QP_FAILED,
        SolveStatus.NON_FINITE,
        SolveStatus.SOLVER_FAILED,
        SolveStatus.RAISED,
    }
)
"""Statuses without a usable iterate (``failed`` in the metrics sums them)."""
STOPPED = frozenset(
    {SolveStatus.MAX_ITER, SolveStatus.LINE_SEARCH_EXHAUSTED, SolveStatus.TRUST_REGION_COLLAPSED}
)
"""Unconverged statuses that keep the last iterate (applicable if feasible)."""

_EXCEPTION = re.compile(r"^[A-Z]\w*(Error|Exception|Warning):")
"""``<Type>: <message>`` of a raised solver error (``himpc.safe_solve``'s old text)."""


def parse_status(text: str) -> tuple[SolveStatus | None, str]:
    """(member, detail) of a stored status ``text``: a member's value, or an older
    combined text (``line_search_failed[: trust region collapsed]``, ``failed: QP ...``,
    ``failed: non-finite model output``, ``failed: <Type>: <message>``, ``failed:
    <nlpsol status>``, ``skipped: ...``); (None, text) for anything else."""
    text = str(text).strip()
    head, _, rest = text.partition(":")
    rest = rest.strip()
    try:
        return SolveStatus(head.strip()), rest
    except ValueError:
        pass
    if head == "line_search_failed":
        if rest.startswith("trust region collapsed"):
            return SolveStatus.TRUST_REGION_COLLAPSED, rest.removeprefix(
                "trust region collapsed"
            ).strip(" ;:")
        return SolveStatus.LINE_SEARCH_EXHAUSTED, rest
    if head == "failed":
        if rest.startswith("QP "):
            return SolveStatus.QP_FAILED, rest.removeprefix("QP ")
        if rest == "non-finite model output":
            return SolveStatus.NON_FINITE, ""
        if _EXCEPTION.match(rest):
            return SolveStatus.RAISED, rest
        return SolveStatus.SOLVER_FAILED, rest
    return None, text


def status_text(status: SolveStatus | str, detail: str = "") -> str:
    """``status`` with its detail, for display: ``qp_failed: daqp -1``."""
    return f"{status}: {detail}" if detail else str(status)
