"""Simulated logs of a tendon-driven continuum robot, the own-data workflow's test data.

The robot: one constant-curvature segment, backbone length ``L`` = 120 mm, three tendons at
120° spacing, ``r`` = 6 mm from the backbone. Tendon displacements l_i [mm] (pull > 0) are
logged as the commands; the tip [mm] as a motion-capture system would see it:

* hysteresis: each tendon acts through a play operator (backlash, half-width ``--play``
  mm), l_eff,k = clip(l_eff,k−1, l_k − h, l_k + h), so the tip depends on the direction
  the tendon last moved in (the mean of a model of l alone cannot follow it);
* bending: u = 2/(3r) Σ l_eff,i cos φ_i, v = 2/(3r) Σ l_eff,i sin φ_i, bending angle
  θ = √(u² + v²)·(1 − 0.08 θ₀²) (a mildly stiffening backbone), plane φ = atan2(v, u);
* the common mode shortens the backbone: L_eff = L − 0.8 · mean(l_eff);
* tip of the arc: x = L_eff (1 − cos θ)/θ · cos φ, y = the same · sin φ,
  z = L_eff sin θ / θ;
* anisotropic Gaussian measurement noise, std ``--noise`` (default 3.5 / 5.2 / 0.35 mm,
  the spread of a real robot's tip at a fixed command).

With ``--hold-every K`` the robot pauses after every K-th sample and logs ``--hold-rows``
more samples at the same command (repeated postures: ``import-data`` estimates the tip noise
from them); without it no posture repeats.

Motion patterns (20 Hz): the training file holds ``sweep`` (incommensurate sinusoids per
tendon), ``circle`` (the bending plane turning at several bending angles) and ``radial``
(in-and-out bends at fixed planes); the validation file a different pattern, ``rose``
(a four-petal rose curve of the bending direction), inside the same workspace.

Usage::

    python scripts/make_continuum_data.py OUT_DIR [--rows-per-pattern 1000] [--seed 0]

writes ``OUT_DIR/continuum_train.csv`` and ``OUT_DIR/continuum_validation.csv``; columns
``time_s, pattern, servo_1_mm, servo_2_mm, servo_3_mm, tip_x_mm, tip_y_mm, tip_z_mm``.
``tests/data/`` holds a small pair made with ``--rows-per-pattern 150``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

LENGTH_MM = 120.0
"""Backbone length [mm]."""
OFFSET_MM = 6.0
"""Tendon distance from the backbone [mm]."""
PHI = np.deg2rad([90.0, 210.0, 330.0])
"""Tendon angles around the backbone [rad]."""
RATE_HZ = 20.0
"""Logging rate [Hz]."""
MAX_BEND = 1.0
"""Largest commanded bending angle [rad]."""


def tendons_for_bend(theta: np.ndarray, phi: np.ndarray, common: np.ndarray) -> np.ndarray:
    """Tendon displacements [mm] (N, 3) that bend by ``theta`` [rad] in plane ``phi``
    [rad], plus a common-mode pull ``common`` [mm] (the ideal, hysteresis-free inverse)."""
    return OFFSET_MM * theta[:, None] * np.cos(phi[:, None] - PHI[None, :]) + common[:, None]


def play(commands: np.ndarray, half_width: float) -> np.ndarray:
    """The play (backlash) operator applied per tendon along the rows; (N, 3) [mm]."""
    out = np.empty_like(commands)
    state = commands[0].copy()
    for k, value in enumerate(commands):
        state = np.clip(state, value - half_width, value + half_width)
        out[k] = state
    return out


def tip_of(effective: np.ndarray) -> np.ndarray:
    """Noiseless tip [mm] (N, 3) of the effective tendon displacements (N, 3) [mm]."""
    u = 2.0 / (3.0 * OFFSET_MM) * effective @ np.cos(PHI)
    v = 2.0 / (3.0 * OFFSET_MM) * effective @ np.sin(PHI)
    theta0 = np.hypot(u, v)
    theta = theta0 * (1.0 - 0.08 * theta0**2)
    phi = np.arctan2(v, u)
    length = LENGTH_MM - 0.8 * effective.mean(axis=1)
    safe = np.where(theta > 1e-9, theta, 1.0)
    radial = np.where(theta > 1e-9, length * (1.0 - np.cos(theta)) / safe, 0.5 * length * theta)
    axial = np.where(theta > 1e-9, length * np.sin(theta) / safe, length)
    return np.column_stack([radial * np.cos(phi), radial * np.sin(phi), axial])


def pattern(name: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """Commanded tendon displacements [mm] (n, 3) of one motion pattern."""
    t = np.arange(n) / RATE_HZ
    common = 0.8 * np.sin(2 * np.pi * 0.013 * t + rng.uniform(0, 2 * np.pi))
    if name == "sweep":
        freqs = np.array([0.031, 0.047, 0.059])
        phases = rng.uniform(0, 2 * np.pi, 3)
        bend = OFFSET_MM * MAX_BEND * 0.55 * np.sin(2 * np.pi * freqs * t[:, None] + phases)
        return bend + common[:, None]
    if name == "circle":
        theta = MAX_BEND * (0.25 + 0.7 * (0.5 - 0.5 * np.cos(2 * np.pi * 0.02 * t)))
        phi = 2 * np.pi * 0.05 * t
        return tendons_for_bend(theta, phi, common)
    if name == "radial":
        theta = MAX_BEND * 0.95 * np.abs(np.sin(2 * np.pi * 0.04 * t))
        phi = np.deg2rad(37.0) * np.floor(t * 0.2) + rng.uniform(0, 2 * np.pi)
        return tendons_for_bend(theta, phi, common)
    if name == "rose":
        phi = 2 * np.pi * 0.02 * t
        theta = MAX_BEND * (0.1 + 0.8 * np.abs(np.cos(2 * phi)))
        return tendons_for_bend(theta, phi, common)
    raise ValueError(f"unknown pattern {name!r}")


def with_holds(commands: np.ndarray, every: int, hold_rows: int) -> np.ndarray:
    """``commands`` (n, 3) with every ``every``-th row repeated ``hold_rows`` more times
    (the robot pausing there); unchanged for ``every`` = 0."""
    if every <= 0:
        return commands
    counts = np.ones(len(commands), dtype=int)
    counts[every - 1 :: every] += hold_rows
    return np.repeat(commands, counts, axis=0)


def log_of(
    names: list[str],
    rows: int,
    seed: int,
    noise_mm: np.ndarray,
    half_width: float,
    hold_every: int = 0,
    hold_rows: int = 4,
) -> pd.DataFrame:
    """One log file: the patterns one after the other, each from its own start (with
    pauses of ``hold_rows`` samples after every ``hold_every``-th one, if > 0)."""
    rng = np.random.default_rng(seed)
    parts = []
    for name in names:
        commands = with_holds(pattern(name, rows, rng), hold_every, hold_rows)
        n = len(commands)
        tip = tip_of(play(commands, half_width)) + rng.normal(0.0, noise_mm, (n, 3))
        part = pd.DataFrame(
            {
                "pattern": name,
                **{f"servo_{i + 1}_mm": commands[:, i] for i in range(3)},
                **{f"tip_{a}_mm": tip[:, k] for k, a in enumerate("xyz")},
            }
        )
        parts.append(part)
    frame = pd.concat(parts, ignore_index=True)
    frame.insert(0, "time_s", np.arange(len(frame)) / RATE_HZ)
    return frame.round(4)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="output directory")
    parser.add_argument("--rows-per-pattern", type=int, default=1000)
    parser.add_argument(
        "--validation-rows",
        type=int,
        default=None,
        help="rows of the rose pattern (default: rows per pattern)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--noise",
        type=float,
        nargs=3,
        default=[3.5, 5.2, 0.35],
        metavar=("X", "Y", "Z"),
        help="tip noise std per axis [mm]",
    )
    parser.add_argument("--play", type=float, default=0.3, help="backlash half-width [mm]")
    parser.add_argument(
        "--hold-every",
        type=int,
        default=0,
        help="training file: pause after every K-th sample (0: never)",
    )
    parser.add_argument(
        "--hold-rows", type=int, default=4, help="extra samples logged during a pause"
    )
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    noise = np.asarray(args.noise)
    train = log_of(
        ["sweep", "circle", "radial"],
        args.rows_per_pattern,
        args.seed,
        noise,
        args.play,
        args.hold_every,
        args.hold_rows,
    )
    val = log_of(
        ["rose"], args.validation_rows or args.rows_per_pattern, args.seed + 1000, noise, args.play
    )
    train.to_csv(args.out / "continuum_train.csv", index=False)
    val.to_csv(args.out / "continuum_validation.csv", index=False)
    print(f"wrote {len(train)} + {len(val)} rows to {args.out}")


if __name__ == "__main__":
    main()
