"""Validation of every key (issue 30, item 5): each stage's composed default config is
walked field by field through its dataclass schemas; every key is given wrong values
built from its type and its declared constraint (``config/constraints.py``: a choice
that does not exist, a number outside the range, a list of the wrong length, nan, a
string into a number or a bool), and the validation the CLI runs before any work must
reject each with a one-line error naming the key. Keys that admit no wrong value (free
names, paths, override lists) are listed below with the reason; a new key that is
neither constrained nor listed fails ``test_every_key_is_constrained_or_listed``.

A sample goes end to end through the CLI: exit 2, one ``error:`` line, nothing stored.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import re
import types
import typing
from pathlib import Path
from typing import Any

import pytest
from cli_helpers import assert_user_error, himpc
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from himpc_cli.config.constraints import Constraint, constraint_of
from himpc_cli.config.schema import EXTRA_GROUP_SCHEMAS, STAGE_SCHEMAS
from himpc_cli.config.sources import CONF_DIR
from himpc_cli.errors import UserError
from himpc_cli.hydra_bridge import check_job_config, compose_config, describe_config_error

STAGE_ARGS: dict[str, list[str]] = {"import_data": ["file=samples.csv"]}
"""Overrides a stage needs to validate at all (its mandatory ``???`` keys)."""

FREE: dict[str, str] = {
    # free strings: names, ids, paths, file names, column names, regexes checked as such
    "PathsConfig.root": "a directory path",
    "RobotConfig.name": "a name recorded in the artifacts",
    "RobotConfig.motor_names": "names (their count is checked: at least one)",
    "RobotConfig.joint_names": "names; the per-joint lists are checked against their count",
    "TrainBNNStageConfig.dataset": "an artifact id, prefix or latest (looked up in the store)",
    "EvaluateModelStageConfig.model": "an artifact id, prefix or latest",
    "EvaluateModelStageConfig.dataset": "an artifact id, prefix, latest or null",
    "EvaluateModelStageConfig.runs": "run ids (blank ones are rejected)",
    "TrackStageConfig.model": "an artifact id, prefix or latest",
    "ControllerConfig.compile_flags": "C compiler flags (a bad flag fails the build, one line)",
    "CompareStageConfig.runs": "run ids or prefixes (looked up in the store)",
    "CompareStageConfig.sweep_dir": "a folder path",
    "CompareStageConfig.model": "an artifact id or null",
    "ReproduceStageConfig.results_dir": "a folder path",
    "ExperimentConfig.name": "the study's name (a folder name)",
    "ExperimentConfig.collect": "override strings, each composed and validated as the stage",
    "ExperimentConfig.train_bnn": "override strings (composed and validated as the stage)",
    "ExperimentConfig.evaluate_model": "override strings (composed and validated)",
    "ExperimentConfig.track": "override strings (composed and validated)",
    "ExperimentConfig.controllers": "options of the controller group (--config-dir adds own)",
    "ExperimentConfig.tracks": "options of the path group (--config-dir adds own)",
    "ExperimentConfig.path_overrides": "a dict of override lists per path option",
    "ExperimentConfig.controller_overrides": "a dict of override lists per path and controller",
    "ExperimentConfig.variants": "a dict of override lists per variant (composed and validated)",
    "ExperimentConfig.variant_controllers": "controller options per variant (names checked)",
    "ExperimentConfig.only_variants": "names of experiment.variants (checked against them)",
    "ImportStageConfig.file": "a file path (read when the stage runs)",
    "ImportStageConfig.robot_name": "a name recorded in the dataset",
    "ImportStageConfig.motor_names": "names of the actuators",
    "ImportStageConfig.test_patterns": "values of the pattern column of the file",
    "ImportColumns.motors": "column names of the user's file (checked against its header)",
    "ImportColumns.motor_velocities": "column names of the file",
    "ImportColumns.tip": "column names of the file",
    "ImportColumns.torques": "column names of the file",
    "ImportColumns.approx_tip": "column names of the file",
    "ImportColumns.time": "a column name of the file",
    "ImportColumns.pattern": "a column name of the file",
    "ImportColumns.split": "a column name of the file",
    "NetworkGroupConfig.inputs": "regular expressions (each compiled by the validator)",
    "NetworkGroupConfig.targets": "regular expressions (compiled by the validator)",
    "NetworkGroupConfig.baseline": "regular expressions (compiled by the validator)",
    "NetworkGroupConfig.noise_key": "a key of the dataset manifest's noise table",
    "PathConfig.file": "a CSV file path (read and checked by the validator for waypoints)",
    "CoverCollectionConfig.paths": "options of the path group (--config-dir adds own)",
    "GuideConfig.run": "a run id, prefix or latest (looked up in the store)",
    "BusConfig.interface": "a python-can interface name (python-can's list grows)",
    "BusConfig.channel": "a channel of that interface",
    "BusConfig.options": "keyword arguments of the python-can interface",
    "TrackerConfig.port": "a serial port name or empty",
    "HardwareBackendConfig.log_dir": "a folder path or null",
}
"""``Class.field`` -> why the key has no wrong value (beyond its type)."""

ANY_FINITE: dict[str, str] = {
    "RobotConfig.dh_alpha": "an angle: any finite value",
    "RobotConfig.dh_theta_offset": "an angle: any finite value",
    "RobotConfig.link_length_errors": "signed; a resulting length <= 0 is checked",
    "RobotConfig.gravity": "a vector: any finite value",
    "CollectionConfig.center": "a point: any finite value",
    "PathConfig.center": "a point: any finite value",
    "PathConfig.z": "a height: any finite value",
    "PathConfig.start_angle": "an angle: any finite value",
    "PathConfig.rise": "a signed climb: any finite value",
    "PathConfig.vertices": "points, any finite value (a polygon's are checked by its shape)",
    "NetworkGroupConfig.rho_init": "ρ of softplus(ρ): any finite value",
    "TrackerConfig.base_from_reference": "a transform: any finite value",
    "TrackerConfig.volume_min": "a corner: any finite value",
    "TrackerConfig.volume_max": "a corner: any finite value",
}
"""``Class.field`` of numbers whose only constraint (beyond a length) is being finite."""

NOT_A_CHOICE = "not_a_choice"


def _group_variants() -> dict[type, str]:
    """Schema subclass -> ``group=option`` selecting it (its yaml's first default)."""
    variants: dict[type, str] = {}
    for (group, name), schema in EXTRA_GROUP_SCHEMAS.items():
        for path in sorted((CONF_DIR / group).glob("*.yaml")):
            defaults = (OmegaConf.load(path).get("defaults") or [None])[0]
            if defaults == name:
                variants[schema] = f"{group}={path.stem}"
                break
    return variants


def stage_variants(stage: str) -> list[list[str]]:
    """The default config of ``stage`` and one per extra schema of its groups."""
    hints = typing.get_type_hints(STAGE_SCHEMAS[stage])
    out = [list(STAGE_ARGS.get(stage, []))]
    for schema, option in _group_variants().items():
        group = option.split("=")[0]
        if isinstance(hints.get(group), type) and issubclass(schema, hints[group]):
            out.append([*STAGE_ARGS.get(stage, []), option])
    return out


def _strip_optional(hint: Any) -> Any:
    """``X`` of ``X | None``; other types unchanged."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return hint


def _leaf_type(hint: Any) -> tuple[Any, int]:
    """(entry type, list depth) of a field type."""
    hint, depth = _strip_optional(hint), 0
    while typing.get_origin(hint) is list:
        hint, depth = typing.get_args(hint)[0], depth + 1
    return hint, depth


@dataclasses.dataclass
class Key:
    """One leaf key of a composed stage config."""

    path: str
    owner: type
    field: dataclasses.Field
    hint: Any
    value: Any

    @property
    def name(self) -> str:
        """``Class.field`` of the class that declares the field (a subclass option's
        inherited fields keep their base class's name)."""
        owner = next(
            c
            for c in reversed(self.owner.__mro__)
            if self.field.name in getattr(c, "__annotations__", {})
        )
        return f"{owner.__name__}.{self.field.name}"


def walk(node: DictConfig, prefix: str = "") -> list[Key]:
    """Every leaf key of ``node`` by its dataclass schema (the node's own type, so a
    subclass option's fields too), recursively."""
    schema = OmegaConf.get_type(node)
    hints = typing.get_type_hints(schema)
    plain = OmegaConf.to_container(node, resolve=True)
    keys: list[Key] = []
    for f in dataclasses.fields(schema):
        path = f"{prefix}{f.name}"
        child = node._get_node(f.name)
        if isinstance(child, DictConfig) and dataclasses.is_dataclass(OmegaConf.get_type(child)):
            keys.extend(walk(child, f"{path}."))
        else:
            keys.append(Key(path, schema, f, hints[f.name], plain[f.name]))
    return keys


def _below(c: Constraint) -> float | None:
    if c.gt is not None:
        return c.gt
    return None if c.ge is None else c.ge - max(1.0, abs(c.ge))


def _above(c: Constraint) -> float | None:
    if c.lt is not None:
        return c.lt
    return None if c.le is None else c.le + max(1.0, abs(c.le))


def _with_entry(key: Key, entry: Any, depth: int) -> Any:
    """The key's value with its first (innermost) entry replaced by ``entry``."""
    if depth == 0:
        return entry
    current = copy.deepcopy(key.value) or []
    if not current:
        value: Any = entry
        for _ in range(depth):
            value = [value]
        return value
    inner = current
    for _ in range(depth - 1):
        if not inner[0]:
            inner[0] = [entry]
            return current
        inner = inner[0]
    inner[0] = entry
    return current


def wrong_values(key: Key) -> list[tuple[str, Any]]:
    """(what, value) of every wrong value for ``key``: from its constraint, and a type
    error for numbers and bools; [] if it has none."""
    c = constraint_of(key.field)
    leaf, depth = _leaf_type(key.hint)
    out: list[tuple[str, Any]] = []
    if leaf is bool:
        return [("not a bool", "maybe")]
    if leaf in (int, float):
        out.append(("not a number", _with_entry(key, "abc", depth)))
    if c is not None and c.choices is not None:
        bad: Any = NOT_A_CHOICE if leaf is str else max(c.choices) + 1
        out.append(("not a choice", _with_entry(key, bad, depth)))
    if c is not None and leaf in (int, float, Any):
        for what, bound in (("below the range", _below(c)), ("above the range", _above(c))):
            if bound is not None:
                bad = (
                    int(math.floor(bound))
                    if leaf is int and what.startswith("below")
                    else int(math.ceil(bound))
                    if leaf is int
                    else float(bound)
                )
                out.append((what, _with_entry(key, bad, depth)))
    if leaf in (float, Any):
        out.append(("not finite", _with_entry(key, float("nan"), depth)))
    if c is not None and depth >= 1:
        current = list(key.value or [])
        filler = current[-1] if current else (0 if leaf is int else 1.0)
        if c.lengths is not None:
            n = max(c.lengths) + 1
            out.append(("wrong length", (current * n + [filler] * n)[:n]))
        if c.min_length is not None and c.min_length >= 1:
            out.append(("too short", []))
        if c.same_length_as is not None:
            out.append(("wrong length", [*current, filler]))
    return out


def rejection(job: DictConfig, path: str, value: Any, restore: Any) -> str | None:
    """The one-line message the validation gives for ``path=value`` (None: accepted);
    ``job`` is set back to ``restore`` at ``path`` afterwards."""
    try:
        OmegaConf.update(job, path, value, merge=False)
        check_job_config(job)
    except OmegaConfBaseException as exc:  # a type error: as at composition
        return describe_config_error(exc)
    except UserError as exc:
        return str(exc)
    finally:
        OmegaConf.update(job, path, restore, merge=False)
    return None


def _names_key(message: str, path: str) -> bool:
    return re.match(rf"{re.escape(path)}(\[\d+\])*:", message) is not None


@functools.cache
def _composed_cached(stage: str, variant: tuple[str, ...]) -> DictConfig:
    return compose_config(stage, list(variant), with_hydra=False)


def _composed(stage: str, variant: list[str]) -> DictConfig:
    """The composed job config (cached: the tests set keys and set them back)."""
    return _composed_cached(stage, tuple(variant))


_TESTED: set[tuple[str, int]] = set()
"""(key path, id of the dataclass field) already given its wrong values in this session: a schema
subtree shared by several stages (``paths``, ``robot`` and ``backend`` of collect and
emulate, ...) is checked in the first stage that has it (the same validation code)."""


@pytest.mark.parametrize("stage", sorted(STAGE_SCHEMAS))
def test_every_key_rejects_wrong_values(stage: str) -> None:
    """Each key of each stage (and of each extra group schema it takes) rejects each
    of its wrong values with one line naming it; the defaults pass."""
    failures: list[str] = []
    checked = walked = 0
    for variant in stage_variants(stage):
        job = _composed(stage, variant)
        check_job_config(job)  # the defaults pass
        for key in walk(job):
            walked += 1
            if (key.path, id(key.field)) in _TESTED:
                continue  # given its wrong values in an earlier stage (guide holds track's keys)
            _TESTED.add((key.path, id(key.field)))
            for what, value in wrong_values(key):
                checked += 1
                message = rejection(job, key.path, value, key.value)
                if message is None:
                    failures.append(f"{variant} {key.path}={value!r} ({what}): accepted")
                elif "\n" in message or not _names_key(message, key.path):
                    failures.append(f"{variant} {key.path}={value!r} ({what}): {message!r}")
    assert walked > 0 and len(_TESTED) > 0
    assert not failures, "\n".join(failures)


@pytest.mark.parametrize("stage", sorted(STAGE_SCHEMAS))
def test_every_key_is_constrained_or_listed(stage: str) -> None:
    """A key without a wrong value is listed in FREE with a reason, a number without a
    declared range in ANY_FINITE: a new key must declare its constraint or be listed."""
    problems = []
    for variant in stage_variants(stage):
        for key in walk(_composed(stage, variant)):
            leaf, _ = _leaf_type(key.hint)
            c = constraint_of(key.field)
            has_range = c is not None and any(
                v is not None for v in (c.choices, c.ge, c.gt, c.le, c.lt)
            )
            if not wrong_values(key) and key.name not in FREE:
                problems.append(
                    f"{key.path} ({key.name}): no wrong value; declare its "
                    "choices (config/constraints.py) or list it in FREE"
                )
            if leaf in (int, float, Any) and not has_range and key.name not in ANY_FINITE:
                problems.append(
                    f"{key.path} ({key.name}): a number without a declared "
                    "range; declare it or list it in ANY_FINITE"
                )
    assert not problems, "\n".join(dict.fromkeys(problems))


def test_listed_keys_exist() -> None:
    """FREE and ANY_FINITE name existing fields, each without a declared choice/range."""
    seen = {
        key.name: key
        for stage in STAGE_SCHEMAS
        for variant in stage_variants(stage)
        for key in walk(_composed(stage, variant))
    }
    for name in (*FREE, *ANY_FINITE):
        assert name in seen, name
    for name in FREE:
        c = constraint_of(seen[name].field)
        assert c is None or c.choices is None, name


def test_declared_choices_match_the_code() -> None:
    """The choices declared in the schemas are the ones the code implements."""
    from himpc_cli.config import validate
    from himpc_cli.control.config import MPCWeights, PathConfig, SolverConfig
    from himpc_cli.control.shapes import INTERPOLATIONS, SHAPES, SIDE_TIMINGS
    from himpc_cli.control.units import LENGTH_UNITS

    def choices(cls: type, name: str) -> tuple:
        field = next(f for f in dataclasses.fields(cls) if f.name == name)
        return constraint_of(field).choices

    assert choices(PathConfig, "shape") == SHAPES
    assert choices(PathConfig, "interpolation") == INTERPOLATIONS
    assert choices(PathConfig, "side_timing") == SIDE_TIMINGS
    assert choices(MPCWeights, "length_unit") == tuple(LENGTH_UNITS)
    assert choices(SolverConfig, "method") == validate.KNOWN_SOLVERS
    assert choices(SolverConfig, "qp_solver") == validate.KNOWN_QP_SOLVERS


def test_globalisation_filter_is_rejected() -> None:
    """The issue's case: a typo in the secondary's globalisation fails validation."""
    job = _composed("track", [])
    message = rejection(job, "controller.secondary.solver.globalisation", "filter", "trust_region")
    assert message is not None
    assert message.startswith(
        "controller.secondary.solver.globalisation: must be one of "
        "line_search, trust_region, got 'filter'"
    ), message


CLI_SAMPLE = [
    (
        "track",
        ["controller.secondary.solver.globalisation=filter"],
        "controller.secondary.solver.globalisation",
    ),
    (
        "track",
        ["controller.secondary.solver.trust_radius=0"],
        "controller.secondary.solver.trust_radius",
    ),
    (
        "track",
        ["controller.secondary.solver.trust_radius_min=abc"],
        "controller.secondary.solver.trust_radius_min",
    ),
    (
        "track",
        ["controller.primary.solver.line_search_steps=-1"],
        "controller.primary.solver.line_search_steps",
    ),
    (
        "track",
        ["controller.secondary.linearisation_passes=-2"],
        "controller.secondary.linearisation_passes",
    ),
    ("track", ["path.interpolation=spline"], "path.interpolation"),
    ("track", ["run.motor_limit_strict=maybe"], "run.motor_limit_strict"),
    ("collect", ["robot.motor_torque_bounds=[10,10,10,10]"], "robot.motor_torque_bounds"),
    (
        "collect",
        ["collection=cover", "collection.excitation_ramp=0.7"],
        "collection.excitation_ramp",
    ),
    ("train-bnn", ["bnn.laplace.rank_tolerance=-1"], "bnn.laplace.rank_tolerance"),
    ("evaluate-model", ["gp.groups=[kinematics]"], "gp.groups"),
    ("reproduce", ["experiment.seeds=[0,-1]"], "experiment.seeds"),
    ("import-data", ["file=x.csv", "split=halves"], "split"),
    ("emulate", ["backend=hardware", "backend.drives.mode=ip"], "backend.drives.mode"),
]


@pytest.mark.parametrize(
    ("command", "overrides", "key"), CLI_SAMPLE, ids=[s[2] for s in CLI_SAMPLE]
)
def test_cli_rejects_before_any_work(
    tmp_path: Path, command: str, overrides: list[str], key: str
) -> None:
    """End to end: exit 2, one line naming the key, nothing stored under paths.root."""
    root = tmp_path / "store"
    result = himpc(command, *overrides, f"paths.root={root}")
    assert_user_error(result, key)
    assert not root.exists() or not any(root.iterdir()), sorted(root.rglob("*"))
