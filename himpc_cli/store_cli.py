"""``himpc store verify`` and ``himpc store repair``: find and repair damaged artifacts
(``store/check.py`` does the work)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from himpc_cli.errors import EXIT_STORE_DAMAGED, EXIT_USER_ERROR, UserError

store_app = typer.Typer(
    name="store",
    no_args_is_help=True,
    help="Check the artifact store (checksums, manifests, lineage) and "
    "move damaged artifacts aside.",
)

RootOption = Annotated[
    Path | None,
    typer.Option(
        "--root",
        help="Artifact store root (default: paths.root of conf/paths/default.yaml).",
        show_default=False,
    ),
]


def _open(root: Path | None):  # noqa: ANN202 - ArtifactStore, imported lazily
    from himpc_cli.cli import default_root
    from himpc_cli.store import ArtifactStore

    store = ArtifactStore(root if root is not None else default_root())
    if not store.root.exists():
        raise UserError(f"no store at {store.root} (no such folder)")
    return store


def _table(title: str, rows: list[tuple[str, str, str, str]]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    for column in ("kind", "artifact", "problem", "why / action"):
        table.add_column(column, no_wrap=column in ("kind", "artifact"), overflow="fold")
    for row in rows:
        table.add_row(*row)
    console = Console() if sys.stdout.isatty() else Console(width=160)
    console.print(table)


@store_app.command("verify")
def verify(root: RootOption = None) -> None:
    """Check every artifact (manifest, file checksums, lineage links) and temp folders.

    Prints a table of what is damaged and why; exit 3 if anything is (2 on a bad root).
    """
    from himpc_cli.store.check import scan

    try:
        store = _open(root)
        findings, checked = scan(store)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise typer.Exit(EXIT_USER_ERROR) from None
    if not findings:
        print(f"store {store.root}: {checked} artifacts verified, no problem found")
        return
    _table(f"problems in {store.root}", [(f.kind, f.name, f.problem, f.reason) for f in findings])
    n_damaged = sum(f.problem == "damaged" for f in findings)
    print(
        f"store {store.root}: {checked} artifacts checked, {n_damaged} damaged, "
        f"{sum(f.problem == 'lineage' for f in findings)} with broken lineage, "
        f"{sum(f.problem == 'temp' for f in findings)} leftover temp folders; "
        f"`himpc store repair --root {store.root}` moves the damaged ones aside and "
        "removes the temp folders"
    )
    raise typer.Exit(EXIT_STORE_DAMAGED)


@store_app.command("repair")
def repair(root: RootOption = None) -> None:
    """Move damaged artifacts aside (to <root>/.damaged/) and remove leftover temp folders.

    Nothing is deleted but the temp folders of interrupted writes, so the same stage
    command re-creates a damaged artifact; artifacts with only a broken lineage link are
    reported and kept.
    """
    from himpc_cli.store.check import repair as do_repair
    from himpc_cli.store.check import scan

    try:
        store = _open(root)
        findings, checked = scan(store)
        done = do_repair(store, findings)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise typer.Exit(EXIT_USER_ERROR) from None
    if not done:
        print(f"store {store.root}: {checked} artifacts verified, nothing to repair")
        return
    _table(
        f"repair of {store.root}",
        [(f.kind, f.name, f.problem, f"{f.reason}: {action}") for f, action in done],
    )
    kept = [f for f, action in done if action.startswith("kept")]
    print(
        f"store {store.root}: {sum(f.problem == 'damaged' for f, _ in done)} moved aside, "
        f"{sum(a.startswith('removed') for _, a in done)} temp folders removed, "
        f"{len(kept)} kept"
    )


@store_app.command("move-aside")
def move_aside(
    artifact_id: Annotated[str, typer.Argument(help="Exact artifact id, e.g. run-0123abcd4567.")],
    root: RootOption = None,
) -> None:
    """Move one artifact aside (to <root>/.damaged/), e.g. an incomplete run to run again.

    Nothing is deleted; the same stage command then re-creates the artifact.
    """
    from himpc_cli.store.check import move_aside_id

    try:
        kind, target = move_aside_id(_open(root), artifact_id)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise typer.Exit(EXIT_USER_ERROR) from None
    print(f"{kind} {artifact_id} moved aside to {target}")
