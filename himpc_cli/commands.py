"""The ``himpc`` command line (the typer app ``cli.main`` runs): one small function per
stage, no logic.

Stage commands take Hydra overrides as trailing arguments (see ``hydra_bridge``); the
store commands (``datasets``, ``models``, ``evaluations``, ``runs``, ``comparisons``,
``show``; views in ``views.py``) read the artifact store under ``paths.root``; ``info``
and ``--version`` tell what is installed and where it reads and writes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from himpc_cli.cli_group import HimpcGroup
from himpc_cli.errors import EXIT_USER_ERROR, UserError
from himpc_cli.hydra_bridge import register_stage
from himpc_cli.store_cli import store_app

app = typer.Typer(
    name="himpc",
    cls=HimpcGroup,
    help="BNN models + hierarchical MPC for a tendon-driven surgical robot: collect or "
    "import data, train the BNNs, evaluate them, track paths in closed loop, compare with "
    "the paper; `himpc reproduce` runs the whole study.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

register_stage(
    app,
    "collect",
    "collect",
    "himpc_cli.stages.collect:run_collect",
    help="Drive the simulated robot along the training circles and store the "
    "samples as a versioned dataset; prints the dataset id.",
)

register_stage(
    app,
    "train-bnn",
    "train_bnn",
    "himpc_cli.stages.train_bnn:run_train_bnn",
    help="Train the kinematic error and dynamic BNNs (mean-field Flipout VI) on a "
    "dataset's train split; prints the model id.",
)
register_stage(
    app,
    "evaluate-model",
    "evaluate_model",
    "himpc_cli.stages.evaluate_model:run_evaluate_model",
    help="Table I (RMSE per axis and per motor, train and test) plus NLL, "
    "±1/2/3σ coverage and calibration plots of a trained model.",
)

register_stage(
    app,
    "import-data",
    "import_data",
    "himpc_cli.stages.import_data:run_import_data",
    help="Import your own robot's logged samples (CSV or Parquet, named columns) "
    "as a versioned dataset for train-bnn and evaluate-model.",
)

register_stage(
    app,
    "track",
    "track",
    "himpc_cli.stages.track:run_track",
    help="Run a controller (himpc, primary, pinv) along a reference path on the "
    "backend in closed loop; Table II metrics, MCAP log and figures; prints "
    "the run id.",
)

register_stage(
    app,
    "guide",
    "guide",
    "himpc_cli.stages.guide:run_guide",
    help="Uncertainty-guided data rounds for a path: track, excite the robot where "
    "σ_P was high, retrain on the data plus the new samples, K times; a table per "
    "round (error, σ_P); prints the guide id.",
)

register_stage(
    app,
    "compare",
    "compare",
    "himpc_cli.stages.compare:run_compare",
    help="Tables I, II, V and the Fig. 4 comparison (ours beside the paper's) and "
    "Figs. 3, 4, 7 from stored runs (runs=[...], sweep_dir=..., or the latest "
    "per controller × path); prints the comparison id.",
)
register_stage(
    app,
    "reproduce",
    "reproduce",
    "himpc_cli.stages.reproduce:run_reproduce",
    help="The whole study in one command: collect → train-bnn → evaluate-model → "
    "track (circle, square, 10 mm circle × MPC 1, Hi-MPC, pinv) → compare; "
    "prints the report's path (experiment=paper|smoke).",
)

register_stage(
    app,
    "emulate",
    "emulate",
    "himpc_cli.stages.emulate:run_emulate",
    help="Play the robot's CiA 402 drives and EM tracker as CANopen nodes on "
    "backend.bus (the DART model behind them) until Ctrl-C, for "
    "backend=hardware in another process.",
)

app.add_typer(store_app, name="store", cls=HimpcGroup)

RootOption = Annotated[
    Path | None,
    typer.Option(
        "--root",
        help="Artifact store root (default: paths.root of conf/paths/default.yaml, "
        "i.e. $HIMPC_ROOT or ./data in the working directory).",
        show_default=False,
    ),
]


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
def _main(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            callback=_version_callback,
            is_eager=True,
            help="Print the version and exit.",
        ),
    ] = False,
) -> None:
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


JsonOption = Annotated[
    bool, typer.Option("--json", help="Print the rows as JSON (complete, for scripts).")
]


def _listing(folder: str, root: Path | None, as_json: bool) -> None:
    from himpc_cli.views import print_listing

    try:
        print_listing(_store(root), folder, as_json)
    except UserError as exc:
        _fail(exc)


@app.command("info")
def info(
    config_dir: Annotated[
        list[Path] | None,
        typer.Option(
            "--config-dir",
            metavar="DIR",
            show_default=False,
            help="Also show this user config folder in the search path (as a stage would).",
        ),
    ] = None,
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
    lines = [
        ("version", f"himpc {package_version()} (Python {sys.version.split()[0]})"),
        ("package", Path(himpc_cli.__file__).parent),
        ("config tree", f"{CONF.path} ({CONF.origin})"),
    ]
    for number, source in enumerate(cfg.hydra.runtime.config_sources):
        lines.append(
            (
                "search path" if number == 0 else "",
                f"{source.schema}://{source.path}  [{source.provider}]",
            )
        )
    lines.append(
        (
            "store",
            f"{Path(store_root).resolve()} ({origin}; "
            f"{'exists' if Path(store_root).is_dir() else 'not created yet'})",
        )
    )
    for key, value in lines:
        print(f"{key:>12}  {value}")


@app.command("datasets")
def datasets(root: RootOption = None, as_json: JsonOption = False) -> None:
    """List the stored datasets, oldest first."""
    _listing("datasets", root, as_json)


@app.command("models")
def models(root: RootOption = None, as_json: JsonOption = False) -> None:
    """List the stored models (trained BNN groups), oldest first."""
    _listing("models", root, as_json)


@app.command("evaluations")
def evaluations(root: RootOption = None, as_json: JsonOption = False) -> None:
    """List the stored model evaluations (Table I), oldest first."""
    _listing("evaluations", root, as_json)


@app.command("runs")
def runs(root: RootOption = None, as_json: JsonOption = False) -> None:
    """List the stored track runs (controller, path, outcome, mean error), oldest first."""
    _listing("runs", root, as_json)


@app.command("comparisons")
def comparisons(root: RootOption = None, as_json: JsonOption = False) -> None:
    """List the stored comparisons (their runs), oldest first."""
    _listing("comparisons", root, as_json)


@app.command("show")
def show(
    ref: Annotated[
        str,
        typer.Argument(
            help="Artifact id (ds-, md-, ev-, run-, cmp-), unique id prefix, or 'latest' (the "
            "newest artifact; with --kind the newest of that kind)."
        ),
    ],
    kind: Annotated[
        str | None,
        typer.Option(
            "--kind",
            "-k",
            help="dataset, model, evaluation, run or comparison.",
            show_default=False,
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the manifest as JSON.")] = False,
    root: RootOption = None,
) -> None:
    """Show a stored artifact's manifest summary, any kind (files are verified against
    their checksums)."""
    from himpc_cli.views import resolve_any, show_lines

    store = _store(root)
    try:
        folder, artifact = resolve_any(store, ref, kind)
        manifest = store.verify(folder, artifact)
    except UserError as exc:
        _fail(exc)
    if as_json:
        print(json.dumps(manifest, indent=2))
        return
    from rich.console import Console
    from rich.text import Text

    console = Console()
    if not console.is_terminal:  # piped: long lines are not cut
        console = Console(width=10_000)
    lines = show_lines(store, folder, manifest)
    width = max(len(key) for key, _ in [*lines, ("files", "")])
    for key, value in lines:
        console.print(Text.assemble((f"{key:>{width}}", "bold"), f"  {value}"))
    console.print(Text.assemble((f"{'files':>{width}}", "bold"), "  (verified)"))
    for name, entry in manifest["files"].items():
        console.print(
            Text(
                f"{'':>{width + 2}}{name}  {entry['bytes']:>10,d} B  sha256 {entry['sha256'][:16]}…"
            )
        )
