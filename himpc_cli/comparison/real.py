"""The real-robot comparison of paper Section IV-B: Tables III and IV and Fig. 6, beside
the paper's values (``report/paper_reference_real.py``); Table V and Fig. 7 are the
simulation study's (``tables.table_v``, ``figures.fig7_figure``), whose paper values are
already the real robot's. Torques are shown in 10⁻³ N·m as in the paper.
"""

from __future__ import annotations

from typing import Any

from matplotlib.figure import Figure

from himpc_cli.comparison.figures import paths_figure
from himpc_cli.comparison.gather import ROLE_LABELS, RunInfo
from himpc_cli.comparison.tables import (
    AXES,
    PairedTable,
    Value,
    _f,
    _flags,
    _keys,
    _motor_labels,
    _pick,
    execution_cells,
)
from himpc_cli.report.paper_reference_real import (
    REAL_ROBOT_NAMES,
    REAL_WEIGHTS,
    TABLE_III,
    TABLE_IV,
    TABLE_IV_BOUNDS,
)

REAL_NOTE = (
    "Each cell: ours (paper). Ours: the emulated real robot (DART with the "
    "defects of backend=dart_real, directly or through the CANopen emulator of "
    "backend=hardware); the paper's: the authors' Micro-IGES. Compare trends and "
    "magnitudes, not identical numbers."
)
KNM = 1e3
"""N·m → 10⁻³ N·m."""
REAL_FORMAT = 2
"""Part of a real-layout comparison's id: bump when these tables' layout changes."""


def is_real(runs: list[RunInfo]) -> bool:
    """Whether the runs are of a real-robot configuration (Section IV-B layout)."""
    return bool(runs) and all(r.robot in REAL_ROBOT_NAMES for r in runs)


def table_iii(evaluation: dict[str, Any], model_id: str) -> list[tuple[str, PairedTable]]:
    """Table III(a) kinematic RMSE per axis (mm), III(b) torque RMSE per motor (10⁻³ N·m),
    train and test, from an evaluation's ``metrics.json``."""
    out = []
    for name, letter, unit, scale in (
        ("kinematic", "a", "mm", 1.0),
        ("dynamic", "b", "10⁻³ N·m", KNM),
    ):
        group = evaluation.get(name)
        if not group:
            continue
        labels = list(group.get("labels", []))
        table = PairedTable(
            f"Table III({letter}): RMSE ({unit}) of the BNN {name} model on "
            f"the (emulated) real robot (model {model_id})",
            [""],
            labels,
            digits=3,
            caveat=REAL_NOTE,
            csv_names=[f"rmse_{label.lower().replace(' ', '')}" for label in labels],
        )
        paper = TABLE_III[name]
        for split, key in (("Train set", "rmse_train"), ("Test set", "rmse_test")):
            ours = group.get(key)
            if ours is None:
                continue
            ref = paper.get(split, {})
            table.rows.append(
                (
                    [split],
                    [
                        Value(float(v) * scale, _f(ref.get(label)))
                        for v, label in zip(ours, labels, strict=True)
                    ],
                )
            )
        out.append((f"table_III_{name}", table))
    return out


