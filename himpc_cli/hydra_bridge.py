"""The bridge between the typer CLI and Hydra.

Hydra's maintainers do not support nesting ``@hydra.main`` under another CLI, so the bridge
is chosen on purpose: typer owns the command line (``himpc <stage> [OPTIONS]
[OVERRIDES]...``); each stage command collects its trailing Hydra overrides and then

1. **validates** them without running anything: the overrides are parsed one by one
   (syntax), the stage's primary config is composed with Hydra's compose API
   (``initialize_config_dir`` + ``compose``; for ``-m``, every sweep combination up to
   ``MAX_VALIDATED_COMBINATIONS``), the job config is resolved, checked against the
   dataclass schemas (no extra keys) and by the semantic validator
   (``config/validate.py``). Any Hydra/OmegaConf error becomes a ``UserError`` with a
   one-line message naming the field (exit 2, no traceback);
2. prints the config for ``--cfg job|hydra|all`` (from the composition above, like
   Hydra's ``--cfg``) and stops; otherwise
3. **runs through Hydra proper**: ``sys.argv`` is patched to ``[prog, (--multirun),
   *overrides]`` and a ``hydra.main(config_path=<abs conf/>, config_name=<stage>,
   version_base="1.3")``-decorated task is called, so multirun, launchers (basic,
   joblib, submitit) and sweepers work unchanged.

The task wrapper imports the stage function lazily (``"module:function"``), calls it as
``fn(cfg, store)`` with the composed ``DictConfig`` and an ``ArtifactStore`` at
``paths.root``, and reports every job's outcome as a small JSON file in a temp dir the
bridge owns (it works across launcher processes; a multirun's is under the store root,
which SLURM nodes share, see ``sweeps.py``). A ``UserError`` inside a job is printed
as one line (prefixed by the job number and its overrides in a multirun) and the other
jobs continue; the command exits 2 if any job failed. A failed multirun job returns its
stage module's ``FAILED_RESULT`` (None if it has none) to the sweeper: ``track`` returns a
large finite objective, so an optimising sweeper (Optuna) ranks the trial last instead of
aborting when no trial completed. Ctrl-C exits 130.

Hydra's own output is kept out of the working directory: the run dir is
``${paths.root}/hydra/runs/<time>``, sweeps go to ``${paths.root}/sweeps/<time>/<job>``
and Hydra's logging is disabled (``conf/_himpc_hydra.yaml``).

``--config-dir DIR`` (or ``hydra.searchpath=[...]``) adds a user's config folder after the
packaged tree (``config/searchpath.py``).

Adding a stage is one call: ``register_stage(app, "train-bnn", "train_bnn",
"himpc_cli.stages.train_bnn:run_train_bnn")`` plus its ``conf/train_bnn.yaml``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import itertools
import json
import shutil
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from omegaconf import DictConfig, OmegaConf, open_dict, read_write
from omegaconf.errors import OmegaConfBaseException

from himpc_cli.config.schema import CONF_DIR
from himpc_cli.config.searchpath import with_config_dirs
from himpc_cli.errors import EXIT_INTERRUPTED, EXIT_USER_ERROR, UserError, one_line

MAX_VALIDATED_COMBINATIONS = 16
"""A multirun validates at most this many sweep combinations up front (each job is
validated again when it runs)."""
HIDDEN_OPTION_SUFFIX = "_schema"
"""Config-store entries that are schemas, not user-selectable options."""


class CfgPart(StrEnum):
    """What ``--cfg`` prints (as Hydra's ``--cfg``)."""

    job = "job"
    hydra = "hydra"
    all = "all"


@dataclass(frozen=True)
class StageSpec:
    """One stage command: CLI name, primary config and the lazily imported function."""

    name: str
    """Command name, e.g. ``collect``."""
    config_name: str
    """Primary config in ``conf/`` (without ``.yaml``), e.g. ``collect``."""
    target: str
    """``"package.module:function"``; called as ``function(cfg, store)``."""
    help: str = ""
    """First line of the command's ``--help``."""


# --------------------------------------------------------------------------- errors
def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0].strip() if text else type(exc).__name__


