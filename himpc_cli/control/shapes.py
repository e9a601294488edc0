"""The path shapes beyond the paper's circle and square: ``polygon``, ``lemniscate``,
``helix`` and ``waypoints`` (group ``path``, ``PathConfig``), the checks of their settings
and the part of a path config that identifies a run.

Each shape is a curve τ ↦ (P_d(τ), dP_d/dτ) on τ ∈ [0, T] [s] → [m], [m/s], evaluated on
an array of path times already clipped to [0, T] (``ReferencePath`` holds it constant
outside and zeroes the velocity there):

* ``polygon``: vertices V_0..V_{n-1} (x-y at height ``z``, or 3-D), closed back to V_0;
  side i takes d_i (T · |V_{i+1} − V_i| / perimeter for ``side_timing: length``, T / n for
  ``equal``) with the quintic law q(u) = 10u³ − 15u⁴ + 6u⁵ from corner to corner, so the
  tip stops at every corner (zero velocity and acceleration), as on the square.
* ``lemniscate``: the figure-eight of Gerono about (c_x, c_y) at height z,
  x = c_x + a sin φ, y = c_y + a sin φ cos φ (±a in x, ±a/2 in y; a = ``size``), with
  φ(τ) = φ₀ + dir · 2π q(τ/T): one full figure-eight, at rest at both ends.
* ``helix``: a circle of radius r = ``size`` about (c_x, c_y) climbing from ``z`` to
  ``z + rise``, x = c_x + r cos φ, y = c_y + r sin φ, z = z_0 + rise · q(τ/T), with
  φ(τ) = φ₀ + dir · 2π · ``turns`` · q(τ/T): several turns about the shaft axis (the roll
  a circling path needs, ``tracking/reach.py``), at rest at both ends.
* ``waypoints``: the rows (t_i, x_i, y_i, z_i) of a CSV file, times mapped linearly onto
  [0, T] (τ_i = T (t_i − t_0)/(t_last − t_0)), positions times ``length_to_m``, and
  interpolated by ``interpolation``: ``cubic`` (scipy ``CubicSpline`` with clamped ends,
  i.e. zero velocity at τ = 0 and T, C² in between), ``pchip`` (``PchipInterpolator``,
  shape preserving, C¹) or ``linear`` (piecewise linear, a velocity jump per waypoint).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from himpc_cli.control.config import PathConfig

PAPER_SHAPES = ("circle", "square")
"""Shapes of the paper's paths (their runs go into Table II)."""
SHAPES = (*PAPER_SHAPES, "polygon", "lemniscate", "helix", "waypoints")
"""Every value ``path.shape`` accepts."""
SIDE_TIMINGS = ("length", "equal")
"""Values of ``path.side_timing``."""
INTERPOLATIONS = ("cubic", "pchip", "linear")
"""Values of ``path.interpolation``."""
WAYPOINT_COLUMNS = ("t", "x", "y", "z")
"""Columns a waypoint CSV must have."""

_COMMON_KEYS = ("shape", "duration", "start")
_IDENTITY_KEYS: dict[str, tuple[str, ...]] = {
    # the paper's shapes keep every key they always had, so their runs keep their ids
    "circle": ("shape", "center", "size", "z", "duration", "start", "start_angle", "direction"),
    "square": ("shape", "center", "size", "z", "duration", "start", "start_angle", "direction"),
    "lemniscate": ("shape", "center", "size", "z", "duration", "start", "start_angle", "direction"),
    "helix": (
        "shape",
        "center",
        "size",
        "z",
        "duration",
        "start",
        "start_angle",
        "direction",
        "turns",
        "rise",
    ),
    "polygon": (*_COMMON_KEYS, "vertices", "side_timing", "z"),
    "waypoints": (*_COMMON_KEYS, "interpolation", "length_to_m"),
}


class Curve(Protocol):
    """A shape's P_d(τ) and dP_d/dτ on path times clipped to [0, T]."""

    key_times: np.ndarray
    """Path times the workspace check must include (corners, waypoints) [s]."""

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positions (M, 3) [m], velocities (M, 3) [m/s]) at path times ``t`` (M,) [s]."""
        ...


def quintic(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quintic time law q(u) and dq/du on u ∈ [0, 1] (clipped outside)."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2), 30.0 * u**2 * (1.0 - u) ** 2


def polygon_vertices(cfg: PathConfig) -> np.ndarray:
    """The polygon's corners (n, 3) [m]; ``ValueError`` naming ``path.vertices``."""
    rows = [list(v) for v in cfg.vertices]
    if len(rows) < 3:
        raise ValueError(f"path.vertices: a polygon needs at least 3 vertices, got {len(rows)}")
    out = []
    for i, v in enumerate(rows):
        if len(v) not in (2, 3):
            raise ValueError(
                f"path.vertices[{i}]: needs 2 ([x, y], at path.z) or 3 "
                f"([x, y, z]) entries [m], got {len(v)}"
            )
        if not all(
            isinstance(c, int | float) and not isinstance(c, bool) and np.isfinite(c) for c in v
        ):
            raise ValueError(f"path.vertices[{i}]: must be finite numbers [m], got {v}")
        out.append([float(v[0]), float(v[1]), float(v[2]) if len(v) == 3 else float(cfg.z)])
    corners = np.asarray(out)
    sides = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
    for i, length in enumerate(sides):
        if length < 1e-9:
            j = (i + 1) % len(corners)
            raise ValueError(
                f"path.vertices[{j}]: coincides with path.vertices[{i}] (a side of zero length)"
            )
    return corners