def table_iv(runs: list[RunInfo]) -> tuple[PairedTable, PairedTable] | None:
    """Table IV(a) times, scaling and tip errors, IV(b) max |θ̇| and max |τ| (10⁻³ N·m), of
    the Hi-MPC runs (and variants, no paper value) on the circle and the square."""
    chosen = [
        (role, r)
        for role in ("circle", "square")
        for k in _keys(runs, ("himpc",))
        for r in _pick(runs, role, k)
    ]
    if not chosen:
        return None
    head = ["Shape", "Control", "Run", "Flags"]
    a = PairedTable(
        "Table IV(a): execution time, scaling and tip errors (mm), Hi-MPC",
        head,
        ["T (s)", "T_act (s)", "s̄", "∣ε̄_P∣ x", "y", "z", "∣ε_P∣max x", "y", "z"],
        caveat=REAL_NOTE,
        csv_names=[
            "T_s",
            "T_act_s",
            "s_mean",
            *[f"err_mean_{x}_mm" for x in AXES],
            *[f"err_max_{x}_mm" for x in AXES],
        ],
    )
    motors = _motor_labels(chosen[0][1])
    b = PairedTable(
        "Table IV(b): max |θ̇| (rad/s) and max |τ| (10⁻³ N·m) per motor; * beyond the bound",
        head,
        ["θ̇ bound", *motors, "τ bound", *motors],
        caveat=REAL_NOTE,
        csv_names=[
            "vel_bound",
            *[f"vel_max_{m}" for m in motors],
            "tau_bound",
            *[f"tau_max_{m}_mNm" for m in motors],
        ],
    )
    for role, run in chosen:
        m = run.metrics
        paper = TABLE_IV.get(role, {}) if run.key == "himpc" else {}
        labels = [ROLE_LABELS[role], run.label, run.run_id, _flags(run)]
        a.rows.append((labels, execution_cells(m, paper)))
        vb, tb = m["velocity_bound"], m["torque_bound"]
        pv, pt = paper.get("vel_max", {}), paper.get("tau_max", {})
        vel = [
            Value(float(v), _f(pv.get(label)), v > bound)
            for v, bound, label in zip(m["vel_max"], vb, motors, strict=True)
        ]
        tau = [
            Value(float(v) * KNM, _f(pt.get(label)), v > bound)
            for v, bound, label in zip(m["tau_max"], tb, motors, strict=True)
        ]
        b.rows.append(
            (
                labels,
                [
                    Value(f"±{max(vb):g}", f"±{TABLE_IV_BOUNDS['velocity']:g}" if paper else None),
                    *vel,
                    Value(
                        f"±{max(tb) * KNM:g}",
                        f"±{TABLE_IV_BOUNDS['torque'] * KNM:g}" if paper else None,
                    ),
                    *tau,
                ],
            )
        )
    kinds = {_backend_kind(run) for _, run in chosen}
    measured = (
        "the true tip"
        if kinds == {"dart"}
        else "the tip as the EM tracker read it"
        if kinds == {"hardware"}
        else "the true tip (DART), the tracker's reading (hardware)"
    )
    a.note += f" Errors of {measured} over the error window (initial positioning excluded)."
    b.note += " Measured motor velocities and noiseless motor torques over every tracking step."
    return a, b


def _backend_kind(run: RunInfo) -> str:
    """``backend.kind`` of a run's resolved config (``dart`` if not recorded)."""
    return str((run.config.get("backend") or {}).get("kind", "dart"))


def fig6_figure(runs: list[RunInfo]) -> Figure | None:
    """Desired (black) vs actual tip with Hi-MPC (green), circle and square, in x-y."""
    return paths_figure(
        runs,
        ("himpc",),
        "Fig. 6 style: desired (black) vs actual tip with Hi-MPC, (emulated) real robot",
    )


def real_weights_notes(runs: list[RunInfo]) -> list[str]:
    """Report lines on the MPC weights of the Hi-MPC runs against the paper's IV-B-2 ones."""
    paper = ", ".join(f"W_{k} = {v:g}" for k, v in REAL_WEIGHTS.items())
    own = []
    for run in runs:
        if run.controller != "himpc":
            continue
        ctrl = run.config.get("controller") or {}
        diff = set()
        for mpc in ("primary", "secondary"):
            weights = (ctrl.get(mpc) or {}).get("weights") or {}
            for name, value in REAL_WEIGHTS.items():
                got = weights.get(name)
                values = got if isinstance(got, list | tuple) else [got]
                if got is None or any(
                    v is None or abs(float(v) - value) > 1e-9 * value for v in values
                ):
                    diff.add(name)
        if diff:
            own.append(f"{run.run_id} ({ROLE_LABELS[run.role]}: {', '.join(sorted(diff))})")
    lines = [
        f"The paper's real-robot weights, both paths (IV-B-2): {paper} (multiples of "
        "the identity, positions in mm)."
    ]
    if own:
        lines.append("Runs with other weights (differing in): " + "; ".join(own) + ".")
    return lines
