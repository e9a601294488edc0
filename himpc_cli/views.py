"""What the store commands print: ``himpc show`` for every artifact kind and the listing
tables (``datasets``, ``models``, ``evaluations``, ``runs``, ``comparisons``).

Every view reads manifests (and, for evaluations and runs, their small metrics file) and
is robust to missing keys, so artifacts of older versions still show. A listing printed
to a terminal fits its width (long cells wrap); piped or captured it is printed at the
table's natural width, so no cell is cut; ``--json`` gives the rows as JSON.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from himpc_cli.errors import UserError
from himpc_cli.store import ArtifactStore

KINDS: dict[str, str] = {
    "dataset": "datasets",
    "model": "models",
    "evaluation": "evaluations",
    "run": "runs",
    "comparison": "comparisons",
}
"""Artifact kind name (as ``--kind`` takes it) -> store folder."""
PREFIXES: dict[str, str] = {
    "ds-": "datasets",
    "md-": "models",
    "ev-": "evaluations",
    "run-": "runs",
    "cmp-": "comparisons",
}
"""Id prefix -> store folder."""


# --------------------------------------------------------------------------- resolving
def kind_folder(kind: str) -> str:
    """The store folder of ``--kind`` (singular or plural); ``UserError`` if unknown."""
    folder = KINDS.get(kind, kind if kind in KINDS.values() else None)
    if folder is None:
        raise UserError(f"--kind: unknown artifact kind '{kind}' (known: {', '.join(KINDS)})")
    return folder


def resolve_any(store: ArtifactStore, ref: str, kind: str | None = None) -> tuple[str, str]:
    """(store folder, id) meant by ``ref``: with ``kind`` resolved in that kind; else
    ``latest`` is the newest artifact of any kind, an id or prefix with a kind prefix
    (``ds-``, ``md-``, ``ev-``, ``run-``, ``cmp-``) is looked up in its kind, and any
    other prefix must match in exactly one kind."""
    ref = ref.strip()
    if kind is not None:
        folder = kind_folder(kind)
        return folder, store.resolve(folder, ref)
    if ref == "latest":
        newest = [
            (str(m.get("created", "")), folder, str(m["id"]))
            for folder in KINDS.values()
            for m in store.list(folder)
            if "error" not in m
        ]
        if not newest:
            raise UserError(f"no artifacts in {store.root} ('latest' resolves to nothing)")
        _, folder, artifact = max(newest)
        return folder, artifact
    for prefix, folder in PREFIXES.items():
        if ref.startswith(prefix):
            return folder, store.resolve(folder, ref)
    found = []
    for folder in KINDS.values():
        try:
            found.append((folder, store.resolve(folder, ref)))
        except UserError:
            continue
    if len(found) == 1:
        return found[0]
    if found:
        raise UserError(f"'{ref}' is ambiguous: {', '.join(i for _, i in found)} (pass --kind)")
    raise UserError(
        f"no artifact '{ref}' in {store.root} (ids start with {', '.join(PREFIXES)}; or 'latest')"
    )


# --------------------------------------------------------------------------- show
def _mm(values: Any) -> str:
    if not isinstance(values, dict):
        return "-"
    return ", ".join(f"{k} {float(v):.3g}" for k, v in values.items() if isinstance(v, int | float))


def _number(value: Any) -> str:
    return "-" if not isinstance(value, int | float) else f"{float(value):.4g}"


def _read_json(folder: Path, name: str) -> dict[str, Any]:
    """A small JSON file of the artifact ``folder``, read through the store's checks
    (``read_artifact_file``); {} if it is not there or unreadable."""
    from himpc_cli.store.artifacts import read_artifact_file

    try:
        return json.loads(read_artifact_file(folder, name))
    except (UserError, ValueError):
        return {}


def _column_groups(columns: list[str]) -> str:
    from himpc_cli.store.mcap_io import layout_for

    layout = layout_for(columns)
    parts = [f"{b}_{{0..{len(c) - 1}}}" for b, c in layout.vectors.items()]
    parts += [f"{b}_{{x,y,z}}" for b in layout.points]
    return ", ".join(layout.scalars + parts)


def _robot(manifest: dict[str, Any]) -> str:
    robot = manifest.get("robot") or {}
    return (
        f"{robot.get('name', '?')} ({robot.get('n_motors', len(robot.get('motor_names', [])))}"
        f" motors: {', '.join(robot.get('motor_names', []))})"
    )


def _dataset_lines(manifest: dict[str, Any], folder: Path) -> list[tuple[str, Any]]:
    noise = manifest.get("noise") or {}
    config = manifest.get("config") or {}
    lines = [
        ("source", manifest.get("source")),
        ("robot", _robot(manifest)),
        (
            "noise",
            ", ".join(f"{k}={v:g}" for k, v in noise.items() if isinstance(v, int | float)) or "-",
        ),
        ("seed", manifest.get("seed", config.get("seed"))),
        ("samples", manifest.get("n_samples")),
        ("split", ", ".join(f"{k} {v}" for k, v in (manifest.get("split") or {}).items())),
        ("columns", _column_groups(manifest.get("columns") or [])),
    ]
    if "approx_model_error" in manifest:
        err = manifest["approx_model_error"]
        lines.append(
            (
                "model error",
                f"mean {err.get('mean_mm', float('nan')):.3f} mm, "
                f"max {err.get('max_mm', float('nan')):.3f} mm",
            )
        )
    return lines


def _group_shape(group: dict[str, Any]) -> str:
    spec = (group.get("bnn") or {}).get("spec") or {}
    hidden = "-".join(map(str, spec.get("hidden", [])))
    return f"{spec.get('n_networks', '?')}x{spec.get('n_inputs', '?')}→{hidden}→1"


def _model_lines(manifest: dict[str, Any], folder: Path) -> list[tuple[str, Any]]:
    seconds = manifest.get("training_seconds") or {}
    groups = manifest.get("groups") or {}
    return [
        ("robot", _robot(manifest)),
        ("groups", "; ".join(f"{name} {_group_shape(g)}" for name, g in groups.items()) or "-"),
        ("posterior", manifest.get("default_posterior", "-")),
        ("seed", manifest.get("seed")),
        ("training", ", ".join(f"{k} {float(v):.1f} s" for k, v in seconds.items()) or "-"),
    ]


def _evaluation_lines(manifest: dict[str, Any], folder: Path) -> list[tuple[str, Any]]:
    metrics = _read_json(folder, "metrics.json")
    lines: list[tuple[str, Any]] = [("robot", _robot(manifest))]
    for group in ("kinematic", "dynamic"):
        g = metrics.get(group)
        if not isinstance(g, dict):
            continue
        labels = g.get("labels") or []
        unit = g.get("unit", "")
        for split in ("rmse_train", "rmse_test"):
            values = g.get(split)
            if isinstance(values, list) and len(values) == len(labels):
                lines.append(
                    (
                        f"{group} {split.split('_')[1]}",
                        "RMSE "
                        + ", ".join(
                            f"{lab} {float(v):.3g}" for lab, v in zip(labels, values, strict=True)
                        )
                        + (f" {unit}" if unit else ""),
                    )
                )
    tables = sorted(n.removesuffix(".md") for n in manifest.get("files", {}) if n.endswith(".md"))
    lines.append(("tables", ", ".join(tables) or "-"))
    return lines


def _run_lines(manifest: dict[str, Any], folder: Path) -> list[tuple[str, Any]]:
    from himpc_cli.control.shapes import describe_path

    metrics = _read_json(folder, "metrics.json")
    path = manifest.get("path") or {}
    return [
        ("robot", _robot(manifest)),
        (
            "controller",
            f"{manifest.get('controller', '?')} (feedback "
            f"{manifest.get('feedback', 'none')}, posterior "
            f"{manifest.get('posterior', '?')})",
        ),
        (
            "path",
            f"{describe_path(path)}, T = {float(path.get('duration', 0.0)):g} s, from "
            f"{path.get('start', '?')}",
        ),
        (
            "outcome",
            f"{'completed' if manifest.get('completed') else 'incomplete'}: "
            f"{manifest.get('stop_reason', '')}",
        ),
        ("mean |e| (mm)", _mm(metrics.get("err_mean_mm"))),
        ("max |e| (mm)", _mm(metrics.get("err_max_mm"))),
        ("mean ‖e‖ (mm)", _number((manifest.get("primary_metric") or {}).get("err_norm_mean_mm"))),
        ("steps", metrics.get("n_steps")),
    ]


def _comparison_lines(manifest: dict[str, Any], folder: Path) -> list[tuple[str, Any]]:
    summary = _read_json(folder, "comparison.json")
    return [
        ("robot", _robot(manifest)),
        ("runs", ", ".join((manifest.get("lineage") or {}).get("runs", [])) or "-"),
        ("tables", ", ".join(summary.get("tables", [])) or "-"),
        ("figures", ", ".join(summary.get("figures", [])) or "-"),
        ("report", folder / "report.md"),
    ]


_LINES: dict[str, Callable[[dict[str, Any], Path], list[tuple[str, Any]]]] = {
    "datasets": _dataset_lines,
    "models": _model_lines,
    "evaluations": _evaluation_lines,
    "runs": _run_lines,
    "comparisons": _comparison_lines,
}


def show_lines(
    store: ArtifactStore, folder: str, manifest: dict[str, Any]
) -> list[tuple[str, Any]]:
    """(label, value) lines of ``himpc show`` for a verified manifest of kind ``folder``."""
    path = store.path(folder, str(manifest["id"]))
    head: list[tuple[str, Any]] = [
        ("id", manifest.get("id")),
        ("kind", folder.removesuffix("s")),
        ("created", manifest.get("created")),
        ("folder", path),
    ]
    lineage = [("lineage", json.dumps(manifest.get("lineage", {})))]
    return head + _LINES[folder](manifest, path) + lineage


# --------------------------------------------------------------------------- listings
def _created(manifest: dict[str, Any]) -> str:
    return str(manifest.get("created", ""))[:19].replace("T", " ")


def _dataset_row(manifest: dict[str, Any]) -> dict[str, str]:
    from himpc_cli.store.datasets import summarize

    row = summarize(manifest)
    row["config"] = row["config"].replace("[red]", "").replace("[/]", "")
    return row


def _model_row(manifest: dict[str, Any]) -> dict[str, str]:
    groups = manifest.get("groups") or {}
    seconds = manifest.get("training_seconds") or {}
    return {
        "id": str(manifest["id"]),
        "created": _created(manifest),
        "dataset": str((manifest.get("lineage") or {}).get("dataset", "")),
        "robot": str((manifest.get("robot") or {}).get("name", "")),
        "groups": ", ".join(f"{n} {_group_shape(g)}" for n, g in groups.items()),
        "training": f"{sum(float(v) for v in seconds.values()):.1f} s",
    }


def _evaluation_row(manifest: dict[str, Any]) -> dict[str, str]:
    lineage = manifest.get("lineage") or {}
    return {
        "id": str(manifest["id"]),
        "created": _created(manifest),
        "model": str(lineage.get("model", "")),
        "dataset": str(lineage.get("dataset", "")),
        "robot": str((manifest.get("robot") or {}).get("name", "")),
        "closed-loop runs": str(len(lineage.get("runs") or [])),
    }


def _run_row(manifest: dict[str, Any]) -> dict[str, str]:
    from himpc_cli.control.shapes import describe_path

    path = manifest.get("path") or {}
    err = (manifest.get("primary_metric") or {}).get("err_norm_mean_mm")
    return {
        "id": str(manifest["id"]),
        "created": _created(manifest),
        "model": str((manifest.get("lineage") or {}).get("model", "")),
        "controller": str(manifest.get("controller", "")),
        "path": f"{describe_path(path)}, T {float(path.get('duration', 0.0)):g} s, "
        f"{path.get('start', '?')}",
        "outcome": "completed" if manifest.get("completed") else "incomplete",
        "mean ‖e‖ mm": "" if err is None else f"{float(err):.3g}",
    }


def _comparison_row(manifest: dict[str, Any]) -> dict[str, str]:
    runs = (manifest.get("lineage") or {}).get("runs") or []
    return {
        "id": str(manifest["id"]),
        "created": _created(manifest),
        "robot": str((manifest.get("robot") or {}).get("name", "")),
        "runs": f"{len(runs)}: {', '.join(runs)}",
    }


ROWS: dict[str, Callable[[dict[str, Any]], dict[str, str]]] = {
    "datasets": _dataset_row,
    "models": _model_row,
    "evaluations": _evaluation_row,
    "runs": _run_row,
    "comparisons": _comparison_row,
}
"""Store folder -> one listing row (column -> text) per manifest."""


def listing_rows(store: ArtifactStore, folder: str) -> list[dict[str, str]]:
    """The rows of a listing, oldest first; an unreadable artifact gives a row with its
    ``error``."""
    rows = []
    for manifest in store.list(folder):
        if "error" in manifest:
            rows.append({"id": str(manifest["id"]), "error": str(manifest["error"])})
        else:
            rows.append(ROWS[folder](manifest))
    return rows


def print_listing(store: ArtifactStore, folder: str, as_json: bool = False) -> None:
    """Print a listing: a rich table fitted to the terminal, at its natural width when
    piped (nothing cut), or JSON rows."""
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    rows = listing_rows(store, folder)
    if as_json:
        print(json.dumps(rows, indent=2, ensure_ascii=False))
        return
    console = Console()
    if not rows:
        console.print(f"no {folder} in {store.kind_dir(folder)}", highlight=False)
        return
    columns = list(next((r for r in rows if "error" not in r), {"id": "", "error": ""}))
    if any("error" in r for r in rows) and "error" not in columns:
        columns.append("error")
    table = Table(title=f"{folder} in {store.kind_dir(folder)}", title_justify="left")
    for column in columns:
        table.add_column(column, no_wrap=column in ("id", "created"), overflow="fold")
    for row in rows:
        table.add_row(*(Text(row.get(c, "")) for c in columns))
    if not console.is_terminal:  # piped or captured: the natural width, nothing cut
        width = Console(width=100_000).measure(table).maximum
        console = Console(width=max(width, 40))
    console.print(table)