class Polygon:
    """Closed polygon, quintic law per side (module docstring)."""

    def __init__(self, cfg: PathConfig) -> None:
        if cfg.side_timing not in SIDE_TIMINGS:
            raise ValueError(
                f"path.side_timing: must be one of {', '.join(SIDE_TIMINGS)}, "
                f"got {cfg.side_timing!r}"
            )
        self.corners = polygon_vertices(cfg)
        self.ends = np.roll(self.corners, -1, axis=0)
        lengths = np.linalg.norm(self.ends - self.corners, axis=1)
        n = len(lengths)
        share = lengths / lengths.sum() if cfg.side_timing == "length" else np.full(n, 1.0 / n)
        self.side_times = float(cfg.duration) * share
        self.key_times = np.concatenate([[0.0], np.cumsum(self.side_times)])
        self.key_times[-1] = float(cfg.duration)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        side = np.clip(
            np.searchsorted(self.key_times, t, side="right") - 1, 0, len(self.side_times) - 1
        )
        d = self.side_times[side]
        q, dq = quintic((t - self.key_times[side]) / d)
        delta = self.ends[side] - self.corners[side]
        return self.corners[side] + q[:, None] * delta, (dq / d)[:, None] * delta


class Lemniscate:
    """Figure-eight of Gerono, quintic law on the phase (module docstring)."""

    def __init__(self, cfg: PathConfig) -> None:
        self.cfg = cfg
        self.duration = float(cfg.duration)
        self.key_times = np.array([0.0, self.duration])

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.cfg
        q, dq = quintic(t / self.duration)
        phi = cfg.start_angle + cfg.direction * 2.0 * np.pi * q
        dphi = cfg.direction * 2.0 * np.pi * dq / self.duration
        a = float(cfg.size)
        pos = np.column_stack(
            [
                cfg.center[0] + a * np.sin(phi),
                cfg.center[1] + a * np.sin(phi) * np.cos(phi),
                np.full_like(phi, float(cfg.z)),
            ]
        )
        vel = np.column_stack(
            [a * np.cos(phi) * dphi, a * np.cos(2.0 * phi) * dphi, np.zeros_like(phi)]
        )
        return pos, vel


def waypoint_file(cfg: PathConfig) -> Path:
    """The waypoint CSV as an existing file; ``ValueError`` naming ``path.file``."""
    if cfg.file is None or not str(cfg.file).strip():
        raise ValueError("path.file: the waypoints shape needs a CSV file (path.file=...)")
    path = Path(str(cfg.file)).expanduser()
    if path.is_dir():
        raise ValueError(f"path.file: {path} is a directory, not a CSV file")
    if not path.is_file():
        raise ValueError(f"path.file: no such file {path}")
    return path


def read_waypoints(cfg: PathConfig) -> tuple[np.ndarray, np.ndarray]:
    """(times (M,) [s] as in the file, positions (M, 3) [m]) of the waypoint CSV;
    ``ValueError`` naming ``path.file`` or ``path.length_to_m`` on bad content."""
    import pandas as pd

    factor = cfg.length_to_m
    if isinstance(factor, bool) or not np.isfinite(factor) or factor <= 0.0:
        raise ValueError(f"path.length_to_m: must be > 0, got {factor!r}")
    path = waypoint_file(cfg)
    try:
        frame = pd.read_csv(path, skipinitialspace=True)
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise ValueError(
            f"path.file: {path.name} is not a readable CSV: {str(exc).splitlines()[0]}"
        ) from None
    frame.columns = [str(c).strip() for c in frame.columns]
    missing = [c for c in WAYPOINT_COLUMNS if c not in frame.columns]
    if missing:
        raise ValueError(
            f"path.file: {path.name} has no column(s) {', '.join(missing)} "
            f"(it has: {', '.join(frame.columns) or 'none'}; needs t, x, y, z)"
        )
    try:
        values = frame[list(WAYPOINT_COLUMNS)].to_numpy(dtype=float)
    except ValueError as exc:
        raise ValueError(
            f"path.file: non-numeric values in {path.name}: {str(exc).splitlines()[0]}"
        ) from None
    if not np.all(np.isfinite(values)):
        row = int(np.flatnonzero(~np.all(np.isfinite(values), axis=1))[0])
        raise ValueError(f"path.file: {path.name} row {row + 1}: empty or non-finite value")
    if len(values) < 2:
        raise ValueError(f"path.file: {path.name} needs at least 2 waypoints, got {len(values)}")
    t = values[:, 0]
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        row = int(np.flatnonzero(steps <= 0.0)[0]) + 1
        raise ValueError(
            f"path.file: {path.name} row {row + 1}: times must increase strictly "
            f"(t = {t[row - 1]:g} then {t[row]:g} s)"
        )
    return t, values[:, 1:] * float(factor)


