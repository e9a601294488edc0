"""Gathering track runs for ``compare``: by id, by a sweep's output folder, or the latest
run per controller × path × backend.

A run is loaded from its artifact only (``manifest.json``, ``metrics.json``,
``config.yaml``, verified against the manifest's checksums).

**Sweep folders.** Hydra writes every job's composed config to
``<sweep_dir>/<job>/.hydra/config.yaml``; the ``track`` stage stores that same config,
resolved, as the run's ``config.yaml``. A job's run is therefore the run in the job's
store (``paths.root`` of the job config) whose ``config.yaml`` equals the job's resolved
config (``paths`` aside: a store copied or mounted elsewhere keeps its runs). If several
runs match (``model=latest`` resolved to different models over time) the one created
first after the job started is taken, else the newest one before (a
reused run). A job without a matching run (it failed, or is still running) gives a
warning naming it.

**Controller variants.** A run's controller key is its kind (``primary``, ``himpc``,
``pinv``) plus ``+<feedback>`` when its resolved config sets ``controller.feedback`` to
anything but ``none`` (a missing key is ``none``), e.g. ``himpc+tip``: a variant is its
own controller in every table, figure and selection, never mixed with the plain kind.

**Backend rejections.** A run whose tracking commands were more than half rejected by the
backend (``MOSTLY_REJECTED``) is flagged in every table and excluded from the trends.

**Bad runs.** A run that fails to load (missing or corrupted file, unparsable JSON) is
an error when it is the only one (or named explicitly with ``runs=[...]`` and
``strict=true``); among several runs it is skipped with a warning naming it and the
tables are built from the rest. Runs of different robots are always an error.
"""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from himpc_cli.errors import UserError
from himpc_cli.store import ArtifactStore, canonical_json
from himpc_cli.store.lineage import check_use

KIND = "runs"
ROLE_LABELS = {
    "circle": "Circle",
    "square": "Square",
    "circle10": "10 mm circle",
    "other": "Other path",
}
CONTROL_LABELS = {"himpc": "Hi-MPC", "primary": "MPC 1", "pinv": "Pseudo-inverse"}
FEEDBACK_LABELS = {"tip": "tip feedback"}
MOSTLY_REJECTED = 0.5
"""A run with more than this fraction of its tracking commands rejected is not a result."""


def controller_key(kind: str, feedback: Any) -> str:
    """``kind`` or ``kind+feedback`` (``feedback`` None or ``none``: the plain kind)."""
    fb = "none" if feedback is None else str(feedback)
    return kind if fb == "none" else f"{kind}+{fb}"


def controller_label(key: str) -> str:
    """Display name of a controller key, e.g. ``himpc+tip`` → ``Hi-MPC + tip feedback``."""
    kind, _, fb = key.partition("+")
    label = CONTROL_LABELS.get(kind, kind)
    return f"{label} + {FEEDBACK_LABELS.get(fb, fb + ' feedback')}" if fb else label


