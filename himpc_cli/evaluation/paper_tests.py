"""Whether ``evaluate-model`` runs the paper-specific tests (held-out curve, self-motion).

They test the paper's robot: the held-out curve retrains without one collection circle,
the self-motion scans need the robot's true kinematics. ``paper_tests=auto`` runs them for
data collected by ``himpc collect`` (the simulated or emulated Micro-IGES) and turns them
off, with a one-line note, when the model's training dataset or the evaluated dataset was
imported (``himpc import-data``); ``on`` and ``off`` force the choice.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from himpc_cli.config.schema import EvaluateModelStageConfig
from himpc_cli.evaluation.config import HeldoutConfig

IMPORTED = "file"
"""``source`` of an imported dataset's manifest."""


def is_imported(manifest: dict[str, Any]) -> bool:
    """A dataset imported from a user's file (not collected by ``himpc collect``)."""
    return manifest.get("source") == IMPORTED


def paper_tests(
    opts: EvaluateModelStageConfig, manifests: list[dict[str, Any]]
) -> tuple[EvaluateModelStageConfig, dict[str, Any]]:
    """``opts`` with the held-out-curve and self-motion tests off unless they are to run
    (``manifests``: the model's training dataset and the evaluated dataset), and the
    decision: ``mode``, ``run`` and a ``note`` (None when nothing was turned off)."""
    imported = any(is_imported(m) for m in manifests)
    run = opts.paper_tests == "on" or (opts.paper_tests == "auto" and not imported)
    asked = opts.heldout.trajectory is not None or opts.selfmotion.enabled
    decision: dict[str, Any] = {"mode": opts.paper_tests, "run": run, "note": None}
    if run:
        return opts, decision
    if asked:
        why = "on imported data" if opts.paper_tests == "auto" else "(paper_tests=off)"
        decision["note"] = (
            f"note: the paper's held-out-curve and self-motion tests are off {why}; "
            "paper_tests=on runs them"
        )
    off = dataclasses.replace(
        opts,
        heldout=HeldoutConfig(trajectory=None),
        selfmotion=dataclasses.replace(opts.selfmotion, enabled=False),
    )
    return off, decision
