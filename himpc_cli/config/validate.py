"""Semantic checks of a composed stage config, beyond what the typed schemas enforce.

Hydra and the dataclass schemas already reject unknown keys and wrong types; this module
rejects values that are well-typed but meaningless (a negative sample count, negative
noise, list lengths that do not match the robot, ...). Every failure raises ``UserError``
naming the dotted field, e.g. ``collection.n_samples: must be a positive integer, got -5``.

``validate_config`` checks whichever sections a stage config has (``robot``,
``backend``, ``noise``, ``collection``, ``ik``, ``bnn``, ``controller`` with ``path``
and ``run``, ``paths``, ``seed``), so later
stages reuse it as long as they keep these section names. Then ``check_declared``
walks every field of every section and applies the choices, ranges and list lengths
declared next to the field (``config/constraints.py``), and finiteness to every float:
a new key is checked by declaring its constraint (``tests/test_config_every_key.py``
fails for a key that neither declares one nor is listed as free).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

from omegaconf import DictConfig, OmegaConf

from himpc_cli.errors import UserError

MAX_TIME_STEP = 1e-3
"""Largest internal simulation step accepted [s] (paper: at most 1 ms)."""
KNOWN_SOURCES = ("simulation",)
"""Values of ``collection.source`` the collect stage implements."""


def _fail(field: str, message: str) -> None:
    raise UserError(f"{field}: {message}")


def _finite(field: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        _fail(field, f"must be a finite number, got {value!r}")
    return float(value)


def positive(field: str, value: Any) -> None:
    """``value`` > 0 and finite."""
    if _finite(field, value) <= 0.0:
        _fail(field, f"must be > 0, got {value!r}")


def non_negative(field: str, value: Any) -> None:
    """``value`` >= 0 and finite."""
    if _finite(field, value) < 0.0:
        _fail(field, f"must be >= 0, got {value!r}")


def positive_int(field: str, value: Any) -> None:
    """``value`` an integer >= 1."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        _fail(field, f"must be a positive integer, got {value!r}")


def length(field: str, values: Sequence[Any], expected: int, what: str) -> None:
    """``len(values) == expected``; ``what`` says where ``expected`` comes from."""
    if len(values) != expected:
        _fail(field, f"needs {expected} entries ({what}), got {len(values)}")


def each(check: Any, field: str, values: Sequence[Any]) -> None:
    """Apply ``check(field[i], value)`` to every entry."""
    for i, value in enumerate(values):
        check(f"{field}[{i}]", value)


def check_robot(robot: Any) -> None:
    """Robot description: list lengths consistent with the motor and joint counts,
    positive geometry and bounds, valid active motors, a well-formed transmission."""
    n_motors = len(robot.motor_names)
    n_joints = len(robot.joint_names)
    if n_motors < 1:
        _fail("robot.motor_names", "needs at least one motor")
    for name in ("motor_position_bounds", "motor_velocity_bounds", "motor_torque_bounds"):
        values = getattr(robot, name)
        length(f"robot.{name}", values, n_motors, "one per motor in robot.motor_names")
        each(positive, f"robot.{name}", values)
    for name in (
        "dh_alpha",
        "dh_theta_offset",
        "link_lengths",
        "link_length_errors",
        "link_masses",
        "joint_damping",
    ):
        length(
            f"robot.{name}", getattr(robot, name), n_joints, "one per joint in robot.joint_names"
        )
    each(_finite, "robot.dh_alpha", robot.dh_alpha)
    each(_finite, "robot.dh_theta_offset", robot.dh_theta_offset)
    each(positive, "robot.link_lengths", robot.link_lengths)
    each(_finite, "robot.link_length_errors", robot.link_length_errors)
    for i, (true, err) in enumerate(zip(robot.link_lengths, robot.link_length_errors, strict=True)):
        if true + err <= 0.0:
            _fail(
                f"robot.link_length_errors[{i}]",
                f"makes the approximate link length {true + err!r} m <= 0",
            )
    each(positive, "robot.link_masses", robot.link_masses)
    each(non_negative, "robot.joint_damping", robot.joint_damping)
    positive("robot.link_radius", robot.link_radius)
    length("robot.gravity", robot.gravity, 3, "a 3-D vector [m/s²]")
    each(_finite, "robot.gravity", robot.gravity)
    active = list(robot.active_motors)
    if not active:
        _fail("robot.active_motors", "needs at least one motor")
    if len(set(active)) != len(active):
        _fail("robot.active_motors", f"has repeated motors: {active}")
    for i, m in enumerate(active):
        if not 0 <= m < n_motors:
            _fail(f"robot.active_motors[{i}]", f"motor {m} does not exist (0..{n_motors - 1})")
    if active != sorted(active):
        _fail("robot.active_motors", f"must be in increasing order, got {active}")
    _check_transmission(robot.transmission, n_motors, n_joints)


