"""Where the emulated real robot's tracking error comes from (issue 27, item 1).

Runs Hi-MPC on the real study's circle and square (``controller=himpc_real``,
``path=circle_real`` / ``path=square_real``) through the CANopen emulator with the
overrides of ``conf/experiment/real.yaml``'s track steps, once per defect variant: all
defects on (the study), each defect off in turn (backlash; hysteresis; the drive's lag
and deadband together; the homing offset; the tracker rate), the tracking run homed with
the collection's offset (``backend.defects.session=0``: no new homing error against the
data) and all off (``backend.defects.enabled=false``)::

    python scripts/real_defect_ablation.py --root /tmp/h27/store --jobs 2

Each variant is one ``himpc track`` subprocess per path (an identical run already in the
store is reused by the stage); the script then reads every run's ``metrics.json`` and
writes a Markdown table and a CSV (default ``docs/real_defects.md`` and
``docs/real_defects.csv``): per variant and path the mean and max |e| x/y/z [mm] of the
tip as the emulated EM tracker read it, the mean ‖e‖ and its change from all-on, the
model's own error along the run (|P − P̃|), the fallback steps and the largest |τ|
against its bound.

The tracker's noise (``noise.tip_position_std``, 0.3 mm for ``noise=real``) cannot be
switched off here: ``track`` takes the noise from the model's dataset lineage, not from
its overrides. The hardware path has no ground truth either (``tip_true`` is the
tracker's reading), so only the tracker-read errors are tabulated.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import io
import json
import shlex
import subprocess
import sys
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
REAL_ROBOT = "micro_iges_real"
AXES = ("x", "y", "z")
N_MOTORS = 5  # entries of a defect motor list: roll, elbow1, elbow2, pitch, yaw
ZEROS = "[" + ",".join(["0.0"] * N_MOTORS) + "]"

STUDY_TRACK: tuple[str, ...] = (
    "backend=hardware",
    "backend.emulate=true",
    "backend.defects.enabled=true",
    "backend.drives.pdo_timeout=1.0",
    "backend.drives.heartbeat_timeout=2.0",
    "backend.defects.session=1",
    "posterior=laplace",
)
"""The track overrides of ``conf/experiment/real.yaml`` (a test checks they agree)."""
CONTROLLER = "himpc_real"
PATHS: tuple[str, ...] = ("circle_real", "square_real")
PATH_LABELS = {"circle_real": "circle", "square_real": "square"}


@dataclass(frozen=True)
class Variant:
    """One defect configuration: its name, a label for the table and its overrides."""

    name: str
    label: str
    overrides: tuple[str, ...]


VARIANTS: tuple[Variant, ...] = (
    Variant("all_on", "all defects on (the study)", ()),
    Variant("no_backlash", "backlash off", (f"backend.defects.backlash={ZEROS}",)),
    Variant("no_hysteresis", "hysteresis off", (f"backend.defects.hysteresis={ZEROS}",)),
    Variant(
        "no_lag_deadband",
        "drive lag and deadband off",
        ("backend.defects.position_lag=0.0", f"backend.defects.position_deadband={ZEROS}"),
    ),
    Variant("no_homing", "homing offset off", (f"backend.defects.home_offset_std={ZEROS}",)),
    Variant(
        "same_homing", "homed as for the collection (session 0)", ("backend.defects.session=0",)
    ),
    Variant(
        "no_tracker_rate",
        "tracker rate off (a frame every step)",
        ("backend.defects.tracker_rate=0.0",),
    ),
    Variant("all_off", "all defects off", ("backend.defects.enabled=false",)),
)
VARIANT_NAMES = tuple(v.name for v in VARIANTS)

NOTE = (
    "Errors of the tip as the emulated EM tracker read it (no ground truth on the hardware "
    "path: the metrics hold no true-tip error), over the error window, Hi-MPC "
    "(controller=himpc_real, posterior=laplace, homing session 1). The tracker's noise "
    "(noise.tip_position_std = 0.3 mm of the model's dataset, noise=real) is in every "
    "variant, all off included: `himpc track` takes the noise from the model's dataset "
    "lineage and has no override for it. Δ‖e‖: change of the mean ‖e‖ from all defects on "
    "(negative: the defect switched off was costing that much). The model was trained on data "
    "of the robot with every defect on (homing session 0), so switching a defect off also "
    "moves the robot away from the one the model learned. Fallbacks: tracking steps "
    "not planned by the secondary MPC. max |τ|: the largest noiseless motor torque of any "
    "motor against its bound (10⁻³ N·m). model |P − P̃|: the mean error of the BNN-corrected "
    "model at the measured θ against the tracker's reading over every tracking step "
    "(metrics model_err_mean_mm)."
)


def merge_overrides(base: Sequence[str], extra: Sequence[str]) -> list[str]:
    """``base`` with ``extra`` appended, an ``extra`` key replacing the same key of ``base``
    in place (Hydra refuses a key given twice)."""
    out = {item.split("=", 1)[0]: item for item in base}
    for item in extra:
        out[item.split("=", 1)[0]] = item
    return list(out.values())


def track_overrides(variant: Variant, path: str, model: str, root: str) -> list[str]:
    """The ``himpc track`` arguments of one variant on one path."""
    base = [
        *STUDY_TRACK,
        f"controller={CONTROLLER}",
        f"path={path}",
        f"model={model}",
        f"paths.root={root}",
    ]
    return merge_overrides(base, variant.overrides)


def latest_real_model(root: Path) -> str:
    """The newest model of ``root`` trained on data of the real robot."""
    best: tuple[str, str] | None = None
    for manifest_path in (root / "models").glob("*/manifest.json"):
        manifest = json.loads(manifest_path.read_text())
        if manifest.get("robot", {}).get("name") != REAL_ROBOT:
            continue
        key = (str(manifest.get("created", "")), str(manifest["id"]))
        best = key if best is None or key > best else best
    if best is None:
        raise SystemExit(f"error: no model of {REAL_ROBOT} in {root / 'models'}")
    return best[1]


def run_track(args: list[str], log: Path, himpc: str) -> str:
    """Run one ``himpc track``; its output goes to ``log``; returns the run id it prints
    last."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as handle:
        handle.write("# himpc track " + " ".join(shlex.quote(a) for a in args) + "\n")
        handle.flush()
        proc = subprocess.run(
            [himpc, "track", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            check=False,
        )
        handle.write(proc.stdout)
    lines = [line.strip() for line in proc.stdout.splitlines() if line.strip()]
    if proc.returncode != 0 or not lines or not lines[-1].startswith("run-"):
        raise RuntimeError(f"himpc track failed (exit {proc.returncode}), see {log}")
    return lines[-1]


def _fmt(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def row_of(
    variant: Variant,
    path: str,
    run_id: str,
    metrics: dict[str, Any],
    reference: dict[str, Any] | None,
) -> dict[str, Any]:
    """One table row (numbers unrounded) from a run's metrics; ``reference``: the
    all-on run's metrics on the same path (for Δ‖e‖), or None."""
    tau = [abs(float(t)) for t in metrics["tau_max"]]
    bound = [float(b) for b in metrics["torque_bound"]]
    worst = max(range(len(tau)), key=lambda i: tau[i] / bound[i])
    norm = float(metrics["err_norm_mean_mm"])
    delta = None if reference is None else norm - float(reference["err_norm_mean_mm"])
    row: dict[str, Any] = {
        "variant": variant.name,
        "label": variant.label,
        "path": PATH_LABELS.get(path, path),
        "run": run_id,
        "completed": bool(metrics.get("completed", False)),
    }
    for axis in AXES:
        row[f"mean_{axis}_mm"] = float(metrics["err_mean_mm"][axis])
    row["mean_norm_mm"] = norm
    row["delta_norm_mm"] = delta
    for axis in AXES:
        row[f"max_{axis}_mm"] = float(metrics["err_max_mm"][axis])
    model_err = metrics.get("model_err_mean_mm") or {}
    for axis in AXES:
        row[f"model_{axis}_mm"] = None if model_err.get(axis) is None else float(model_err[axis])
    row["fallbacks"] = int(metrics.get("fallbacks", 0))
    row["n_steps"] = int(metrics["n_steps"])
    row["tau_max_mNm"] = tau[worst] * 1e3
    row["tau_bound_mNm"] = bound[worst] * 1e3
    row["tau_motor"] = str(metrics.get("motors", [str(i) for i in range(len(tau))])[worst])
    return row


def build_rows(results: dict[tuple[str, str], tuple[str, dict[str, Any]]]) -> list[dict[str, Any]]:
    """Rows in variant order, paths in ``PATHS`` order, from ``results[(variant name,
    path)] = (run id, metrics)``; missing combinations are left out."""
    rows = []
    for path in PATHS:
        reference = results.get(("all_on", path))
        for variant in VARIANTS:
            if (variant.name, path) not in results:
                continue
            run_id, metrics = results[(variant.name, path)]
            rows.append(
                row_of(variant, path, run_id, metrics, None if reference is None else reference[1])
            )
    return rows


COLUMNS = (
    "path",
    "defects",
    "run",
    "mean ∣e∣ x",
    "y",
    "z",
    "mean ‖e‖",
    "Δ‖e‖",
    "max ∣e∣ x",
    "y",
    "z",
    "model ∣P − P̃∣ x",
    "y",
    "z",
    "fallbacks",
    "max ∣τ∣ / bound",
)
"""Header cells (∣, not |: a bar would split the Markdown cell)."""


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The Markdown table of ``rows`` (mm, τ in 10⁻³ N·m)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|---|---|---|" + "---:|" * (len(COLUMNS) - 3)]
    for r in rows:
        delta = (
            "–"
            if r["delta_norm_mm"] is None or r["variant"] == "all_on"
            else f"{r['delta_norm_mm']:+.2f}"
        )
        run = r["run"] + ("" if r["completed"] else " (not completed)")
        cells = [
            r["path"],
            r["label"],
            run,
            *(_fmt(r[f"mean_{a}_mm"]) for a in AXES),
            _fmt(r["mean_norm_mm"]),
            delta,
            *(_fmt(r[f"max_{a}_mm"]) for a in AXES),
            *(_fmt(r[f"model_{a}_mm"]) for a in AXES),
            f"{r['fallbacks']} / {r['n_steps']}",
            f"{r['tau_max_mNm']:.2f} / {r['tau_bound_mNm']:.1f} ({r['tau_motor']})",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


CSV_FIELDS = (
    "variant",
    "label",
    "path",
    "run",
    "completed",
    "mean_x_mm",
    "mean_y_mm",
    "mean_z_mm",
    "mean_norm_mm",
    "delta_norm_mm",
    "max_x_mm",
    "max_y_mm",
    "max_z_mm",
    "model_x_mm",
    "model_y_mm",
    "model_z_mm",
    "fallbacks",
    "n_steps",
    "tau_max_mNm",
    "tau_bound_mNm",
    "tau_motor",
)


def csv_text(rows: list[dict[str, Any]]) -> str:
    """The CSV of ``rows``, full precision."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: ("" if r[k] is None else r[k]) for k in CSV_FIELDS})
    return out.getvalue()


def document(rows: list[dict[str, Any]], command: str, model: str, date: str) -> str:
    """The whole Markdown file: title, header lines, table, note."""
    return (
        "# Where the emulated real robot's error comes from\n\n"
        f"- generated by: `{command}`\n- model: `{model}`\n- date: {date}\n\n"
        + markdown_table(rows)
        + "\n"
        + NOTE
        + "\n"
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="artifact store (paths.root)")
    parser.add_argument(
        "--model", default=None, help="model id (default: the store's newest micro_iges_real model)"
    )
    parser.add_argument("--jobs", type=int, default=1, help="tracks run side by side")
    parser.add_argument(
        "--variants",
        default=",".join(VARIANT_NAMES),
        help="comma-separated subset of: " + ", ".join(VARIANT_NAMES),
    )
    parser.add_argument("--paths", default=",".join(PATHS), help="comma-separated paths")
    parser.add_argument(
        "--out",
        default=str(REPO / "docs" / "real_defects.md"),
        help="Markdown output; the CSV goes beside it (.csv)",
    )
    parser.add_argument(
        "--himpc", default=str(Path(sys.executable).with_name("himpc")), help="the himpc executable"
    )
    args = parser.parse_args(argv)
    root = Path(args.root).resolve()
    model = args.model or latest_real_model(root)
    names = [n for n in args.variants.split(",") if n]
    unknown = sorted(set(names) - set(VARIANT_NAMES))
    if unknown:
        parser.error(f"unknown variants {unknown}; choose from {', '.join(VARIANT_NAMES)}")
    variants = [v for v in VARIANTS if v.name in names]
    paths = [p for p in args.paths.split(",") if p]
    # all on and all off first: the bracket of the ablation if it is cut short
    order = sorted(variants, key=lambda v: (v.name not in ("all_on", "all_off"), 0))
    jobs = [(v, p) for v in order for p in paths]
    # one log folder per invocation: a rerun (its runs reused) keeps the first logs
    logs = root / "defect_ablation_logs" / dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")

    def one(job: tuple[Variant, str]) -> tuple[tuple[str, str], str]:
        variant, path = job
        overrides = track_overrides(variant, path, model, str(root))
        run_id = run_track(overrides, logs / f"{variant.name}-{path}.log", args.himpc)
        print(f"{variant.name} {path}: {run_id}", flush=True)
        return (variant.name, path), run_id

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        done = list(pool.map(one, jobs))
    results = {
        key: (run_id, json.loads((root / "runs" / run_id / "metrics.json").read_text()))
        for key, run_id in done
    }
    rows = build_rows(results)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    command = "python scripts/real_defect_ablation.py " + " ".join(
        shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)
    )
    date = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    out.write_text(document(rows, command.strip(), model, date))
    out.with_suffix(".csv").write_text(csv_text(rows))
    print(markdown_table(rows))
    print(f"written {out} and {out.with_suffix('.csv')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