class Waypoints:
    """Interpolated waypoints of a CSV file (module docstring)."""

    def __init__(self, cfg: PathConfig) -> None:
        from scipy.interpolate import CubicSpline, PchipInterpolator, make_interp_spline

        if cfg.interpolation not in INTERPOLATIONS:
            raise ValueError(
                f"path.interpolation: must be one of {', '.join(INTERPOLATIONS)}, "
                f"got {cfg.interpolation!r}"
            )
        t, points = read_waypoints(cfg)
        duration = float(cfg.duration)
        self.key_times = duration * (t - t[0]) / (t[-1] - t[0])
        self.key_times[-1] = duration
        self.points = points
        if cfg.interpolation == "cubic":
            self._spline: Any = CubicSpline(self.key_times, points, axis=0, bc_type="clamped")
        elif cfg.interpolation == "pchip":
            self._spline = PchipInterpolator(self.key_times, points, axis=0)
        else:
            self._spline = make_interp_spline(self.key_times, points, k=1, axis=0)
        self._derivative = self._spline.derivative()

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self._spline(t)), np.asarray(self._derivative(t))


class Helix:
    """Circle climbing by ``rise`` over ``turns`` turns, quintic law (module docstring)."""

    def __init__(self, cfg: PathConfig) -> None:
        for key in ("turns", "rise"):
            value = getattr(cfg, key)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not (np.isfinite(value))
            ):
                raise ValueError(f"path.{key}: must be a finite number, got {value!r}")
        if cfg.turns <= 0.0:
            raise ValueError(f"path.turns: must be > 0, got {cfg.turns!r}")
        self.cfg = cfg
        self.duration = float(cfg.duration)
        self.key_times = np.array([0.0, self.duration])

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.cfg
        q, dq = quintic(t / self.duration)
        sweep = cfg.direction * 2.0 * np.pi * float(cfg.turns)
        phi = cfg.start_angle + sweep * q
        dphi = sweep * dq / self.duration
        r, rise = float(cfg.size), float(cfg.rise)
        pos = np.column_stack(
            [
                cfg.center[0] + r * np.cos(phi),
                cfg.center[1] + r * np.sin(phi),
                float(cfg.z) + rise * q,
            ]
        )
        vel = np.column_stack(
            [-r * np.sin(phi) * dphi, r * np.cos(phi) * dphi, rise * dq / self.duration]
        )
        return pos, vel


def make_curve(cfg: PathConfig) -> Curve:
    """The curve of a non-paper shape (``polygon``, ``lemniscate``, ``helix``,
    ``waypoints``)."""
    builders = {
        "polygon": Polygon,
        "lemniscate": Lemniscate,
        "helix": Helix,
        "waypoints": Waypoints,
    }
    if cfg.shape not in builders:
        raise ValueError(f"path.shape: must be one of {', '.join(SHAPES)}, got {cfg.shape!r}")
    return builders[cfg.shape](cfg)


def path_identity(cfg: PathConfig, as_dict: dict[str, Any]) -> dict[str, Any]:
    """The part of ``as_dict`` (``cfg`` as a plain dict) that identifies a run: the keys
    the shape uses (the circle and square keep exactly their historical keys), and for
    ``waypoints`` the sha256 of the file's bytes instead of its location."""
    keys = _IDENTITY_KEYS.get(cfg.shape)
    if keys is None:
        raise ValueError(f"path.shape: must be one of {', '.join(SHAPES)}, got {cfg.shape!r}")
    out = {k: as_dict[k] for k in keys if k in as_dict}
    if cfg.shape == "polygon":  # 0 and 0.0 are the same corner
        out["vertices"] = polygon_vertices(cfg).tolist()
    if cfg.shape == "waypoints":
        out["file_sha256"] = hashlib.sha256(waypoint_file(cfg).read_bytes()).hexdigest()
    return out


def normalise_path(path: dict[str, Any]) -> dict[str, Any]:
    """A stored or composed path dict reduced to the keys its shape uses (for comparing a
    job's config with a stored run's; unknown shapes are returned unchanged)."""
    keys = _IDENTITY_KEYS.get(str(path.get("shape")))
    if keys is None:
        return dict(path)
    out = {k: path[k] for k in keys if k in path}
    if path.get("shape") == "waypoints" and "file" in path:
        out["file"] = path["file"]
    return out


def describe_path(path: dict[str, Any]) -> str:
    """A short label of a path dict, e.g. ``circle 15 mm``, ``polygon 3 vertices``,
    ``waypoints demo.csv (cubic)``."""
    shape = str(path.get("shape", "?"))
    if shape == "polygon":
        return f"polygon {len(path.get('vertices') or [])} vertices"
    if shape == "waypoints":
        name = Path(str(path.get("file") or "?")).name
        return f"waypoints {name} ({path.get('interpolation', '?')})"
    return f"{shape} {float(path.get('size', 0.0)) * 1e3:g} mm"
