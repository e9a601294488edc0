"""Typed schemas of every stage's config, registered in Hydra's ConfigStore.

Pattern (Hydra docs, "Structured Configs as schemas"): each group yaml under ``conf/``
starts with ``defaults: [<group>_schema, _self_]`` so Hydra validates its values against
the dataclass stored here as ``<group>/<group>_schema``; each stage's primary config
starts with ``<stage>_schema`` (the stage dataclass) so unknown keys and wrong types
anywhere are rejected at composition time.

``paths.root`` defaults to ``${himpc_default_root:}``: ``$HIMPC_ROOT`` or ``./data`` in the
working directory (``config/sources.py``, which also locates the config tree and registers
``himpc_conf_dir``, the config directory itself: ``path.file`` of the shipped
``conf/path/waypoints.yaml`` uses it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore

from himpc_cli.backends.config import DartBackendConfig, DartRealBackendConfig, NoiseConfig
from himpc_cli.bnn.own_data_config import OwnDataSettings
from himpc_cli.bnn.stage_config import POSTERIORS, BNNConfig
from himpc_cli.config.collection import (
    CirclesXYCollectionConfig,
    CollectionConfig,
    CoverCollectionConfig,
)
from himpc_cli.config.constraints import checked
from himpc_cli.config.guide import GuideConfig
from himpc_cli.config.import_data import SPLITS, ImportColumns, ImportNoise, ImportUnits
from himpc_cli.config.sources import CONF_DIR  # noqa: F401  (re-exported; registers resolver)
from himpc_cli.control.config import PathConfig
from himpc_cli.evaluation.config import (
    PAPER_TESTS,
    GPBaselineConfig,
    HeldoutConfig,
    SelfMotionConfig,
    TargetsConfig,
)
from himpc_cli.evaluation.mlp_ensemble import MLPEnsembleConfig
from himpc_cli.hardware.config import HardwareBackendConfig
from himpc_cli.robot.config import IKSettings, RobotConfig
from himpc_cli.tracking.config import ControllerConfig, TrackSettings


@dataclass
class PathsConfig:
    """Where artifacts and Hydra run records go (group ``paths``)."""

    root: str = "${himpc_default_root:}"
    """Root of the artifact store: ``<root>/datasets/<id>/``, later ``models/`` and
    ``runs/``; Hydra run records under ``<root>/hydra/``, multirun sweeps under
    ``<root>/sweeps/``. Relative paths are relative to the working directory.
    Default: ``$HIMPC_ROOT`` if set, else ``./data`` in the working directory (absolute
    once resolved). On a cluster, a folder every node sees."""


@dataclass
class CollectStageConfig:
    """Config of ``himpc collect``: drive the simulated robot along the training circles
    and store the samples as a dataset (paper IV-A-1)."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    """The robot (group ``robot``): geometry, transmission, motor bounds."""
    backend: DartBackendConfig = field(default_factory=DartBackendConfig)
    """The backend that executes the commands (group ``backend``)."""
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    """Measurement noise added to the recorded tip positions and torques (group ``noise``)."""
    collection: CollectionConfig = field(default_factory=CollectionConfig)
    """The commanded trajectories and sampling (group ``collection``)."""
    ik: IKSettings = field(default_factory=IKSettings)
    """Inverse-kinematics settings used to compute the motor commands."""
    paths: PathsConfig = field(default_factory=PathsConfig)
    """Where the dataset is written (group ``paths``); not part of the dataset id."""
    seed: int = checked(0, ge=0)
    """Seed of the measurement noise and of the train/test split [-]."""


@dataclass
class TrainBNNStageConfig:
    """Config of ``himpc train-bnn``: fit the kinematic error and dynamic BNNs to a
    dataset's train split (paper II-C, IV-A-1)."""

    bnn: BNNConfig = field(default_factory=BNNConfig)
    """Network groups, architectures and training settings (group ``bnn``)."""
    dataset: str = "latest"
    """Dataset to train on: an id, a unique id prefix, or ``latest``."""
    drop_nonfinite: bool = False
    """Drop rows with NaN/inf in the used columns instead of failing."""
    paths: PathsConfig = field(default_factory=PathsConfig)
    """Artifact store location (group ``paths``); not part of the model id."""
    seed: int = checked(0, ge=0)
    """Seed of initialisation, minibatch order, validation split and Flipout noise [-]."""
    own_data: OwnDataSettings = field(default_factory=OwnDataSettings)
    """Defaults for data imported with ``import-data`` (architecture choice, epochs,
    validation by motion pattern, seeds, σ calibration); part of the model id only where
    they apply (``himpc_cli/bnn/own_data.py``)."""