def describe_config_error(exc: BaseException) -> str:
    """A one-line message naming the field for a Hydra/OmegaConf composition error."""
    from hydra.errors import (
        ConfigCompositionException,
        MissingConfigException,
        OverrideParseException,
    )

    if isinstance(exc, MissingConfigException):
        missing = exc.missing_cfg_file or ""
        if "/" in missing and exc.options is not None:
            group, option = missing.rsplit("/", 1)
            options = [o for o in exc.options if not o.endswith(HIDDEN_OPTION_SUFFIX)]
            return (f"{group}: unknown option '{option}' "
                    f"(available: {', '.join(options) or 'none'})")
        return one_line(_first_line(exc))
    if isinstance(exc, OverrideParseException):
        return one_line(f"bad override: {_first_line(exc)}")
    if isinstance(exc, ConfigCompositionException):
        cause = exc.__cause__
        text = str(exc)
        if isinstance(cause, OmegaConfBaseException):
            key = getattr(cause, "full_key", None) or ""
            message = _first_line(cause)
            if text.startswith("Could not override"):
                key = text.split("'")[1] if text.count("'") >= 2 else key
                message = f"unknown key ({message})"
            return one_line(f"{key}: {message}" if key else message)
        if text.startswith("In '") and "full_key:" in text:
            # a bad value inside a (packaged or user) yaml: name the key and the file
            lines = [line.strip() for line in text.splitlines()]
            where = text.split("'")[1]
            key = next(line for line in lines if line.startswith("full_key:")).split(":", 1)[1]
            detail = lines[1] if len(lines) > 1 else lines[0]
            return one_line(f"{key.strip()}: {detail} (in {where}.yaml)")
        if text.startswith("Ambiguous value"):
            arg = text.split("'")[1] if "'" in text else text
            return one_line(f"{arg}: a sweep needs -m/--multirun (for a list use "
                            "key=[a,b]; for a string quote it: key='a,b')")
        return one_line(_first_line(exc))
    if isinstance(exc, OmegaConfBaseException):
        key = getattr(exc, "full_key", None)
        return one_line(f"{key}: {_first_line(exc)}" if key else _first_line(exc))
    return one_line(_first_line(exc))


# --------------------------------------------------------------------------- composition
@contextlib.contextmanager
def _hydra_context() -> Iterator[None]:
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        yield


def _parse_overrides(overrides: Sequence[str]) -> list[Any]:
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    parsed = []
    for text in overrides:
        try:
            parsed.extend(parser.parse_overrides([text]))
        except Exception as exc:  # OverrideParseException and grammar errors
            raise UserError(f"bad override '{text}': {_first_line(exc)}") from None
    return parsed


def sweep_combinations(overrides: Sequence[str]) -> list[list[str]]:
    """The overrides of every job a basic sweep over ``overrides`` would run (interval
    sweeps, which only sweepers such as optuna understand, are left out)."""
    choices: list[list[str]] = []
    for override in _parse_overrides(overrides):
        if override.is_sweep_override():
            if override.is_interval_sweep():
                continue
            key = override.get_key_element()
            choices.append([f"{key}={v}" for v in override.sweep_string_iterator()])
        else:
            choices.append([override.input_line])
    return [list(c) for c in itertools.product(*choices)]


def _extra_keys(node: Any, prefix: str = "") -> list[str]:
    """Keys of ``node`` (recursively) that its dataclass schema does not declare."""
    if not isinstance(node, DictConfig):
        return []
    extra = []
    object_type = OmegaConf.get_type(node)
    declared = ({f.name for f in dataclasses.fields(object_type)}
                if object_type is not None and dataclasses.is_dataclass(object_type) else None)
    for key in node.keys():
        path = f"{prefix}{key}"
        if declared is not None and key not in declared:
            extra.append(path)
        elif not OmegaConf.is_missing(node, key):
            child = node._get_node(key)
            if isinstance(child, DictConfig):
                extra.extend(_extra_keys(child, f"{path}."))
    return extra


def split_hydra(cfg: DictConfig) -> tuple[DictConfig, DictConfig | None]:
    """(job config, hydra node) of a config composed with ``return_hydra_config``."""
    hydra_node = cfg.get("hydra")
    job = cfg.copy()
    with read_write(job), open_dict(job):
        job.pop("hydra", None)
    return job, hydra_node


def check_job_config(job: DictConfig) -> None:
    """Resolve ``job``, reject keys outside the schema, run the semantic validator.
    Raises ``UserError``."""
    from himpc_cli.config.validate import validate_config

    try:
        OmegaConf.to_container(job, resolve=True, throw_on_missing=True)
        extra = _extra_keys(job)
        if extra:
            raise UserError(f"{extra[0]}: unknown key (not in the config schema)")
        validate_config(OmegaConf.to_object(job))
    except OmegaConfBaseException as exc:
        raise UserError(describe_config_error(exc)) from None


def compose_config(config_name: str, overrides: Sequence[str],
                   with_hydra: bool = True) -> DictConfig:
    """Compose ``conf/<config_name>.yaml`` with ``overrides``; UserError on failure."""
    from hydra import compose
    from hydra.errors import HydraException

    _parse_overrides(overrides)
    try:
        with _hydra_context():
            return compose(config_name=config_name, overrides=list(overrides),
                           return_hydra_config=with_hydra)
    except (HydraException, OmegaConfBaseException) as exc:
        raise UserError(describe_config_error(exc)) from None
    except ValueError as exc:
        raise UserError(one_line(f"bad override: {exc}")) from None


