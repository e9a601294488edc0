"""The ``himpc`` command line: one small function per stage, no logic.

Stage commands take Hydra overrides as trailing arguments (see ``hydra_bridge``); the
store commands (``datasets``, ``models``, ``show``) read the artifact store under
``paths.root``; ``info`` and ``--version`` tell what is installed and where it reads and
writes.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from himpc_cli.errors import EXIT_USER_ERROR, UserError
from himpc_cli.hydra_bridge import register_stage

app = typer.Typer(
    name="himpc",
    help="BNN models + hierarchical MPC for a tendon-driven surgical robot: the "
         "experiment pipeline (collect data; later train, evaluate, track, compare).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

register_stage(app, "collect", "collect", "himpc_cli.stages.collect:run_collect",
               help="Drive the simulated robot along the training circles and store the "
                    "samples as a versioned dataset; prints the dataset id.")

register_stage(app, "train-bnn", "train_bnn", "himpc_cli.stages.train_bnn:run_train_bnn",
               help="Train the kinematic error and dynamic BNNs (mean-field Flipout VI) on a "
                    "dataset's train split; prints the model id.")
register_stage(app, "evaluate-model", "evaluate_model",
               "himpc_cli.stages.evaluate_model:run_evaluate_model",
               help="Table I (RMSE per axis and per motor, train and test) plus NLL, "
                    "±1/2/3σ coverage and calibration plots of a trained model.")

register_stage(app, "import-data", "import_data", "himpc_cli.stages.import_data:run_import_data",
               help="Import your own robot's logged samples (CSV or Parquet, named columns) "
                    "as a versioned dataset for train-bnn and evaluate-model.")

register_stage(app, "track", "track", "himpc_cli.stages.track:run_track",
               help="Run a controller (himpc, primary, pinv) along a reference path on the "
                    "backend in closed loop; Table II metrics, MCAP log and figures; prints "
                    "the run id.")

register_stage(app, "compare", "compare", "himpc_cli.stages.compare:run_compare",
               help="Tables I, II, V and the Fig. 4 comparison (ours beside the paper's) and "
                    "Figs. 3, 4, 7 from stored runs (runs=[...], sweep_dir=..., or the latest "
                    "per controller × path); prints the comparison id.")
register_stage(app, "reproduce", "reproduce", "himpc_cli.stages.reproduce:run_reproduce",
               help="The whole study in one command: collect → train-bnn → evaluate-model → "
                    "track (circle, square, 10 mm circle × MPC 1, Hi-MPC, pinv) → compare; "
                    "prints the report's path (experiment=paper|smoke).")

RootOption = Annotated[Path | None, typer.Option(
    "--root", help="Artifact store root (default: paths.root of conf/paths/default.yaml, "
                   "i.e. $HIMPC_ROOT or ./data in the working directory).",
    show_default=False)]


def package_version() -> str:
    """The installed distribution's version ("unknown" when run from an uninstalled tree)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("himpc")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _version_callback(value: bool) -> None:
    if value:
        print(f"himpc {package_version()}")
        raise typer.Exit()


@app.callback()
def _main(version: Annotated[bool, typer.Option(
        "--version", callback=_version_callback, is_eager=True,
        help="Print the version and exit.")] = False) -> None:
    """BNN models + hierarchical MPC for a tendon-driven surgical robot: the experiment
    pipeline. `himpc info` shows the config search path and the artifact store."""


def default_root() -> Path:
    """``paths.root`` of the default paths config, resolved (the same value every stage
    gets without a ``paths.root=`` override)."""
    from omegaconf import OmegaConf

    from himpc_cli.config.schema import CONF_DIR, PathsConfig

    raw = OmegaConf.load(CONF_DIR / "paths" / "default.yaml")
    raw.pop("defaults", None)
    cfg = OmegaConf.merge(OmegaConf.structured(PathsConfig), raw)
    return Path(str(OmegaConf.to_container(cfg, resolve=True)["root"]))


def _store(root: Path | None) -> Any:
    from himpc_cli.store import ArtifactStore

    return ArtifactStore(root if root is not None else default_root())


def _fail(exc: UserError) -> None:
    print(f"error: {exc}", file=sys.stderr)
    raise typer.Exit(EXIT_USER_ERROR)


def _print_listing(kind: str, root: Path | None, columns: tuple[str, ...],
                   row: Callable[[dict[str, Any]], list[str]]) -> None:
    """A rich table of every stored artifact of ``kind``, one ``row(manifest)`` each."""
    from rich.console import Console
    from rich.table import Table

    store = _store(root)
    try:
        manifests = store.list(kind)
    except UserError as exc:
        _fail(exc)
    console = Console()
    if not manifests:
        console.print(f"no {kind} in {store.kind_dir(kind)}")
        return
    table = Table(title=f"{kind} in {store.kind_dir(kind)}")
    for column in columns:
        table.add_column(column, justify="right" if column == "n_samples" else "left",
                         no_wrap=column in ("id", "created"))
    for manifest in manifests:
        if "error" in manifest:
            table.add_row(manifest["id"], *[""] * (len(columns) - 2), manifest["error"])
        else:
            table.add_row(*row(manifest))
    console.print(table)