@dataclass
class EvaluateModelStageConfig:
    """Config of ``himpc evaluate-model``: Table I and calibration of a trained model."""

    model: str = "latest"
    """Model to evaluate: an id, a unique id prefix, or ``latest``."""
    dataset: str | None = None
    """Dataset to evaluate on; ``null`` takes the model's training dataset (lineage)."""
    paper_tests: str = checked("auto", choices=PAPER_TESTS)
    """The paper-specific tests (held-out curve, self-motion): ``auto`` runs them for data
    collected by ``himpc collect`` (the paper's robot) and skips them with a note for
    imported data; ``on`` runs them as ``heldout``/``selfmotion`` say; ``off`` skips them."""
    heldout: HeldoutConfig = field(default_factory=HeldoutConfig)
    """Held-out-curve test: retrain the kinematic group without one collection circle of
    the model's training dataset."""
    selfmotion: SelfMotionConfig = field(default_factory=SelfMotionConfig)
    """Self-motion test: null-space scans of the true kinematics away from the data."""
    runs: list[str] = field(default_factory=list)
    """Closed-loop test: stored track runs (ids, unique prefixes, ``latest``) whose θ and
    true tip the model's σ_P is checked against; empty: no closed-loop test."""
    targets: TargetsConfig = field(default_factory=TargetsConfig)
    """Settings of the calibration targets."""
    gp: GPBaselineConfig = field(default_factory=GPBaselineConfig)
    """ARD Gaussian-process baseline rows beside the BNN's."""
    mlp: MLPEnsembleConfig = field(default_factory=MLPEnsembleConfig)
    """MLP-ensemble baseline rows beside the BNN's (model card)."""
    paths: PathsConfig = field(default_factory=PathsConfig)
    """Artifact store location (group ``paths``)."""


@dataclass
class ImportStageConfig:
    """Config of ``himpc import-data``: read a CSV or Parquet file of logged samples into a
    versioned dataset that ``train-bnn`` and ``evaluate-model`` use unchanged."""

    file: str = "???"
    """The CSV (``.csv``) or Parquet (``.parquet``/``.pq``) file to import (named ``file``,
    not ``path``: ``path`` is the reference-path config group of ``track``)."""
    robot_name: str = "user_robot"
    """Name recorded in the dataset; models refuse data of another robot."""
    motor_names: list[str] = field(default_factory=list)
    """Optional names of the actuators (tables use them); default the column names."""
    columns: ImportColumns = field(default_factory=ImportColumns)
    """Which file column holds what."""
    units: ImportUnits = field(default_factory=ImportUnits)
    """Unit conversion of the file's values to SI."""
    noise: ImportNoise = field(default_factory=ImportNoise)
    """Measurement noise std of the logged tip [m] (scalar or per axis) and torques [N·m]:
    the BNN likelihood variance β⁻¹."""
    split: str = checked("random", choices=SPLITS)
    """Train/test split: ``none`` (every row; ``train-bnn`` trains on all of them,
    ``evaluate-model`` evaluates on all of them), ``random`` (point-wise,
    ``test_fraction``), ``by_trajectory`` (whole motion patterns of ``columns.pattern``:
    ``test_patterns``, or patterns drawn by the seed until ``test_fraction`` of the rows)
    or ``by_column`` (``columns.split`` says ``train``/``test``). Any split needs ≥ 1 test
    and ≥ 2 train rows."""
    test_fraction: float = checked(0.3, ge=0.0, le=1.0)
    """Share of the rows in the test split (``random``; ``by_trajectory`` without
    ``test_patterns``) [-]."""
    test_patterns: list[str] = field(default_factory=list)
    """Values of ``columns.pattern`` that form the test split (``by_trajectory``)."""
    seed: int = checked(0, ge=0)
    """Seed of the train/test split [-]."""
    paths: PathsConfig = field(default_factory=PathsConfig)
    """Artifact store location (group ``paths``)."""