@dataclass
class RunInfo:
    """One verified run artifact."""

    run_id: str
    folder: Path
    manifest: dict[str, Any]
    metrics: dict[str, Any]
    config: dict[str, Any]
    warnings: list[str] = field(default_factory=list)

    @property
    def controller(self) -> str:
        return str(self.metrics.get("controller", self.manifest.get("controller", "?")))

    @property
    def feedback(self) -> str:
        """``controller.feedback`` of the resolved config (else the manifest's; ``none``)."""
        value = (self.config.get("controller") or {}).get("feedback")
        if value is None:
            value = (((self.manifest.get("config") or {}).get("controller")) or {}).get("feedback")
        return "none" if value is None else str(value)

    @property
    def key(self) -> str:
        """Controller key: the kind, plus ``+<feedback>`` for a feedback variant."""
        return controller_key(self.controller, self.feedback)

    @property
    def label(self) -> str:
        """Display name of the controller key."""
        return controller_label(self.key)

    @property
    def n_commands(self) -> int:
        """Tracking commands sent (one per tracking step)."""
        return int(self.metrics.get("n_steps") or 0)

    @property
    def n_rejected(self) -> int | None:
        """Tracking commands the backend rejected (None: not recorded)."""
        value = self.metrics.get("rejected_track_commands")
        if value is None and self.metrics.get("n_approach_steps") == 0:
            value = self.metrics.get("rejected_commands")
        return None if value is None else int(value)

    @property
    def mostly_rejected(self) -> bool:
        """More than ``MOSTLY_REJECTED`` of the tracking commands rejected (an old run
        recording only the count over approach and tracking is judged by that)."""
        n = self.n_rejected
        total = self.n_commands
        if n is None:
            n = int(self.metrics.get("rejected_commands") or 0)
            total += int(self.metrics.get("n_approach_steps") or 0)
        return total == 0 or n > MOSTLY_REJECTED * total

    def flags(self) -> list[str]:
        """What a reader of a table must know about the run (empty: nothing)."""
        out = []
        n = self.n_rejected
        if n is None:
            n_all = int(self.metrics.get("rejected_commands") or 0)
            if n_all:
                total = self.n_commands + int(self.metrics.get("n_approach_steps") or 0)
                out.append(f"rejected {n_all} of {total} commands")
        elif n:
            out.append(f"rejected {n} of {self.n_commands} commands")
        if self.n_commands == 0:
            out.append("no tracking step")
        fault = self.metrics.get("fault") or self.manifest.get("fault")
        if fault:
            out.append(f"stopped by a fault at step {fault.get('step')}: {fault.get('kind')}")
        elif not self.metrics.get("completed", True):
            out.append("stopped at the cap")
        for key, what in (("true", "the simulated tool's"), ("learned", "the learned model's")):
            miss = self.metrics.get(f"{key}_reach_first_miss_s")
            if miss is not None:
                gap = self.metrics.get(f"{key}_reach_gap_max_mm", float("nan"))
                out.append(f"path beyond {what} reach from τ = {miss:.1f} s (up to {gap:.1f} mm)")
        fallbacks = self.metrics.get("fallbacks")
        if fallbacks:
            out.append(f"{fallbacks} fallback steps")
        if "any_violation" not in self.metrics:
            out.append("bounds unknown")
        return out

    @property
    def path(self) -> dict[str, Any]:
        return dict(self.manifest.get("path") or self.config.get("path") or {})

    @property
    def role(self) -> str:
        return path_role(self.path)

    @property
    def robot(self) -> str:
        return str((self.manifest.get("robot") or {}).get("name", "unknown"))

    @property
    def model(self) -> str:
        return str((self.manifest.get("lineage") or {}).get("model", "unknown"))

    @property
    def dataset(self) -> str:
        return str((self.manifest.get("lineage") or {}).get("dataset", "unknown"))

    @property
    def created(self) -> str:
        return str(self.manifest.get("created", ""))

    @property
    def path_key(self) -> str:
        return canonical_json(self.path).decode()

    def path_label(self) -> str:
        from himpc_cli.control.shapes import describe_path

        p = self.path
        start = str(p.get("start", "?"))
        home = self.metrics.get("home_posture")
        if start == "home" and home and any(float(v) != 0.0 for v in home):
            start += " rolled to θ = (" + ", ".join(f"{float(v):.3g}" for v in home) + ") rad"
        return f"{describe_path(p)}, T = {float(p.get('duration', 0.0)):g} s, from {start}"


def path_role(path: dict[str, Any]) -> str:
    """Which paper experiment a path stands for: ``square`` (Table II), ``circle10`` (a
    circle started from home: the Fig. 4 test), ``circle`` (Table II), or ``other`` for a
    shape the paper has not (polygon, lemniscate, waypoints: a table of their own)."""
    if path.get("shape", "circle") not in ("circle", "square"):
        return "other"
    if path.get("shape") == "square":
        return "square"
    if path.get("shape") == "circle" and path.get("start") == "home":
        return "circle10"
    return "circle"