def _check_transmission(tr: Any, n_motors: int, n_joints: int) -> None:
    positive("robot.transmission.roll_gear_ratio", tr.roll_gear_ratio)
    length("robot.transmission.capstan_radius", tr.capstan_radius, n_motors, "one per motor")
    length("robot.transmission.gear_ratio", tr.gear_ratio, n_motors, "one per motor")
    each(positive, "robot.transmission.gear_ratio", tr.gear_ratio)
    n_tendons = n_joints - 1
    length(
        "robot.transmission.tendon_motor",
        tr.tendon_motor,
        n_tendons,
        "one per joint after the roll",
    )
    length(
        "robot.transmission.capstan_coupling",
        tr.capstan_coupling,
        n_tendons,
        "one per joint after the roll",
    )
    each(positive, "robot.transmission.capstan_coupling", tr.capstan_coupling)
    for i, m in enumerate(tr.tendon_motor):
        if not 1 <= m < n_motors:
            _fail(
                f"robot.transmission.tendon_motor[{i}]",
                f"motor {m} is not a tendon motor (1..{n_motors - 1})",
            )
        positive(f"robot.transmission.capstan_radius[{m}]", tr.capstan_radius[m])
    length(
        "robot.transmission.tendon_offsets",
        tr.tendon_offsets,
        n_tendons,
        "a square matrix, one row per joint after the roll",
    )
    for k, row in enumerate(tr.tendon_offsets):
        length(f"robot.transmission.tendon_offsets[{k}]", row, n_tendons, "one per tendon joint")
        each(non_negative, f"robot.transmission.tendon_offsets[{k}]", row)
        if row[k] <= 0.0:
            _fail(
                f"robot.transmission.tendon_offsets[{k}][{k}]",
                "the diagonal (a tendon's own joint) must be > 0",
            )
        if any(v != 0.0 for v in row[k + 1 :]):
            _fail(
                f"robot.transmission.tendon_offsets[{k}]",
                "must be lower-triangular (a tendon does not cross distal joints)",
            )


def check_backend(backend: Any, n_joints: int | None) -> None:
    """Backend: time step in (0, 1 ms], one servo gain per joint, gains >= 0."""
    if not isinstance(backend.kind, str) or not backend.kind:
        _fail("backend.kind", "must name a backend")
    if hasattr(backend, "time_step"):
        positive("backend.time_step", backend.time_step)
        if backend.time_step > MAX_TIME_STEP:
            _fail(
                "backend.time_step",
                f"must be at most {MAX_TIME_STEP:g} s, got {backend.time_step!r}",
            )
    for name in ("servo_stiffness", "servo_damping"):
        if hasattr(backend, name):
            values = getattr(backend, name)
            if n_joints is not None:
                length(f"backend.{name}", values, n_joints, "one per joint in robot.joint_names")
            each(non_negative, f"backend.{name}", values)
    if getattr(backend, "defects", None) is not None:
        _check_defects(backend.defects)


def _check_defects(defects: Any) -> None:
    """Defects of ``backend=dart_real``: one non-negative size per motor of the robot,
    positive hysteresis lengths, non-negative lag and tracker rate."""
    for name in (
        "backlash",
        "hysteresis",
        "hysteresis_length",
        "position_deadband",
        "home_offset_std",
    ):
        values = getattr(defects, name)
        length(f"backend.defects.{name}", values, 5, "one per motor of the robot")
        each(non_negative, f"backend.defects.{name}", values)
    each(positive, "backend.defects.hysteresis_length", defects.hysteresis_length)
    non_negative("backend.defects.position_lag", defects.position_lag)
    non_negative("backend.defects.tracker_rate", defects.tracker_rate)


def check_noise(noise: Any) -> None:
    """Noise: every standard deviation finite and >= 0."""
    for name, value in vars(noise).items():
        if isinstance(value, list | tuple):
            each(non_negative, f"noise.{name}", value)
        elif name.endswith("_std") and value is not None:
            non_negative(f"noise.{name}", value)