@dataclass
class TrackStageConfig:
    """Config of ``himpc track``: run a controller along a reference path on the backend in
    closed loop and store the run (paper IV-A-2: Table II, Figs. 3-4).

    The robot and the measurement noise of the simulation are NOT configured here: they
    are the ones the model's training data was collected with (model lineage)."""

    controller: ControllerConfig = field(default_factory=ControllerConfig)
    """The controller (group ``controller``: himpc, primary, pinv)."""
    path: PathConfig = field(default_factory=PathConfig)
    """The reference path (group ``path``: circle, square, circle10, polygon, triangle,
    lemniscate, waypoints, or your own yaml in ``conf/path/``)."""
    backend: DartBackendConfig = field(default_factory=DartBackendConfig)
    """The backend that executes the commands (group ``backend``)."""
    model: str = "latest"
    """Trained model (kinematic + dynamic BNN): an id, a unique id prefix, or ``latest``."""
    posterior: str | None = checked("laplace", choices=POSTERIORS)
    """Posterior of both BNN groups the controller uses: ``meanfield``, ``laplace``, or
    ``null`` for the model's default (``bnn.posterior`` at training). Laplace by default:
    its σ_P grows off the data, the mean-field one stays at the noise floor there, so
    with mean-field σ_P the secondary cannot see that a posture drifts to where the model
    is off. Enters the run id only when set."""
    dynamic_posterior: str | None = checked(None, choices=POSTERIORS)
    """Posterior of the dynamic group alone (σ_τ of the 3σ torque tightening), overriding
    ``posterior``: ``meanfield``, ``laplace`` or ``null`` (as ``posterior``: the default,
    so Laplace). The Laplace σ_τ grows where (θ, θ̇) leaves the training trajectories,
    the mean-field one stays near its noise floor: the Laplace σ_τ makes the Fig. 4
    contrast (MPC 1 against Hi-MPC) visible and tightens the torque bounds where the
    dynamic model extrapolates. Enters the run id only when set."""
    run: TrackSettings = field(default_factory=TrackSettings)
    """Approach, safety cap and the metrics window."""
    paths: PathsConfig = field(default_factory=PathsConfig)
    """Artifact store location (group ``paths``); not part of the run id."""
    seed: int = checked(0, ge=0)
    """Seed of the backend's measurement noise [-]."""


@dataclass
class GuideStageConfig(TrackStageConfig):
    """Config of ``himpc guide``: uncertainty-guided data rounds. Each round tracks
    ``path`` with the round's model (a track run with this config's track keys), excites
    the backend around the run's highest-σ_P postures, stores the new samples and the
    parent dataset plus them, and retrains with the starting model's ``bnn`` config."""

    guide: GuideConfig = field(default_factory=GuideConfig)
    """Rounds, samples and excitation (group ``guide``: default, smoke)."""


@dataclass
class CompareStageConfig:
    """Config of ``himpc compare``: the paper's tables and figures from stored track runs
    (``runs``, or ``sweep_dir``, or by default the latest run per controller × path ×
    backend of one model)."""

    runs: list[str] = field(default_factory=list)
    """Run ids or unique id prefixes; empty: see ``sweep_dir`` and the default."""
    sweep_dir: str | None = None
    """Output folder of a ``himpc track -m ...`` sweep: compare the runs of its jobs."""
    model: str | None = None
    """Default selection only: the model whose runs to take (null: the newest run's)."""
    evaluate_missing: bool = True
    """Run ``evaluate-model`` for a model without an evaluation artifact (Table I)."""
    strict: bool = False
    """Fail on any bad run or job instead of warning and comparing the rest."""
    paths: PathsConfig = field(default_factory=PathsConfig)
    """Artifact store location (group ``paths``)."""


@dataclass
class ExperimentConfig:
    """One study for ``himpc reproduce`` (group ``experiment``): the overrides each stage
    is composed with, and which controllers and paths are tracked."""

    name: str = "paper"
    """Name of the study: the results folder is ``<paths.root>/results/<name>``."""
    collect: list[str] = field(default_factory=list)
    """Overrides of ``himpc collect`` (e.g. ``collection=smoke``)."""
    train_bnn: list[str] = field(default_factory=list)
    """Overrides of ``himpc train-bnn`` (``dataset`` is set to the collected one)."""
    evaluate_model: list[str] = field(default_factory=list)
    """Overrides of ``himpc evaluate-model`` (``model`` is set to the trained one)."""
    track: list[str] = field(default_factory=list)
    """Overrides of every ``himpc track`` run (``model``, ``controller``, ``path`` set)."""
    controllers: list[str] = field(default_factory=lambda: ["primary", "himpc", "pinv"])
    """Options of the ``controller`` group to run on every path."""
    tracks: list[str] = field(default_factory=lambda: ["circle", "square", "circle10"])
    """Options of the ``path`` group to track."""
    path_overrides: dict[str, list[str]] = field(default_factory=dict)
    """Extra ``track`` overrides per path option, for every controller on that path, e.g.
    ``{circle: [path.duration=6]}`` or per-path MPC weights
    ``{square: [controller.primary.weights.scaling=5.0, ...]}`` (the paper tuned its
    weights per test, the same for MPC 1 and Hi-MPC)."""
    controller_overrides: dict[str, dict[str, list[str]]] = field(default_factory=dict)
    """Extra ``track`` overrides per path option and controller option, applied after
    ``path_overrides``, e.g. ``{square: {himpc: [controller.secondary.weights.variance=
    [1e12]]}}``."""
    seeds: list[int] | None = checked(None, ge=0)
    """Study seeds: each seeds collect, train-bnn and every track run together (``seed=S``
    appended to their overrides). null: the stages' own seeds (one study, as configured);
    one seed: one study, its results in ``<results>/seed-S``; two or more: one study per
    seed, run side by side through the Hydra launcher (``hydra/launcher=...``, default
    joblib with 2 jobs), then a cross-seed report in ``<results>``."""
    variants: dict[str, list[str]] = field(default_factory=dict)
    """An ablation: named sets of extra ``track`` overrides (applied after the path's and
    the pair's overrides). With any, the study runs its controllers × paths once per
    variant on the same dataset and model, one comparison per variant in
    ``<results>/<variant>``, then the table across the variants in ``<results>``
    (``stages/reproduce_ablation.py``). Empty: one study, no variants."""
    variant_controllers: dict[str, list[str]] = field(default_factory=dict)
    """Per variant name, the controllers it runs instead of ``controllers`` (e.g. the
    pseudo-inverse in the baseline only)."""
    only_variants: list[str] | None = None
    """Run these of ``variants`` only, in this order (null: all, in their order)."""


