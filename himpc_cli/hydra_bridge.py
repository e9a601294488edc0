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
aborting when no trial completed. Ctrl-C exits 130, SIGTERM 143.

Hydra's own output is kept out of the working directory and can never break a run
(``conf/_himpc_hydra.yaml``; Hydra's logging is disabled). A single run's record
(``.hydra/config.yaml``, ``overrides.yaml``, ``hydra.yaml``) is first written to a
private temp folder (``hydra.run.dir`` is overridden to it) and moved to the configured
``hydra.run.dir`` (``${paths.root}/hydra/runs/<time>``) only after the job succeeded and
only if that place can be written; a failed job, or a read-only store, leaves no record
and creates nothing in the store. A multirun's ``hydra.sweep.dir``
(``${paths.root}/sweeps/<time>/<job>``, which ``compare sweep_dir=...`` reads) stays in
the store when it can be written and goes to a temp folder removed afterwards when it
cannot (a sweep that only reuses artifacts of a read-only store). An explicit
``hydra.run.dir=`` / ``hydra.sweep.dir=`` override is used as given.

SIGTERM is handled like Ctrl-C (``errors.Terminated``, a ``KeyboardInterrupt``): the
same clean-up runs (an unfinished artifact's temp folder is removed), one line saying
what was stored is printed (``interrupts.line``: the task reports when the stage's body
starts and ends, and its store every artifact it stored) and the command exits 143 (130
after Ctrl-C). A YAML error in a config file (a python tag, a syntax error) is a one-line
``UserError`` naming the file and line (``config/yaml_errors.py``). A storage ``OSError``
that escapes a stage (read-only file system, permission denied, full disk, a file where
a folder should be) is reported as one line naming the path and the cause, exit 2.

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
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
import yaml
from omegaconf import DictConfig, OmegaConf, open_dict, read_write
from omegaconf.errors import OmegaConfBaseException

from himpc_cli import interrupts
from himpc_cli.config.searchpath import job_searchpath_overrides, with_config_dirs
from himpc_cli.config.sources import CONF_DIR
from himpc_cli.config.yaml_errors import yaml_error_line
from himpc_cli.errors import (
    EXIT_USER_ERROR,
    Terminated,
    UserError,
    one_line,
)
from himpc_cli.store import ArtifactStore
from himpc_cli.store.faults import is_storage_error, storage_error, write_problem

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


STAGE_ATTR = "stage_spec"
"""Attribute of a stage command's callback holding its ``StageSpec`` (``register_stage``)."""


def stage_specs(app: typer.Typer) -> list[StageSpec]:
    """The stage commands registered on ``app`` by ``register_stage``, in their order
    (``scripts/gen_docs.py`` documents their config keys)."""
    specs = (getattr(info.callback, STAGE_ATTR, None) for info in app.registered_commands)
    return [spec for spec in specs if isinstance(spec, StageSpec)]


# --------------------------------------------------------------------------- errors
def _first_line(exc: BaseException) -> str:
    """The first line of ``exc``'s message; a first line that ends in a colon (Hydra's
    "... raised while composing config:") keeps the cause on the next line."""
    lines = [line.strip() for line in str(exc).strip().splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    if lines[0].endswith(":") and len(lines) > 1:
        return f"{lines[0]} {lines[1]}"
    return lines[0]


def _full_key(exc: BaseException) -> str:
    """The ``full_key: ...`` an OmegaConf error appends to its message ('' if none)."""
    for line in str(exc).splitlines():
        if line.strip().startswith("full_key:"):
            return line.split(":", 1)[1].strip()
    return ""


def describe_config_error(exc: BaseException) -> str:
    """A one-line message naming the field for a Hydra/OmegaConf composition error."""
    from hydra.errors import (
        ConfigCompositionException,
        MissingConfigException,
        OverrideParseException,
    )

    for error in (exc, exc.__cause__):
        if isinstance(error, yaml.YAMLError):
            return yaml_error_line(error)
    if isinstance(exc, MissingConfigException):
        missing = exc.missing_cfg_file or ""
        if "/" in missing and exc.options is not None:
            group, option = missing.rsplit("/", 1)
            options = [o for o in exc.options if not o.endswith(HIDDEN_OPTION_SUFFIX)]
            return f"{group}: unknown option '{option}' (available: {', '.join(options) or 'none'})"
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
            return one_line(
                f"{arg}: a sweep needs -m/--multirun (for a list use "
                "key=[a,b]; for a string quote it: key='a,b')"
            )
        key = _full_key(exc)
        return one_line(f"{key}: {_first_line(exc)}" if key else _first_line(exc))
    if isinstance(exc, OmegaConfBaseException):
        key = getattr(exc, "full_key", None)
        return one_line(f"{key}: {_first_line(exc)}" if key else _first_line(exc))
    return one_line(_first_line(exc))


# --------------------------------------------------------------------------- composition
def register_schemas() -> None:
    """Register every dataclass schema in Hydra's ConfigStore (importing
    ``config/schema.py`` does it, once per process). Called by each composition, not at
    import, so that ``--help``, ``info`` and the listings skip the schema's cost."""
    importlib.import_module("himpc_cli.config.schema")


@contextlib.contextmanager
def _hydra_context() -> Iterator[None]:
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    register_schemas()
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
    declared = (
        {f.name for f in dataclasses.fields(object_type)}
        if object_type is not None and dataclasses.is_dataclass(object_type)
        else None
    )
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


def missing_keys(node: Any, prefix: str = "") -> list[str]:
    """Dotted keys of ``node`` (recursively) still ``???`` (mandatory, not set)."""
    if not isinstance(node, DictConfig):
        return []
    out = []
    for key in node.keys():
        if OmegaConf.is_missing(node, key):
            out.append(f"{prefix}{key}")
        else:
            out.extend(missing_keys(node._get_node(key), f"{prefix}{key}."))
    return out


def check_job_config(job: DictConfig, allow_missing: bool = False) -> list[str]:
    """Resolve ``job``, reject keys outside the schema, run the semantic validator.
    Raises ``UserError``. With ``allow_missing`` (``--cfg``) unset mandatory keys are
    returned instead of failing, and the semantic checks (which need them) are skipped;
    otherwise returns []."""
    from himpc_cli.config.validate import validate_config

    missing = missing_keys(job) if allow_missing else []
    try:
        OmegaConf.to_container(job, resolve=True, throw_on_missing=not missing)
        extra = _extra_keys(job)
        if extra:
            raise UserError(f"{extra[0]}: unknown key (not in the config schema)")
        if not missing:
            validate_config(OmegaConf.to_object(job))
    except OmegaConfBaseException as exc:
        raise UserError(describe_config_error(exc)) from None
    return missing


def compose_config(
    config_name: str, overrides: Sequence[str], with_hydra: bool = True
) -> DictConfig:
    """Compose ``conf/<config_name>.yaml`` with ``overrides``; UserError on failure."""
    from hydra import compose
    from hydra.errors import HydraException

    _parse_overrides(overrides)
    try:
        with _hydra_context():
            return compose(
                config_name=config_name, overrides=list(overrides), return_hydra_config=with_hydra
            )
    except (HydraException, OmegaConfBaseException, yaml.YAMLError) as exc:
        raise UserError(describe_config_error(exc)) from None
    except ValueError as exc:
        raise UserError(one_line(f"bad override: {exc}")) from None


def compose_in_job(config_name: str, overrides: Sequence[str]) -> DictConfig:
    """The job config of ``conf/<config_name>.yaml`` with ``overrides``, composed inside
    the running Hydra job when there is one (its search path, the user's folders
    included, and without clearing its state, which later compositions of the job
    need), else from the packaged tree; UserError (one line) on failure."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException

    register_schemas()
    try:
        if GlobalHydra.instance().is_initialized():
            return compose(
                config_name=config_name, overrides=[*job_searchpath_overrides(), *overrides]
            )
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose(config_name=config_name, overrides=list(overrides))
    except (HydraException, OmegaConfBaseException, yaml.YAMLError) as exc:  # YAML: file, line
        raise UserError(describe_config_error(exc)) from None
    except ValueError as exc:
        raise UserError(one_line(f"bad override: {exc}")) from None


def validate_stage(
    spec: StageSpec, overrides: Sequence[str], multirun: bool, allow_missing: bool = False
) -> tuple[DictConfig, int]:
    """Compose and check the config of (every validated combination of) a stage call.

    Returns the first combination's full config (hydra node included) and the number
    of jobs a basic sweep would run (1 for a single run). ``allow_missing`` (``--cfg``):
    unset mandatory keys are no error (a note on stderr names them).
    """
    combos = sweep_combinations(overrides) if multirun else [list(overrides)]
    first: DictConfig | None = None
    for combo in combos[:MAX_VALIDATED_COMBINATIONS]:
        cfg = compose_config(spec.config_name, combo)
        job, _ = split_hydra(cfg)
        try:
            missing = check_job_config(job, allow_missing)
            if missing and first is None:
                print(
                    f"note: required before running: {', '.join(missing)} (???); the "
                    "value checks that need them were skipped",
                    file=sys.stderr,
                )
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


class NotingStore(ArtifactStore):
    """The store a stage gets: every artifact it writes (or finds already complete) is
    reported to ``interrupts`` (an interrupt's line says what was stored)."""

    def write_artifact(self, kind: str, artifact_id: str, *args: Any, **kwargs: Any) -> Path:
        folder = super().write_artifact(kind, artifact_id, *args, **kwargs)
        interrupts.note_stored(kind, artifact_id)
        return folder


def _make_task(spec: StageSpec, report_dir: Path, multirun: bool) -> Callable[[DictConfig], Any]:
    def task(cfg: DictConfig) -> Any:
        from hydra.core.hydra_config import HydraConfig

        runtime = HydraConfig.get()
        num = int(runtime.job.num) if multirun else 0
        label = " ".join(runtime.overrides.task)
        report: dict[str, Any] = {"job": num, "overrides": label}
        try:
            check_job_config(cfg)
            store = NotingStore(cfg.paths.root) if "paths" in cfg else None
            function = load_target(spec.target)
            interrupts.stage_started(spec.name)
            result = function(cfg, store)
            interrupts.stage_finished(result)
            report.update(status="ok", result=None if result is None else str(result))
            return result
        except (UserError, OSError) as raised:
            if isinstance(raised, OSError) and not is_storage_error(raised):
                raise
            exc = storage_error(raised, "storage") if isinstance(raised, OSError) else raised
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


def run_hydra(
    spec: StageSpec,
    overrides: Sequence[str],
    multirun: bool,
    record_target: Path | None = None,
    sweep_fallback: bool = False,
    shared_root: str | Path | None = None,
) -> list[dict[str, Any]]:
    """Run the stage through ``hydra.main``; returns the job reports (by job number).
    ``record_target`` / ``sweep_fallback``: see ``hydra_record_plan``; ``shared_root``: a
    folder the jobs' hosts share (the store root of a multirun) for the job reports;
    None: the system temp dir."""
    import hydra
    from hydra.core.global_hydra import GlobalHydra

    from himpc_cli.sweeps import quiet_sacct
    from himpc_cli.sweeps import report_dir as make_report_dir

    register_schemas()
    report_dir = make_report_dir(shared_root)
    staging: Path | None = None
    try:
        task = _make_task(spec, report_dir, multirun)
        main = hydra.main(
            config_path=str(CONF_DIR), config_name=spec.config_name, version_base="1.3"
        )(task)
        extra: list[str] = []
        if record_target is not None or sweep_fallback:
            staging = Path(tempfile.mkdtemp(prefix="himpc-hydra-"))
            key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
            extra = [f"{key}={staging / 'record'}"]
        argv = [f"himpc {spec.name}", *(["--multirun"] if multirun else []), *overrides, *extra]
        GlobalHydra.instance().clear()
        try:
            with _patched_argv(argv), quiet_sacct():
                main()
        finally:
            GlobalHydra.instance().clear()
        reports = [json.loads(p.read_text()) for p in report_dir.glob("*.json")]
        reports = sorted(reports, key=lambda r: r["job"])
        if (
            record_target is not None
            and staging is not None
            and reports
            and all(r.get("status") == "ok" for r in reports)
        ):
            _keep_record(staging / "record", record_target)
        return reports
    finally:
        shutil.rmtree(report_dir, ignore_errors=True)
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)


def _keep_record(record: Path, target: Path) -> None:
    """Move a successful single run's Hydra record to ``target`` if that place can be
    written (skipped silently otherwise: a read-only store keeps no record)."""
    if not record.is_dir() or target.exists() or write_problem(target.parent) is not None:
        return
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(record), str(target))
    except OSError as exc:
        print(f"note: Hydra's run record was not kept: {storage_error(exc)}", file=sys.stderr)


def _overridden(overrides: Sequence[str], key: str) -> bool:
    return any(o.lstrip("+~").split("=", 1)[0] == key for o in overrides)


def hydra_record_plan(
    cfg: DictConfig, overrides: Sequence[str], multirun: bool
) -> tuple[Path | None, bool]:
    """Where Hydra's records go (module docstring): (final folder of a single run's record,
    moved there after success; None: Hydra writes where configured), and whether a
    multirun's sweep folder goes to a temp folder because the store cannot be written."""
    root = OmegaConf.select(cfg, "paths.root", default=None)
    if multirun:
        if _overridden(overrides, "hydra.sweep.dir") or root is None:
            return None, False
        return None, write_problem(Path(str(root))) is not None
    if _overridden(overrides, "hydra.run.dir"):
        return None, False
    try:
        target = OmegaConf.select(cfg, "hydra.run.dir", throw_on_resolution_failure=True)
    except OmegaConfBaseException:
        target = None
    return (Path(str(target)).expanduser().absolute() if target else None), False


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block SIGTERM raises ``Terminated`` (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _store_root(cfg: DictConfig) -> str | None:
    """The resolved ``paths.root`` of a composed config (None if it has none)."""
    root = OmegaConf.select(cfg, "paths.root")
    return None if root is None else str(root)


def run_stage(
    spec: StageSpec,
    overrides: Sequence[str],
    cfg_part: CfgPart | None = None,
    resolve: bool = False,
    multirun: bool = False,
    config_dirs: Sequence[Path] | None = None,
) -> int:
    """Validate, then print (``cfg_part``) or run a stage; returns the exit code.
    ``config_dirs``: user config folders added to Hydra's search path (``--config-dir``)."""
    interrupts.begin()
    try:
        overrides = with_config_dirs(config_dirs, overrides)
        with sigterm_as_interrupt():
            cfg, n_jobs = validate_stage(
                spec, overrides, multirun, allow_missing=cfg_part is not None
            )
            if cfg_part is not None:
                if multirun and n_jobs > 1:
                    print(f"# multirun of {n_jobs} jobs; the config of job 0:")
                print(format_cfg(cfg, cfg_part, resolve), end="")
                return 0
            record_target, sweep_fallback = hydra_record_plan(cfg, overrides, multirun)
            shared = _store_root(cfg) if multirun and not sweep_fallback else None
            if multirun:
                interrupts.sweep_started(spec.name)
            reports = run_hydra(
                spec, overrides, multirun, record_target, sweep_fallback, shared_root=shared
            )
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except OSError as exc:
        if not is_storage_error(exc):
            raise
        print(f"error: {storage_error(exc, 'storage')}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt as exc:  # SIGINT, or SIGTERM (errors.Terminated)
        return interrupts.report(exc)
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
    return (
        f"Overrides: key=value (the config keys below), group=option, +key=value to "
        f"add, ~key to delete; with -m, comma lists sweep (seed=0,1,2). Primary "
        f"config: conf/{spec.config_name}.yaml. Config groups: {groups}."
    )


def register_stage(
    app: typer.Typer, name: str, config_name: str, target: str, help: str = ""
) -> StageSpec:
    """Add ``himpc <name> [--cfg ...] [-m] [OVERRIDES]...`` running ``target``."""
    spec = StageSpec(name=name, config_name=config_name, target=target, help=help)

    from himpc_cli.cli_help import stage_help_class

    @app.command(
        name=name,
        help=help,
        epilog=_epilog(spec),
        cls=stage_help_class(name, config_name),
        context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
    )
    def command(
        ctx: typer.Context,
        overrides: Annotated[
            list[str] | None,
            typer.Argument(
                metavar="[OVERRIDES]...",
                show_default=False,
                help="Hydra overrides key=value or group=option, e.g. seed=3 (the config "
                "keys and examples are listed below)",
            ),
        ] = None,
        cfg: Annotated[
            CfgPart | None,
            typer.Option(
                "--cfg",
                "-c",
                show_default=False,
                help="Print the composed config (job, hydra or all) and exit.",
            ),
        ] = None,
        resolve: Annotated[
            bool, typer.Option("--resolve", help="With --cfg: resolve interpolations.")
        ] = False,
        multirun: Annotated[
            bool,
            typer.Option(
                "--multirun",
                "-m",
                help="Sweep: one job per combination, via Hydra's "
                "launcher (hydra/launcher=basic|joblib|submitit_local|submitit_slurm).",
            ),
        ] = False,
        config_dir: Annotated[
            list[Path] | None,
            typer.Option(
                "--config-dir",
                show_default=False,
                metavar="DIR",
                help="A folder of your own config yamls laid out like conf/ (path/x.yaml, "
                "robot/y.yaml, ...), searched after the packaged ones; repeatable. Same as "
                "hydra.searchpath=[file://DIR].",
            ),
        ] = None,
    ) -> None:
        code = run_stage(
            spec, [*(overrides or []), *ctx.args], cfg, resolve, multirun, config_dirs=config_dir
        )
        if code:
            raise typer.Exit(code)

    command.__doc__ = help
    setattr(command, STAGE_ATTR, spec)
    return spec