def check_collection(collection: Any, time_step: float | None) -> None:
    """Collection: positive counts, periods and radii; test fraction in (0, 1)."""
    if collection.source not in KNOWN_SOURCES:
        _fail(
            "collection.source",
            f"unknown source {collection.source!r} (known: {', '.join(KNOWN_SOURCES)})",
        )
    positive_int("collection.n_samples", collection.n_samples)
    positive("collection.sample_period", collection.sample_period)
    if time_step is not None and collection.sample_period < time_step:
        _fail(
            "collection.sample_period",
            f"must be >= backend.time_step ({time_step:g} s), got {collection.sample_period!r}",
        )
    if not collection.radii:
        _fail("collection.radii", "needs at least one circle")
    each(positive, "collection.radii", collection.radii)
    if collection.n_samples < len(collection.radii):
        _fail(
            "collection.n_samples",
            f"must be at least one per circle "
            f"({len(collection.radii)}), got {collection.n_samples}",
        )
    length("collection.center", collection.center, 3, "a 3-D point [m]")
    each(_finite, "collection.center", collection.center)
    non_negative("collection.z_amplitude", collection.z_amplitude)
    non_negative("collection.z_periods_per_circle", collection.z_periods_per_circle)
    non_negative("collection.approach_duration", collection.approach_duration)
    fraction = _finite("collection.test_fraction", collection.test_fraction)
    if not 0.0 < fraction < 1.0:
        _fail("collection.test_fraction", f"must be in (0, 1), got {collection.test_fraction!r}")
    axes = getattr(collection, "controlled_axes", None)
    if axes is not None and (
        not axes or list(axes) != sorted(set(axes)) or not all(0 <= a <= 2 for a in axes)
    ):
        _fail(
            "collection.controlled_axes", f"must be increasing tip axes in 0..2, got {list(axes)}"
        )