def load_run(store: ArtifactStore, ref: str) -> RunInfo:
    """Resolve ``ref`` (id, prefix, ``latest``), verify the artifact and read it."""
    run_id = store.resolve(KIND, ref)
    manifest = store.verify(KIND, run_id)
    check_use(store, KIND, manifest)
    folder = store.path(KIND, run_id)
    for name in ("metrics.json", "config.yaml", "log.mcap"):
        if name not in manifest.get("files", {}):
            raise UserError(f"run {run_id}: {name} missing from its manifest (not a track run?)")
    try:
        metrics = json.loads(store.read_file(KIND, run_id, "metrics.json", manifest))
        config = yaml.safe_load(store.read_file(KIND, run_id, "config.yaml", manifest)) or {}
    except (OSError, ValueError, yaml.YAMLError) as exc:
        raise UserError(
            f"run {run_id}: unreadable metrics.json/config.yaml: {str(exc).splitlines()[0]}"
        ) from None
    for key in ("controller", "err_mean_mm", "err_max_mm", "vel_max", "tau_max"):
        if key not in metrics:
            raise UserError(f"run {run_id}: metrics.json has no '{key}'")
    return RunInfo(run_id, folder, manifest, metrics, config)


def _load_many(
    store: ArtifactStore, refs: Iterable[str], warnings: list[str], strict: bool
) -> list[RunInfo]:
    refs = list(refs)
    runs, errors = [], []
    for ref in refs:
        try:
            runs.append(load_run(store, ref))
        except UserError as exc:
            errors.append(f"run {ref}: {exc}" if ref not in str(exc) else str(exc))
    if errors and (strict or not runs):
        raise UserError(
            errors[0] + (f" (and {len(errors) - 1} more bad runs)" if len(errors) > 1 else "")
        )
    warnings += [f"skipped: {e}" for e in errors]
    return runs


def gather_ids(
    store: ArtifactStore, refs: list[str], warnings: list[str], strict: bool = False
) -> list[RunInfo]:
    """The runs named by ``refs`` (ids, prefixes)."""
    return _load_many(store, refs, warnings, strict)


def gather_latest(
    store: ArtifactStore, warnings: list[str], model: str | None = None
) -> list[RunInfo]:
    """The newest run per controller key (kind and feedback variant) × path × backend, of
    one model: ``model`` if given, else the model of the newest run in the store."""
    manifests = store.list(KIND)
    broken = [m for m in manifests if "error" in m]
    warnings += [f"skipped: run {m['id']}: {m['error']}" for m in broken]
    manifests = [m for m in manifests if "error" not in m]
    if not manifests:
        raise UserError(
            f"no runs in {store.kind_dir(KIND)}: run `himpc track` first "
            "(or pass runs=[...] or sweep_dir=...)"
        )
    if model is None:
        model = (manifests[-1].get("lineage") or {}).get("model")
    else:
        model = store.resolve("models", model)
    mine = [m for m in manifests if (m.get("lineage") or {}).get("model") == model]
    if not mine:
        raise UserError(f"no runs of model {model} in {store.kind_dir(KIND)}")
    latest: dict[tuple[str, str, str], str] = {}
    for m in mine:  # oldest first: later ones win
        cfg = m.get("config") or {}
        feedback = (cfg.get("controller") or {}).get("feedback")
        key = (
            controller_key(str(m.get("controller")), feedback),
            canonical_json(m.get("path") or {}).decode(),
            canonical_json(cfg.get("backend") or {}).decode(),
        )
        latest[key] = str(m["id"])
    return _load_many(store, latest.values(), warnings, strict=False)


def _resolved_job_config(path: Path) -> dict[str, Any] | None:
    import himpc_cli.config.schema  # noqa: F401  (registers the config resolvers)

    try:
        cfg = OmegaConf.load(path)
        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    except (OSError, OmegaConfBaseException, yaml.YAMLError, ValueError):
        return None


def _parse_created(text: str) -> float:
    try:
        return (
            dt.datetime.strptime(text, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=dt.UTC).timestamp()
        )
    except ValueError:
        return 0.0


def _comparable(config: Any) -> Any:
    """``config`` without its ``paths`` (a store copied elsewhere keeps its runs) and with
    its ``path`` reduced to the keys the shape uses, so a run stored before the path group
    grew keys (polygon, waypoints) still matches its job config."""
    if not isinstance(config, dict):
        return config
    config = {k: v for k, v in config.items() if k != "paths"}
    if not isinstance(config.get("path"), dict):
        return config
    from himpc_cli.control.shapes import normalise_path

    return {**config, "path": normalise_path(config["path"])}