@dataclass
class ReproduceStageConfig:
    """Config of ``himpc reproduce``: collect → train-bnn → evaluate-model → track (every
    controller × path) → compare, one report."""

    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    """The study (group ``experiment``: paper, smoke)."""
    results_dir: str | None = None
    """Where the report goes; null: ``<paths.root>/results/<experiment.name>``."""
    workers: int = checked(0, ge=0)
    """Worker processes that run the calls after train-bnn (evaluate-model and every
    track run) side by side [-]: 0 one per CPU (1 inside a multirun job, e.g. a seed
    study's); 1 one after another in this process. The ids do not depend on it (a
    worker's BLAS thread count, CPUs / workers, can move low bits of a BLAS-heavy
    number such as the GP baseline's, at the 1e-12 level)."""
    paths: PathsConfig = field(default_factory=PathsConfig)
    """Artifact store location (group ``paths``), passed on to every stage."""


@dataclass
class EmulateStageConfig:
    """Config of ``himpc emulate``: the robot's CiA 402 drives and EM tracker as CANopen
    nodes on ``backend.bus`` (``backend=hardware``), backed by the DART model."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    """The emulated robot (group ``robot``); one drive per active motor."""
    backend: DartBackendConfig = field(default_factory=DartBackendConfig)
    """The hardware settings it emulates (group ``backend``, ``hardware``): bus, node ids,
    unit factors, faults, and the DART fields of the physics."""
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    """Measurement noise of the emulated sensors (group ``noise``)."""
    duration: float | None = checked(None, gt=0.0)
    """Wall-clock time to run [s]; ``null``: until Ctrl-C."""
    paths: PathsConfig = field(default_factory=PathsConfig)
    """Artifact store location (group ``paths``; Hydra's run record only)."""
    seed: int = checked(0, ge=0)
    """Seed of the emulated measurement noise [-]."""


GROUP_SCHEMAS: dict[str, type] = {
    "robot": RobotConfig,
    "backend": DartBackendConfig,
    "noise": NoiseConfig,
    "collection": CollectionConfig,
    "paths": PathsConfig,
    "bnn": BNNConfig,
    "controller": ControllerConfig,
    "path": PathConfig,
    "experiment": ExperimentConfig,
    "guide": GuideConfig,
}
"""Config group -> dataclass validating each of its options."""

EXTRA_GROUP_SCHEMAS: dict[tuple[str, str], type] = {
    ("collection", "cover_schema"): CoverCollectionConfig,
    ("backend", "hardware_schema"): HardwareBackendConfig,
    ("collection", "circles_xy_schema"): CirclesXYCollectionConfig,
    ("backend", "dart_real_schema"): DartRealBackendConfig,
}
"""Further schemas of a group, (group, name) -> dataclass: a subclass of the group's
schema, so the stage schema's field still accepts it (``collection=cover``)."""

STAGE_SCHEMAS: dict[str, type] = {
    "collect": CollectStageConfig,
    "train_bnn": TrainBNNStageConfig,
    "evaluate_model": EvaluateModelStageConfig,
    "import_data": ImportStageConfig,
    "track": TrackStageConfig,
    "guide": GuideStageConfig,
    "compare": CompareStageConfig,
    "reproduce": ReproduceStageConfig,
    "emulate": EmulateStageConfig,
}
"""Primary config name -> dataclass of the whole stage config."""


def register_configs() -> None:
    """Store every schema in Hydra's ConfigStore (idempotent: re-storing replaces)."""
    cs = ConfigStore.instance()
    for group, node in GROUP_SCHEMAS.items():
        cs.store(group=group, name=f"{group}_schema", node=node)
    for (group, name), node in EXTRA_GROUP_SCHEMAS.items():
        cs.store(group=group, name=name, node=node)
    for name, node in STAGE_SCHEMAS.items():
        cs.store(name=f"{name}_schema", node=node)


register_configs()