def check_cover(collection: Any) -> None:
    """Cover collection: path names given once each, shares in [0, 1], non-negative
    counts and amplitude, two excitation periods, transition speed in (0, 1]. The names
    are looked up in the ``path`` config group when the stage starts
    (``config/path_group.py``: the search path is the running job's)."""
    if not collection.paths:
        _fail("collection.paths", "needs at least one path")
    for i, name in enumerate(collection.paths):
        if not isinstance(name, str) or not name.strip() or "=" in name or "/" in name:
            _fail(f"collection.paths[{i}]", f"must be the name of a path config, got {name!r}")
        if name in collection.paths[:i]:
            _fail(f"collection.paths[{i}]", f"path {name!r} is listed twice")
    for name in ("home_share", "coverage_share", "excitation_ramp"):
        value = _finite(f"collection.{name}", getattr(collection, name))
        if not 0.0 <= value <= (0.5 if name == "excitation_ramp" else 1.0):
            _fail(f"collection.{name}", f"out of range, got {value!r}")
    for name in ("excitation_passes", "pilot_iterations"):
        value = getattr(collection, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            _fail(f"collection.{name}", f"must be an integer >= 0, got {value!r}")
    non_negative("collection.excitation_amplitude", collection.excitation_amplitude)
    length(
        "collection.excitation_periods",
        collection.excitation_periods,
        2,
        "one per null-space direction of the 5-motor tool",
    )
    each(non_negative, "collection.excitation_periods", collection.excitation_periods)
    if not isinstance(collection.record_bridges, bool):
        _fail(
            "collection.record_bridges", f"must be true or false, got {collection.record_bridges!r}"
        )
    speed = _finite("collection.transition_speed", collection.transition_speed)
    if not 0.0 < speed <= 1.0:
        _fail("collection.transition_speed", f"must be in (0, 1], got {speed!r}")


def check_ik(ik: Any, n_active: int | None) -> None:
    """IK settings: one positive posture weight per active motor, positive tolerances."""
    if n_active is not None and len(ik.posture_weights) < n_active:
        _fail(
            "ik.posture_weights",
            f"needs at least {n_active} entries "
            f"(one per active motor), got {len(ik.posture_weights)}",
        )
    each(positive, "ik.posture_weights", ik.posture_weights)
    positive("ik.tolerance", ik.tolerance)
    positive("ik.position_weight", ik.position_weight)
    positive("ik.posture_tolerance", ik.posture_tolerance)
    positive_int("ik.max_iterations", ik.max_iterations)
    positive("ik.max_step", ik.max_step)


def regex(field: str, value: Any) -> None:
    """``value`` a valid regular expression (column patterns are matched with
    ``re.fullmatch``)."""
    if not isinstance(value, str) or not value:
        _fail(field, f"must be a non-empty regular expression, got {value!r}")
    try:
        re.compile(value)
    except re.error as exc:
        _fail(field, f"invalid regular expression {value!r}: {exc}")


def _check_network_group(name: str, group: Any) -> None:
    """One network group: column patterns compile, widths and precisions positive.
    (An empty ``targets`` list stays allowed: it disables an optional group.)"""
    prefix = f"bnn.{name}"
    for key in ("inputs", "targets", "baseline"):
        each(regex, f"{prefix}.{key}", list(getattr(group, key) or []))
    each(positive_int, f"{prefix}.hidden", list(group.hidden or []))
    for k, hidden in enumerate(group.hidden_candidates or []):
        if not hidden:
            _fail(f"{prefix}.hidden_candidates[{k}]", "needs at least one hidden layer")
        each(positive_int, f"{prefix}.hidden_candidates[{k}]", list(hidden))
    positive(f"{prefix}.prior_precision", group.prior_precision)
    if group.noise_std is not None:
        positive(f"{prefix}.noise_std", group.noise_std)
    _finite(f"{prefix}.rho_init", group.rho_init)


def check_bnn(bnn: Any) -> None:
    """BNN models: valid column patterns, positive hidden widths, prior precision and
    noise, finite ρ init; positive epoch/batch/patience counts and learning rates,
    validation fraction in (0, 1); a known posterior and sane Laplace settings."""
    for name in ("kinematic", "dynamic"):
        group = getattr(bnn, name, None)
        if group is not None:
            _check_network_group(name, group)
    train = bnn.train
    for key in ("max_epochs", "batch_size", "patience"):
        positive_int(f"bnn.train.{key}", getattr(train, key))
    positive("bnn.train.lr", train.lr)
    positive("bnn.train.lr_final", train.lr_final)
    fraction = _finite("bnn.train.val_fraction", train.val_fraction)
    if not 0.0 < fraction < 1.0:
        _fail("bnn.train.val_fraction", f"must be in (0, 1), got {train.val_fraction!r}")
    non_negative("bnn.train.min_delta", train.min_delta)
    if train.lr_decay_epochs is not None:
        positive_int("bnn.train.lr_decay_epochs", train.lr_decay_epochs)
    from himpc_cli.bnn.stage_config import SELECTION_SCORES, VAL_SPLITS

    if train.val_split not in VAL_SPLITS:
        _fail(
            "bnn.train.val_split",
            f"unknown split {train.val_split!r} (known: {', '.join(VAL_SPLITS)})",
        )

    if train.select_by not in SELECTION_SCORES:
        _fail(
            "bnn.train.select_by",
            f"unknown score {train.select_by!r} (known: {', '.join(SELECTION_SCORES)})",
        )
    from himpc_cli.bnn.stage_config import POSTERIORS

    if bnn.posterior not in POSTERIORS:
        _fail(
            "bnn.posterior", f"unknown posterior {bnn.posterior!r} (known: {', '.join(POSTERIORS)})"
        )
    lap = bnn.laplace
    if not lap.enabled and bnn.train.select_by == "evidence":
        _fail("bnn.train.select_by", "'evidence' needs the Laplace fit (bnn.laplace.enabled=true)")
    if not lap.enabled and bnn.posterior != "meanfield":
        _fail(
            "bnn.posterior", f"{bnn.posterior!r} needs the Laplace fit (bnn.laplace.enabled=true)"
        )
    positive("bnn.laplace.prior_precision_init", lap.prior_precision_init)
    positive_int("bnn.laplace.max_iterations", lap.max_iterations)
    positive("bnn.laplace.tolerance", lap.tolerance)
    if not 0.0 <= _finite("bnn.laplace.eig_rtol", lap.eig_rtol) < 1.0:
        _fail("bnn.laplace.eig_rtol", f"must be in [0, 1), got {lap.eig_rtol!r}")
    if lap.rank is not None and (
        isinstance(lap.rank, bool) or not isinstance(lap.rank, int) or lap.rank < 0
    ):
        _fail("bnn.laplace.rank", f"must be an integer >= 0 or null, got {lap.rank!r}")
    positive("bnn.laplace.rank_tolerance", lap.rank_tolerance)


KNOWN_SOLVERS = ("gn_sqp", "sqpmethod", "ipopt")
"""Values of ``solver.method`` the MPCs implement."""
KNOWN_QP_SOLVERS = ("daqp", "casadi_daqp", "qrqp", "osqp", "proxqp")
"""QP solvers accepted for ``gn_sqp``: the daqp package, or a CasADi conic plugin."""


def _weight(field: str, values: Any, allowed: tuple[int, ...], what: str) -> None:
    values = list(values)
    if len(values) not in allowed:
        counts = " or ".join(str(n) for n in allowed)
        _fail(field, f"needs {counts} entries ({what}), got {len(values)}")
    each(non_negative, field, values)


def check_mpc(prefix: str, mpc: Any) -> None:
    """One MPC: positive horizon and Δt, weight list lengths (3 per tip axis or 1; the
    motor weights 1 or one per motor, checked against the robot when the run starts),
    known dynamic model and solver, non-negative σ factor, positive tolerances."""
    positive_int(f"{prefix}.horizon", mpc.horizon)
    positive(f"{prefix}.dt", mpc.dt)
    w = mpc.weights
    for name in ("position", "variance"):
        _weight(f"{prefix}.weights.{name}", getattr(w, name), (1, 3), "x, y, z, or 1 for all")
    non_negative(f"{prefix}.weights.scaling", w.scaling)
    for name in ("torque", "velocity", "slack", "slack_linear", "position_bound"):
        values = list(getattr(w, name))
        if not values:
            _fail(f"{prefix}.weights.{name}", "needs 1 entry or one per motor, got 0")
        each(non_negative, f"{prefix}.weights.{name}", values)
    if mpc.dynamic_model not in ("full", "linearised"):
        _fail(
            f"{prefix}.dynamic_model", f"must be 'full' or 'linearised', got {mpc.dynamic_model!r}"
        )
    non_negative(f"{prefix}.sigma_factor", mpc.sigma_factor)
    non_negative(f"{prefix}.torque_model_margin", mpc.torque_model_margin)
    if mpc.tightening_cap is not None and not 0.0 <= mpc.tightening_cap <= 1.0:
        _fail(f"{prefix}.tightening_cap", f"must be in [0, 1] or null, got {mpc.tightening_cap!r}")
    for name in ("max_acceleration", "velocity_envelope", "velocity_envelope_floor"):
        non_negative(f"{prefix}.{name}", getattr(mpc, name))
    band = _finite(f"{prefix}.bound_band", mpc.bound_band)
    if not 0.0 < band <= 1.0:
        _fail(f"{prefix}.bound_band", f"must be in (0, 1], got {mpc.bound_band!r}")
    solver = mpc.solver
    if solver.method not in KNOWN_SOLVERS:
        _fail(
            f"{prefix}.solver.method",
            f"unknown method {solver.method!r} (known: {', '.join(KNOWN_SOLVERS)})",
        )
    if solver.qp_solver not in KNOWN_QP_SOLVERS:
        _fail(
            f"{prefix}.solver.qp_solver",
            f"unknown QP solver {solver.qp_solver!r} (known: {', '.join(KNOWN_QP_SOLVERS)})",
        )
    positive_int(f"{prefix}.solver.max_iterations", solver.max_iterations)
    extra = solver.extra_iterations_infeasible
    if isinstance(extra, bool) or not isinstance(extra, int) or extra < 0:
        _fail(
            f"{prefix}.solver.extra_iterations_infeasible",
            f"must be an integer >= 0, got {extra!r}",
        )
    for name in ("step_tolerance", "kkt_tolerance", "constraint_tolerance"):
        positive(f"{prefix}.solver.{name}", getattr(solver, name))


def check_controller(controller: Any) -> None:
    """Controller: a known kind; its MPC(s) or its pseudo-inverse settings."""
    from himpc_cli.tracking.config import CONTROLLER_KINDS

    if controller.kind not in CONTROLLER_KINDS:
        _fail(
            "controller.kind",
            f"unknown controller {controller.kind!r} (known: {', '.join(CONTROLLER_KINDS)})",
        )
    from himpc_cli.control.config import FEEDBACK_KINDS

    non_negative("controller.command_margin", controller.command_margin)
    if controller.command_margin >= 1.0:
        _fail("controller.command_margin", f"must be < 1, got {controller.command_margin!r}")
    if controller.feedback not in FEEDBACK_KINDS:
        _fail(
            "controller.feedback",
            f"must be one of {', '.join(FEEDBACK_KINDS)}, got {controller.feedback!r}",
        )
    if controller.feedback != "none":
        gain = _finite("controller.observer.gain", controller.observer.gain)
        if not 0.0 < gain <= 1.0:
            _fail("controller.observer.gain", f"must be in (0, 1], got {gain!r}")
        positive("controller.observer.period", controller.observer.period)
        dt = controller.pinv.dt if controller.kind == "pinv" else controller.primary.dt
        ratio = controller.observer.period / dt if dt > 0 else math.nan
        if not (round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9 * max(1.0, ratio)):
            _fail(
                "controller.observer.period",
                f"must be a positive multiple of the control "
                f"period {dt!r} s, got {controller.observer.period!r}",
            )
    if controller.kind in ("himpc", "primary"):
        check_mpc("controller.primary", controller.primary)
    if controller.kind == "himpc":
        check_mpc("controller.secondary", controller.secondary)
        for key in ("horizon", "dt"):
            if getattr(controller.secondary, key) != getattr(controller.primary, key):
                _fail(
                    f"controller.secondary.{key}",
                    "must equal controller.primary."
                    f"{key} ({getattr(controller.primary, key)!r}), got "
                    f"{getattr(controller.secondary, key)!r}",
                )
    if controller.kind == "pinv":
        _weight("controller.pinv.gain", controller.pinv.gain, (1, 3), "x, y, z, or 1 for all")
        positive("controller.pinv.dt", controller.pinv.dt)
        non_negative("controller.pinv.damping", controller.pinv.damping)


def check_path(path: Any) -> None:
    """Reference path: known shape and start, positive size and duration, 2-D centre; a
    polygon's vertices and side timing, a waypoint file's content and interpolation
    (``control/shapes.py``)."""
    from himpc_cli.control.shapes import SHAPES, make_curve

    if path.shape not in SHAPES:
        _fail("path.shape", f"must be one of {', '.join(SHAPES)}, got {path.shape!r}")
    length("path.center", path.center, 2, "x, y [m]")
    each(_finite, "path.center", path.center)
    positive("path.size", path.size)
    _finite("path.z", path.z)
    positive("path.duration", path.duration)
    if path.start not in ("on_path", "home"):
        _fail("path.start", f"must be 'on_path' or 'home', got {path.start!r}")
    _finite("path.start_angle", path.start_angle)
    if path.direction not in (1, -1):
        _fail("path.direction", f"must be 1 or -1, got {path.direction!r}")
    if path.shape in ("polygon", "helix", "waypoints"):
        try:
            make_curve(path)
        except ValueError as exc:
            raise UserError(str(exc)) from None


def check_track(cfg: Any) -> None:
    """``himpc track``: controller, path and run settings."""
    check_controller(cfg.controller)
    check_path(cfg.path)
    run = cfg.run
    if not 0.0 < _finite("run.approach_speed", run.approach_speed) <= 1.0:
        _fail("run.approach_speed", f"must be in (0, 1], got {run.approach_speed!r}")
    if _finite("run.max_time_factor", run.max_time_factor) < 1.0:
        _fail("run.max_time_factor", f"must be >= 1, got {run.max_time_factor!r}")
    positive("run.settle_tolerance", run.settle_tolerance)
    non_negative("run.settle_time", run.settle_time)
    positive("run.start_tolerance", run.start_tolerance)
    positive_int("run.start_iterations", run.start_iterations)
    non_negative("run.workspace_check_step", run.workspace_check_step)
    non_negative("run.reach_tolerance", run.reach_tolerance)
    share = _finite("run.motor_limit_share", run.motor_limit_share)
    if not 0.0 <= share <= 1.0:
        _fail("run.motor_limit_share", f"must be in [0, 1], got {run.motor_limit_share!r}")
    if not isinstance(run.motor_limit_strict, bool):
        _fail("run.motor_limit_strict", f"must be true or false, got {run.motor_limit_strict!r}")
    threads = run.blas_threads
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        _fail("run.blas_threads", f"must be an integer >= 0, got {threads!r}")
    if run.home_roll not in ("data", "zero"):
        _fail("run.home_roll", f"must be 'data' or 'zero', got {run.home_roll!r}")
    if run.home_branch not in ("data", "none"):
        _fail("run.home_branch", f"must be 'data' or 'none', got {run.home_branch!r}")
    from himpc_cli.bnn.stage_config import POSTERIORS

    for key in ("posterior", "dynamic_posterior"):
        posterior = getattr(cfg, key, None)
        if posterior is not None and posterior not in POSTERIORS:
            _fail(key, f"unknown posterior {posterior!r} (known: {', '.join(POSTERIORS)})")


def check_guide(guide: Any) -> None:
    """``himpc guide``: the relations between the ``guide`` keys (ranges are declared)."""
    if guide.run is not None and not guide.dry_run:
        _fail("guide.run", "is read by a dry run only; set guide.dry_run=true or drop it")
    if guide.samples_per_round < 2 * guide.centres:
        _fail(
            "guide.samples_per_round",
            f"needs at least 2 samples per centre ({2 * guide.centres} for "
            f"guide.centres={guide.centres}), got {guide.samples_per_round}",
        )


def check_evaluation(cfg: Any) -> None:
    """Options of the out-of-distribution tests of ``evaluate-model``."""
    trajectory = cfg.heldout.trajectory
    if trajectory is not None and (isinstance(trajectory, bool) or trajectory < 0):
        _fail("heldout.trajectory", f"must be a curve index >= 0 or null, got {trajectory!r}")
    sm = cfg.selfmotion
    positive_int("selfmotion.n_postures", sm.n_postures)
    positive("selfmotion.length", sm.length)
    positive("selfmotion.step", sm.step)
    if _finite("selfmotion.step", sm.step) > _finite("selfmotion.length", sm.length):
        _fail("selfmotion.step", f"must be <= selfmotion.length, got {sm.step!r}")
    if isinstance(sm.seed, bool) or sm.seed < 0:
        _fail("selfmotion.seed", f"must be an integer >= 0, got {sm.seed!r}")
    each(non_negative, "selfmotion.bin_edges", sm.bin_edges)
    if not sm.bin_edges or any(
        b <= a for a, b in zip(sm.bin_edges, sm.bin_edges[1:], strict=False)
    ):
        _fail(
            "selfmotion.bin_edges", f"must be a non-empty increasing list, got {list(sm.bin_edges)}"
        )
    non_negative("targets.off_data_distance", cfg.targets.off_data_distance)
    for i, ref in enumerate(cfg.runs):
        if not str(ref).strip():
            _fail(f"runs[{i}]", "must be a run id, prefix or latest")
    gp = getattr(cfg, "gp", None)
    if gp is not None:
        positive_int("gp.max_train_rows", gp.max_train_rows)
        positive_int("gp.hyper_rows", gp.hyper_rows)
        if isinstance(gp.restarts, bool) or gp.restarts < 0:
            _fail("gp.restarts", f"must be an integer >= 0, got {gp.restarts!r}")
        for i, name in enumerate(gp.groups):
            if name not in ("kinematic", "dynamic"):
                _fail(f"gp.groups[{i}]", f"unknown group {name!r} (known: kinematic, dynamic)")


def check_seeds(seeds: Any) -> None:
    """``experiment.seeds``: null, or distinct non-negative integers (at least one)."""
    if seeds is None:
        return
    values = list(seeds)
    if not values:
        raise UserError(
            "experiment.seeds: empty list (give at least one seed, or null for "
            "the stages' own seeds)"
        )
    for value in values:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"experiment.seeds: {value!r} is not an integer")
        if value < 0:
            raise UserError(f"experiment.seeds: {value} is negative (seeds are >= 0)")
    repeated = sorted({v for v in values if values.count(v) > 1})
    if repeated:
        raise UserError(f"experiment.seeds: seed {repeated[0]} given more than once ({values})")