@app.command("info")
def info(
    config_dir: Annotated[list[Path] | None, typer.Option(
        "--config-dir", metavar="DIR", show_default=False,
        help="Also show this user config folder in the search path (as a stage would).")]
        = None,
    root: RootOption = None,
) -> None:
    """Version, where the package and its config tree are, Hydra's config search path and
    the artifact store a stage would use."""
    import himpc_cli
    from himpc_cli.config.searchpath import with_config_dirs
    from himpc_cli.config.sources import CONF, default_root_origin
    from himpc_cli.hydra_bridge import compose_config

    try:
        cfg = compose_config("collect", with_config_dirs(config_dir, []))
    except UserError as exc:
        _fail(exc)
    store_root = root if root is not None else default_root()
    origin = "--root" if root is not None else default_root_origin()
    lines = [("version", f"himpc {package_version()} (Python {sys.version.split()[0]})"),
             ("package", Path(himpc_cli.__file__).parent),
             ("config tree", f"{CONF.path} ({CONF.origin})")]
    for number, source in enumerate(cfg.hydra.runtime.config_sources):
        lines.append(("search path" if number == 0 else "",
                      f"{source.schema}://{source.path}  [{source.provider}]"))
    lines.append(("store", f"{Path(store_root).resolve()} ({origin}; "
                           f"{'exists' if Path(store_root).is_dir() else 'not created yet'})"))
    for key, value in lines:
        print(f"{key:>12}  {value}")


@app.command("datasets")
def datasets(root: RootOption = None) -> None:
    """List the stored datasets, oldest first."""
    from himpc_cli.store.datasets import KIND, summarize

    _print_listing(KIND, root, ("id", "created", "n_samples", "robot", "source", "config"),
                   lambda manifest: list(summarize(manifest).values()))


def _model_row(manifest: dict[str, Any]) -> list[str]:
    shapes = [f"{name} {g['bnn']['spec']['n_networks']}x{g['bnn']['spec']['n_inputs']}"
              f"→{'-'.join(map(str, g['bnn']['spec']['hidden']))}→1"
              for name, g in manifest.get("groups", {}).items()]
    seconds = manifest.get("training_seconds", {})
    return [manifest["id"], manifest.get("created", ""),
            manifest.get("lineage", {}).get("dataset", ""),
            manifest.get("robot", {}).get("name", ""), ", ".join(shapes),
            f"{sum(seconds.values()):.1f} s"]


@app.command("models")
def models(root: RootOption = None) -> None:
    """List the stored models (trained BNN groups), oldest first."""
    from himpc_cli.models.artifact import KIND

    _print_listing(KIND, root, ("id", "created", "dataset", "robot", "groups", "training"),
                   _model_row)


def _column_groups(columns: list[str]) -> str:
    from himpc_cli.store.mcap_io import layout_for

    layout = layout_for(columns)
    parts = [f"{b}_{{0..{len(c) - 1}}}" for b, c in layout.vectors.items()]
    parts += [f"{b}_{{x,y,z}}" for b in layout.points]
    return ", ".join(layout.scalars + parts)


@app.command("show")
def show(
    ref: Annotated[str, typer.Argument(help="Dataset id, unique id prefix, or 'latest'.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the manifest as JSON.")] = False,
    root: RootOption = None,
) -> None:
    """Show a stored dataset's manifest (files are verified against their checksums)."""
    from himpc_cli.store.datasets import KIND

    store = _store(root)
    try:
        manifest = store.verify(KIND, store.resolve(KIND, ref))
    except UserError as exc:
        _fail(exc)
    if as_json:
        print(json.dumps(manifest, indent=2))
        return
    from rich.console import Console

    console = Console()
    robot = manifest.get("robot") or {}
    noise = manifest.get("noise") or {}
    config = manifest.get("config") or {}
    lines = [
        ("id", manifest.get("id")),
        ("created", manifest.get("created")),
        ("path", store.path(KIND, manifest["id"])),
        ("source", manifest.get("source")),
        ("robot", f"{robot.get('name', '?')} ({robot.get('n_motors', '?')} motors: "
                  f"{', '.join(robot.get('motor_names', []))})"),
        ("noise", ", ".join(f"{k}={v:g}" for k, v in noise.items()
                            if isinstance(v, int | float)) or "-"),
        ("seed", manifest.get("seed", config.get("seed"))),
        ("samples", manifest.get("n_samples")),
        ("split", ", ".join(f"{k} {v}" for k, v in (manifest.get("split") or {}).items())),
        ("columns", _column_groups(manifest.get("columns") or [])),
        ("lineage", json.dumps(manifest.get("lineage", {}))),
    ]
    if "approx_model_error" in manifest:
        err = manifest["approx_model_error"]
        lines.append(("model error", f"mean {err.get('mean_mm', float('nan')):.3f} mm, "
                                     f"max {err.get('max_mm', float('nan')):.3f} mm"))
    for key, value in lines:
        console.print(f"[bold]{key:>12}[/]  {value}", highlight=False)
    console.print(f"[bold]{'files':>12}[/]  (verified)", highlight=False)
    for name, entry in manifest["files"].items():
        console.print(f"{'':>14}{name}  {entry['bytes']:>10,d} B  sha256 {entry['sha256'][:16]}…",
                      highlight=False)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