def validate_stage(spec: StageSpec, overrides: Sequence[str],
                   multirun: bool) -> tuple[DictConfig, int]:
    """Compose and check the config of (every validated combination of) a stage call.

    Returns the first combination's full config (hydra node included) and the number
    of jobs a basic sweep would run (1 for a single run).
    """
    combos = sweep_combinations(overrides) if multirun else [list(overrides)]
    first: DictConfig | None = None
    for combo in combos[:MAX_VALIDATED_COMBINATIONS]:
        cfg = compose_config(spec.config_name, combo)
        job, _ = split_hydra(cfg)
        try:
            check_job_config(job)
        except UserError as exc:
            if multirun and len(combos) > 1:
                raise UserError(f"[{' '.join(combo)}] {exc}") from None
            raise
        first = cfg if first is None else first
    assert first is not None
    return first, len(combos)


def format_cfg(cfg: DictConfig, part: CfgPart, resolve: bool) -> str:
    """YAML of the job config, the hydra node, or both (``--cfg``); ``resolve`` applies
    to the job config (the hydra node has runtime-only values)."""
    job, hydra_node = split_hydra(cfg)
    if resolve:
        job = OmegaConf.create(OmegaConf.to_container(job, resolve=True))
    parts = []
    if part in (CfgPart.hydra, CfgPart.all) and hydra_node is not None:
        parts.append(OmegaConf.to_yaml(OmegaConf.create({"hydra": hydra_node})))
    if part in (CfgPart.job, CfgPart.all):
        parts.append(OmegaConf.to_yaml(job))
    return "".join(parts)


# --------------------------------------------------------------------------- running
def load_target(target: str) -> Callable[..., Any]:
    """The function named ``"module:function"``."""
    module_name, _, attr = target.partition(":")
    return getattr(importlib.import_module(module_name), attr)


def failed_result(spec: StageSpec) -> Any:
    """The value a failed multirun job of ``spec`` returns to the sweeper: the stage
    module's ``FAILED_RESULT`` (None without one)."""
    module_name = spec.target.partition(":")[0]
    return getattr(importlib.import_module(module_name), "FAILED_RESULT", None)


def _make_task(spec: StageSpec, report_dir: Path, multirun: bool) -> Callable[[DictConfig], Any]:
    def task(cfg: DictConfig) -> Any:
        from hydra.core.hydra_config import HydraConfig

        from himpc_cli.store import ArtifactStore

        runtime = HydraConfig.get()
        num = int(runtime.job.num) if multirun else 0
        label = " ".join(runtime.overrides.task)
        report: dict[str, Any] = {"job": num, "overrides": label}
        try:
            check_job_config(cfg)
            store = ArtifactStore(cfg.paths.root) if "paths" in cfg else None
            result = load_target(spec.target)(cfg, store)
            report.update(status="ok", result=None if result is None else str(result))
            return result
        except UserError as exc:
            where = f"job {num} ({label or 'defaults'}): " if multirun else ""
            print(f"error: {where}{exc}", file=sys.stderr, flush=True)
            report.update(status="error", message=str(exc))
            return failed_result(spec) if multirun else None
        finally:
            if "status" in report:
                (report_dir / f"{num}.json").write_text(json.dumps(report))

    return task


@contextlib.contextmanager
def _patched_argv(argv: list[str]) -> Iterator[None]:
    saved = sys.argv
    sys.argv = argv
    try:
        yield
    finally:
        sys.argv = saved


def run_hydra(spec: StageSpec, overrides: Sequence[str], multirun: bool,
              shared_root: str | Path | None = None) -> list[dict[str, Any]]:
    """Run the stage through ``hydra.main``; returns the job reports (by job number).
    ``shared_root``: a folder the jobs' hosts share (the store root of a multirun) for the
    job reports; None: the system temp dir."""
    import hydra
    from hydra.core.global_hydra import GlobalHydra

    from himpc_cli.sweeps import quiet_sacct
    from himpc_cli.sweeps import report_dir as make_report_dir

    report_dir = make_report_dir(shared_root)
    try:
        task = _make_task(spec, report_dir, multirun)
        main = hydra.main(config_path=str(CONF_DIR), config_name=spec.config_name,
                          version_base="1.3")(task)
        argv = [f"himpc {spec.name}", *(["--multirun"] if multirun else []), *overrides]
        GlobalHydra.instance().clear()
        try:
            with _patched_argv(argv), quiet_sacct():
                main()
        finally:
            GlobalHydra.instance().clear()
        reports = [json.loads(p.read_text()) for p in report_dir.glob("*.json")]
        return sorted(reports, key=lambda r: r["job"])
    finally:
        shutil.rmtree(report_dir, ignore_errors=True)