def check_variants(experiment: Any) -> None:
    """``experiment.variants``, ``variant_controllers`` and ``only_variants``: every name
    given in the latter two is a variant, none twice, each variant's overrides are
    non-empty strings, and an ablation has at most one study seed."""
    variants = dict(getattr(experiment, "variants", None) or {})
    known = ", ".join(variants) or "none"
    seeds = getattr(experiment, "seeds", None)
    if variants and seeds is not None and len(seeds) > 1:
        raise UserError(
            f"experiment.seeds: an ablation (experiment.variants) runs at one study seed, "
            f"got {len(seeds)} (run one ablation per seed)"
        )
    for name, overrides in variants.items():
        if not str(name).strip():
            raise UserError("experiment.variants: a variant without a name")
        if any(not str(o).strip() for o in overrides or []):
            raise UserError(f"experiment.variants.{name}: an empty override")
    for name, controllers in dict(getattr(experiment, "variant_controllers", None) or {}).items():
        if name not in variants:
            raise UserError(
                f"experiment.variant_controllers: {name!r} is not a variant (known: {known})"
            )
        if not list(controllers or []):
            raise UserError(f"experiment.variant_controllers.{name}: no controller")
    only = getattr(experiment, "only_variants", None)
    if only is None:
        return
    names = [str(n) for n in only]
    if not names:
        raise UserError("experiment.only_variants: empty list (null: every variant)")
    for name in names:
        if name not in variants:
            raise UserError(f"experiment.only_variants: {name!r} is not a variant (known: {known})")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise UserError(f"experiment.only_variants: {repeated[0]!r} given more than once")