def find_run_for_config(
    store: ArtifactStore, config: dict[str, Any], started: float | None = None
) -> str | None:
    """The id of the run whose stored ``config.yaml`` equals ``config`` (resolved), see
    the module docstring for the choice among several."""
    target = canonical_json(_comparable(config))
    matches = []
    for m in store.list(KIND):
        if "error" in m:
            continue
        try:
            stored = yaml.safe_load(store.read_file(KIND, str(m["id"]), "config.yaml", m))
        except (UserError, yaml.YAMLError):
            continue
        try:
            if canonical_json(_comparable(stored)) == target:
                matches.append((_parse_created(str(m.get("created", ""))), str(m["id"])))
        except ValueError:
            continue
    if not matches:
        return None
    matches.sort()
    if started is not None:
        after = [m for m in matches if m[0] >= started - 1.0]
        if after:
            return after[0][1]
    return matches[-1][1]


def job_dirs(sweep_dir: Path) -> list[Path]:
    """Job folders under a sweep folder: every folder holding ``.hydra/config.yaml``."""
    found = {p.parent.parent for p in sweep_dir.rglob(".hydra/config.yaml")}
    return sorted(
        found, key=lambda p: (len(p.parts), [int(s) if s.isdigit() else s for s in p.parts])
    )


def gather_sweep(sweep_dir: Path, warnings: list[str]) -> tuple[list[RunInfo], ArtifactStore]:
    """The runs of a ``himpc track -m ...`` sweep folder (see the module docstring)."""
    sweep_dir = Path(sweep_dir).expanduser()
    if not sweep_dir.is_dir():
        raise UserError(f"sweep_dir {sweep_dir}: no such folder")
    jobs = job_dirs(sweep_dir)
    if not jobs:
        raise UserError(
            f"sweep_dir {sweep_dir}: no Hydra job folders (no */.hydra/config.yaml)"
            " — is this the output folder of a `himpc track -m ...` sweep?"
        )
    stores: dict[str, ArtifactStore] = {}
    found: list[tuple[ArtifactStore, str]] = []
    for job in jobs:
        name = job.relative_to(sweep_dir).as_posix() or "."
        cfg = _resolved_job_config(job / ".hydra" / "config.yaml")
        if cfg is None or "controller" not in cfg or "path" not in cfg:
            warnings.append(f"skipped: job {name}: not a track job (or unreadable config)")
            continue
        root = str((cfg.get("paths") or {}).get("root", ""))
        store = stores.setdefault(root, ArtifactStore(root))
        overrides = job / ".hydra" / "overrides.yaml"
        label = name
        if overrides.is_file():
            try:
                label = f"{name} ({' '.join(yaml.safe_load(overrides.read_text()) or [])})"
            except yaml.YAMLError:
                pass
        started = (job / ".hydra" / "config.yaml").stat().st_mtime
        run_id = find_run_for_config(store, cfg, started)
        if run_id is None:
            warnings.append(
                f"skipped: job {label}: no run artifact for its config in "
                f"{store.kind_dir(KIND)} (the job failed or is still running)"
            )
            continue
        found.append((store, run_id))
    if not found:
        raise UserError(
            f"sweep_dir {sweep_dir}: none of its {len(jobs)} jobs has a run "
            "artifact (did the jobs fail?)"
        )
    if len(stores) > 1:
        raise UserError(
            f"sweep_dir {sweep_dir}: jobs use different stores "
            f"({', '.join(sorted(stores))}); compare the runs of one store"
        )
    store = found[0][0]
    runs = _load_many(store, dict.fromkeys(r for _, r in found), warnings, strict=False)
    return runs, store


def check_runs(runs: list[RunInfo]) -> None:
    """One robot across all runs (UserError otherwise)."""
    robots: dict[str, list[str]] = {}
    for run in runs:
        robots.setdefault(run.robot, []).append(run.run_id)
    if len(robots) > 1:
        parts = "; ".join(
            f"{robot}: {', '.join(ids[:3])}{' …' if len(ids) > 3 else ''}"
            for robot, ids in sorted(robots.items())
        )
        raise UserError(f"runs of different robots ({parts}); compare runs of one robot")
