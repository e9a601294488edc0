"""scripts/real_defect_ablation.py: the variants' overrides (against the real study's track
steps and the composed config) and the table built from hand-made metrics."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from omegaconf import OmegaConf
from script_module import load_script

from himpc_cli.hydra_bridge import compose_config, split_hydra

REPO = Path(__file__).resolve().parents[1]


ABL = load_script("real_defect_ablation")
BASE = [
    "backend=hardware",
    "backend.emulate=true",
    "backend.defects.enabled=true",
    "backend.drives.pdo_timeout=1.0",
    "backend.drives.heartbeat_timeout=2.0",
    "backend.defects.session=1",
    "posterior=laplace",
    "controller=himpc_real",
    "path=square_real",
    "model=md-abc",
    "paths.root=/s",
]
Z = "[0.0,0.0,0.0,0.0,0.0]"


def test_study_track_matches_the_real_experiment() -> None:
    real = OmegaConf.load(REPO / "conf" / "experiment" / "real.yaml")
    assert list(ABL.STUDY_TRACK) == list(real.track)
    assert ABL.CONTROLLER in real.controllers
    assert set(ABL.PATHS) == set(real.tracks)


def test_variant_overrides() -> None:
    got = {v.name: ABL.track_overrides(v, "square_real", "md-abc", "/s") for v in ABL.VARIANTS}
    assert got == {
        "all_on": BASE,
        "no_backlash": [*BASE, f"backend.defects.backlash={Z}"],
        "no_hysteresis": [*BASE, f"backend.defects.hysteresis={Z}"],
        "no_lag_deadband": [
            *BASE,
            "backend.defects.position_lag=0.0",
            f"backend.defects.position_deadband={Z}",
        ],
        "no_homing": [*BASE, f"backend.defects.home_offset_std={Z}"],
        "same_homing": [item.replace("session=1", "session=0") for item in BASE],
        "no_tracker_rate": [*BASE, "backend.defects.tracker_rate=0.0"],
        # replaced in place: Hydra refuses a key given twice
        "all_off": [item.replace("defects.enabled=true", "defects.enabled=false") for item in BASE],
    }


@pytest.mark.parametrize("name", ["no_lag_deadband", "all_off"])
def test_variant_composes(name: str) -> None:
    variant = next(v for v in ABL.VARIANTS if v.name == name)
    overrides = ABL.track_overrides(variant, "circle_real", "latest", "/s")
    job, _ = split_hydra(compose_config("track", overrides))
    defects = job.backend.defects
    assert defects.enabled is (name != "all_off")
    if name == "no_lag_deadband":
        assert defects.position_lag == 0.0 and list(defects.position_deadband) == [0.0] * 5
        assert list(defects.backlash) == [0.0, 0.6, 0.6, 0.6, 0.6]


def _metrics(ex: float, norm: float, fallbacks: int, tau: list[float]) -> dict[str, Any]:
    return {
        "completed": fallbacks < 10,
        "err_mean_mm": {"x": ex, "y": 1.0, "z": 0.25},
        "err_max_mm": {"x": 2 * ex, "y": 3.0, "z": 0.5},
        "err_norm_mean_mm": norm,
        "model_err_mean_mm": {"x": ex + 0.5, "y": 1.25, "z": 0.125},
        "fallbacks": fallbacks,
        "n_steps": 300,
        "tau_max": tau,
        "torque_bound": [0.0043, 0.0043, 0.002, 0.0043],
        "motors": ["elbow1", "elbow2", "pitch", "yaw"],
    }


def test_table_from_metrics() -> None:
    results = {
        ("all_off", "circle_real"): ("run-c0", _metrics(0.5, 1.0, 0, [1e-4, 2e-4, 1e-4, 1e-4])),
        ("all_on", "circle_real"): ("run-c1", _metrics(2.25, 2.5, 0, [1e-4, 5e-4, 2e-4, 1e-4])),
        ("no_backlash", "square_real"): (
            "run-s2",
            _metrics(1.0, 1.5, 12, [2.5e-3, 1e-4, 1.5e-3, 0.0]),
        ),
    }
    rows = ABL.build_rows(results)
    assert [(r["variant"], r["path"]) for r in rows] == [
        ("all_on", "circle"),
        ("all_off", "circle"),
        ("no_backlash", "square"),
    ]
    assert rows[1]["delta_norm_mm"] == pytest.approx(-1.5)
    assert rows[2]["delta_norm_mm"] is None  # no all-on square
    assert rows[2]["tau_motor"] == "pitch"  # 1.5/2.0 beats 2.5/4.3
    assert rows[2]["tau_max_mNm"] == pytest.approx(1.5)
    table = ABL.markdown_table(rows).splitlines()
    assert len(table) == 5
    assert all(line.count("|") == len(ABL.COLUMNS) + 1 for line in table)
    assert table[2] == (
        "| circle | all defects on (the study) | run-c1 | 2.25 | 1.00 | 0.25 | "
        "2.50 | – | 4.50 | 3.00 | 0.50 | 2.75 | 1.25 | 0.12 | 0 / 300 | "
        "0.50 / 4.3 (elbow2) |"
    )
    assert table[3] == (
        "| circle | all defects off | run-c0 | 0.50 | 1.00 | 0.25 | 1.00 | -1.50 "
        "| 1.00 | 3.00 | 0.50 | 1.00 | 1.25 | 0.12 | 0 / 300 | "
        "0.10 / 2.0 (pitch) |"
    )
    assert table[4] == (
        "| square | backlash off | run-s2 (not completed) | 1.00 | 1.00 | 0.25 "
        "| 1.50 | – | 2.00 | 3.00 | 0.50 | 1.50 | 1.25 | 0.12 | 12 / 300 | "
        "1.50 / 2.0 (pitch) |"
    )
    csv_lines = ABL.csv_text(rows).splitlines()
    assert csv_lines[0].split(",") == list(ABL.CSV_FIELDS)
    assert csv_lines[2].split(",")[:10] == [
        "all_off",
        "all defects off",
        "circle",
        "run-c0",
        "True",
        "0.5",
        "1.0",
        "0.25",
        "1.0",
        "-1.5",
    ]
    assert csv_lines[3].split(",")[9] == ""
    doc = ABL.document(
        rows, "python scripts/real_defect_ablation.py --root /s", "md-abc", "2026-12-23 21:00 UTC"
    )
    assert doc.splitlines()[2:5] == [
        "- generated by: `python scripts/real_defect_ablation.py --root /s`",
        "- model: `md-abc`",
        "- date: 2026-12-23 21:00 UTC",
    ]
    assert "noise" in doc.splitlines()[-1]


def test_latest_real_model(tmp_path: Path) -> None:
    for mid, robot, created in [
        ("md-a", "micro_iges_real", "2026-01-02"),
        ("md-b", "micro_iges", "2026-01-03"),
        ("md-c", "micro_iges_real", "2026-01-01"),
    ]:
        (tmp_path / "models" / mid).mkdir(parents=True)
        (tmp_path / "models" / mid / "manifest.json").write_text(
            f'{{"id": "{mid}", "robot": {{"name": "{robot}"}}, "created": "{created}"}}'
        )
    assert ABL.latest_real_model(tmp_path) == "md-a"