def _check_entries(key: str, value: Any, constraint: Any) -> None:
    """A scalar or (nested) list value against ``constraint`` (may be None) and the
    finiteness every float needs."""
    if isinstance(value, list | tuple):
        for i, entry in enumerate(value):
            _check_entries(f"{key}[{i}]", entry, constraint)
        return
    if (
        isinstance(value, float)
        and not math.isfinite(value)
        and (constraint is None or constraint.finite)
    ):
        _fail(key, f"must be a finite number, got {value!r}")
    if constraint is not None:
        problem = constraint.value_error(value)
        if problem:
            _fail(key, problem)


def check_declared(obj: Any, prefix: str = "") -> None:
    """Every field of the dataclass ``obj``, recursively: the choices, ranges and list
    lengths declared in the field's metadata (``config/constraints.py``), and finite
    floats everywhere. ``None`` is accepted (the schema's type allows it); dict fields
    (free override lists, keyword arguments) are not walked."""
    import dataclasses

    from himpc_cli.config.constraints import constraint_of

    for f in dataclasses.fields(obj):
        key = f"{prefix}{f.name}"
        value = getattr(obj, f.name)
        if value is None or isinstance(value, dict):
            continue
        if dataclasses.is_dataclass(value):
            check_declared(value, f"{key}.")
            continue
        constraint = constraint_of(f)
        if isinstance(value, list | tuple) and constraint is not None:
            problem = constraint.length_error(len(value))
            if constraint.same_length_as is not None:
                other = getattr(obj, constraint.same_length_as)
                if len(value) != len(other):
                    problem = (
                        f"needs {len(other)} entries (one per entry of "
                        f"{prefix}{constraint.same_length_as}), got {len(value)}"
                    )
            if problem:
                _fail(key, problem)
        _check_entries(key, value, constraint)