def _store_root(cfg: DictConfig) -> str | None:
    """The resolved ``paths.root`` of a composed config (None if it has none)."""
    root = OmegaConf.select(cfg, "paths.root")
    return None if root is None else str(root)


def run_stage(spec: StageSpec, overrides: Sequence[str], cfg_part: CfgPart | None = None,
              resolve: bool = False, multirun: bool = False,
              config_dirs: Sequence[Path] | None = None) -> int:
    """Validate, then print (``cfg_part``) or run a stage; returns the exit code.
    ``config_dirs``: user config folders added to Hydra's search path (``--config-dir``)."""
    try:
        overrides = with_config_dirs(config_dirs, overrides)
        cfg, n_jobs = validate_stage(spec, overrides, multirun)
        if cfg_part is not None:
            if multirun and n_jobs > 1:
                print(f"# multirun of {n_jobs} jobs; the config of job 0:")
            print(format_cfg(cfg, cfg_part, resolve), end="")
            return 0
        reports = run_hydra(spec, overrides, multirun,
                            shared_root=_store_root(cfg) if multirun else None)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print(f"\nerror: {spec.name} interrupted; nothing incomplete was stored",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    failed = [r for r in reports if r.get("status") != "ok"]
    if multirun:
        for r in reports:
            outcome = r.get("result") if r.get("status") == "ok" else f"FAILED: {r['message']}"
            print(f"job {r['job']} ({r['overrides'] or 'defaults'}): {outcome}")
        print(f"{spec.name}: {len(reports) - len(failed)} of {len(reports)} jobs succeeded")
    return EXIT_USER_ERROR if failed else 0


# --------------------------------------------------------------------------- typer glue
def config_groups() -> dict[str, list[str]]:
    """Config groups under ``conf/`` and their options (schemas hidden)."""
    groups = {}
    for folder in sorted(p for p in CONF_DIR.iterdir() if p.is_dir()):
        options = sorted(p.stem for p in folder.glob("*.yaml"))
        if options:
            groups[folder.name] = options
    return groups


def _epilog(spec: StageSpec) -> str:
    groups = "; ".join(f"{g}: {', '.join(o)}" for g, o in config_groups().items())
    return (f"Overrides: key=value (collection.n_samples=2000 seed=3), group=option "
            f"(robot=micro_iges_real), +key=value to add, ~key to delete; with -m, "
            f"comma lists sweep (seed=0,1,2). Primary config: conf/{spec.config_name}.yaml. "
            f"Config groups: {groups}.")


def register_stage(app: typer.Typer, name: str, config_name: str, target: str,
                   help: str = "") -> StageSpec:
    """Add ``himpc <name> [--cfg ...] [-m] [OVERRIDES]...`` running ``target``."""
    spec = StageSpec(name=name, config_name=config_name, target=target, help=help)

    @app.command(name=name, help=help, epilog=_epilog(spec), context_settings={
        "allow_extra_args": True, "ignore_unknown_options": True})
    def command(
        ctx: typer.Context,
        overrides: Annotated[list[str] | None, typer.Argument(
            metavar="[OVERRIDES]...", show_default=False,
            help="Hydra overrides, e.g. collection.n_samples=2000 seed=3")] = None,
        cfg: Annotated[CfgPart | None, typer.Option(
            "--cfg", "-c", show_default=False,
            help="Print the composed config (job, hydra or all) and exit.")] = None,
        resolve: Annotated[bool, typer.Option(
            "--resolve", help="With --cfg: resolve interpolations.")] = False,
        multirun: Annotated[bool, typer.Option(
            "--multirun", "-m", help="Sweep: one job per combination, via Hydra's "
            "launcher (hydra/launcher=basic|joblib|submitit_local|submitit_slurm).")] = False,
        config_dir: Annotated[list[Path] | None, typer.Option(
            "--config-dir", show_default=False, metavar="DIR",
            help="A folder of your own config yamls laid out like conf/ (path/x.yaml, "
                 "robot/y.yaml, ...), searched after the packaged ones; repeatable. Same as "
                 "hydra.searchpath=[file://DIR].")] = None,
    ) -> None:
        code = run_stage(spec, [*(overrides or []), *ctx.args], cfg, resolve, multirun,
                         config_dirs=config_dir)
        if code:
            raise typer.Exit(code)

    command.__doc__ = help
    return spec