def validate_config(cfg: Any) -> None:
    """Check every known section of a stage config (a DictConfig or the schema object),
    then every field against its declared constraints (``check_declared``).

    Raises ``UserError`` naming the first offending field.
    """
    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_object(cfg)
    _validate_sections(cfg)
    check_declared(cfg)


def _validate_sections(cfg: Any) -> None:
    """The specific checks of each known section (relations between fields, messages
    that say where an expected count comes from)."""
    robot = getattr(cfg, "robot", None)
    n_joints = n_active = None
    if robot is not None:
        check_robot(robot)
        n_joints = len(robot.joint_names)
        n_active = len(robot.active_motors)
        _check_transmission_map(robot)
    backend = getattr(cfg, "backend", None)
    if backend is not None:
        check_backend(backend, n_joints)
    if getattr(cfg, "noise", None) is not None:
        check_noise(cfg.noise)
    if getattr(cfg, "collection", None) is not None:
        check_collection(cfg.collection, getattr(backend, "time_step", None))
        if hasattr(cfg.collection, "excitation_passes"):
            check_cover(cfg.collection)
    if getattr(cfg, "ik", None) is not None:
        check_ik(cfg.ik, n_active)
    if getattr(cfg, "bnn", None) is not None:
        check_bnn(cfg.bnn)
    if getattr(cfg, "controller", None) is not None:
        check_track(cfg)
    if getattr(cfg, "selfmotion", None) is not None:
        check_evaluation(cfg)
    if getattr(cfg, "guide", None) is not None:
        check_guide(cfg.guide)
    experiment = getattr(cfg, "experiment", None)
    if experiment is not None:
        check_seeds(getattr(experiment, "seeds", None))
        check_variants(experiment)
    if getattr(cfg, "columns", None) is not None and getattr(cfg, "units", None) is not None:
        from himpc_cli.config.validate_import import check_import

        check_import(cfg)
    if getattr(cfg, "paths", None) is not None and not str(cfg.paths.root).strip():
        _fail("paths.root", "must be a directory path")
    seed = getattr(cfg, "seed", None)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        _fail("seed", f"must be an integer >= 0, got {seed!r}")


def _check_transmission_map(robot: Any) -> None:
    """The tendon map must be defined over the whole motor bound box (|Mθ| < 1)."""
    from himpc_cli.robot.transmission import Transmission

    try:
        transmission = Transmission(robot)
        worst = transmission.max_sine_over_bounds(
            [robot.motor_position_bounds[i] for i in robot.active_motors]
        )
    except (ValueError, IndexError, ZeroDivisionError) as exc:
        raise UserError(f"robot.transmission: {exc}") from None
    if not worst < 1.0:
        _fail(
            "robot.motor_position_bounds",
            f"exceed the range of the tendon transmission (max |Mθ| = {worst:.3g} >= 1)",
        )
