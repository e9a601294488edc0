"""The path group beyond the paper: polygon (quintic law per side), lemniscate (figure-
eight), waypoints (CSV, three interpolations); the shipped configs; bad input as one-line
errors; reachability checked before a run; the paper paths' run identity unchanged;
compare's table of its own for non-paper paths."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import assert_user_error, himpc
from omegaconf import OmegaConf
from test_comparison_tables import make_run

from himpc_cli.comparison.gather import _comparable, path_role
from himpc_cli.comparison.other import other_paths_table
from himpc_cli.comparison.tables import table_ii
from himpc_cli.control import PATH_PRESETS, PathConfig, make_path
from himpc_cli.control.shapes import normalise_path, path_identity
from himpc_cli.errors import UserError
from himpc_cli.hydra_bridge import StageSpec, compose_config, split_hydra, validate_stage

TRACK = StageSpec("track", "track", "himpc_cli.stages.track:run_track")
PAPER_KEYS = ("shape", "center", "size", "z", "duration", "start", "start_angle", "direction")


def _path(*overrides: str) -> PathConfig:
    job, _ = split_hydra(compose_config("track", list(overrides)))
    return OmegaConf.to_object(job).path


def _fd_velocity(path, t: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return (path.position(t + h) - path.position(t - h)) / (2 * h)


def _csv(tmp_path: Path, text: str, name: str = "wp.csv") -> Path:
    file = tmp_path / name
    file.write_text(text)
    return file


# ----------------------------------------------------------------------- polygon
def test_triangle_config_visits_its_corners_at_rest() -> None:
    cfg = _path("path=triangle")
    assert cfg.shape == "polygon" and len(cfg.vertices) == 3
    path = make_path(cfg)
    corners = np.array([[*v, cfg.z] for v in cfg.vertices])
    np.testing.assert_allclose(path.key_times, [0, 20, 40, 60], atol=1e-6)  # equal sides
    np.testing.assert_allclose(path.position(path.key_times), [*corners, corners[0]], atol=1e-12)
    np.testing.assert_allclose(path.velocity(path.key_times), 0.0, atol=1e-12)
    t = np.linspace(0.3, 59.7, 97)
    np.testing.assert_allclose(path.velocity(t), _fd_velocity(path, t), atol=1e-8)
    # mid-side: the quintic law is at half the side
    np.testing.assert_allclose(path.position(10.0), corners[:2].mean(0), atol=1e-9)
    # the first corner is the paper circle's first point (same approach from home)
    np.testing.assert_allclose(path.position(0.0), make_path("circle").position(0.0))


def test_polygon_side_timing_and_3d_vertices() -> None:
    verts = [[0.0, 0.0], [0.03, 0.0], [0.0, 0.01, 0.05]]
    by_length = make_path(PathConfig(shape="polygon", vertices=verts, duration=12.0))
    sides = np.array([0.03, math.hypot(0.03, 0.01, 0.005), math.hypot(0.01, 0.005)])
    np.testing.assert_allclose(np.diff(by_length.key_times), 12.0 * sides / sides.sum())
    equal = make_path(
        PathConfig(shape="polygon", vertices=verts, duration=12.0, side_timing="equal")
    )
    np.testing.assert_allclose(equal.key_times, [0, 4, 8, 12])
    np.testing.assert_allclose(equal.position(8.0), [0.0, 0.01, 0.05])
    assert equal.position(2.0)[2] == pytest.approx(0.045)  # 2-D vertices at path.z


# ----------------------------------------------------------------------- lemniscate
def test_lemniscate_is_a_closed_figure_eight() -> None:
    cfg = _path("path=lemniscate")
    path = make_path(cfg)
    a, (cx, cy) = cfg.size, cfg.center
    t = np.linspace(0.0, cfg.duration, 4001)
    p = path.position(t)
    np.testing.assert_allclose(p[0], p[-1], atol=1e-15)
    np.testing.assert_allclose(p[0], [cx, cy, cfg.z])  # φ0 = 0: the crossing
    assert p[:, 0].max() == pytest.approx(cx + a, abs=1e-7)
    assert p[:, 0].min() == pytest.approx(cx - a, abs=1e-7)
    assert p[:, 1].max() - cy == pytest.approx(a / 2, abs=1e-7)
    # a figure-eight: the curve passes the crossing once more at mid-time
    np.testing.assert_allclose(path.position(cfg.duration / 2), [cx, cy, cfg.z], atol=1e-15)
    lobes = np.sign(p[1:-1, 0] - cx)
    assert set(lobes[lobes != 0]) == {-1.0, 1.0}
    inner = t[1:-1]
    np.testing.assert_allclose(path.velocity(inner), _fd_velocity(path, inner), atol=1e-8)
    np.testing.assert_allclose(path.velocity(np.array([0.0, cfg.duration])), 0.0)


# ----------------------------------------------------------------------- helix
def test_helix_turns_and_climbs() -> None:
    cfg = _path("path=helix")
    path = make_path(cfg)
    t = np.linspace(0.0, cfg.duration, 8001)
    p = path.position(t)
    r = np.hypot(p[:, 0] - cfg.center[0], p[:, 1] - cfg.center[1])
    np.testing.assert_allclose(r, cfg.size, rtol=1e-12)
    assert p[0, 2] == pytest.approx(cfg.z) and p[-1, 2] == pytest.approx(cfg.z + cfg.rise)
    assert np.all(np.diff(p[:, 2]) >= -1e-15)  # it only climbs
    phase = np.unwrap(np.arctan2(p[:, 1], p[:, 0]))
    assert phase[-1] - phase[0] == pytest.approx(2 * np.pi * cfg.turns, rel=1e-9)
    inner = t[1:-1]
    np.testing.assert_allclose(path.velocity(inner), _fd_velocity(path, inner), atol=1e-8)
    np.testing.assert_allclose(path.velocity(np.array([0.0, cfg.duration])), 0.0)


@pytest.mark.parametrize(
    "override, culprit", [("path.turns=0", "path.turns"), ("path.rise=nan", "path.rise")]
)
def test_bad_helix_keys_are_named(override: str, culprit: str) -> None:
    from himpc_cli.config.validate import check_path

    job, _ = split_hydra(compose_config("track", ["path=helix", override]))
    with pytest.raises(UserError, match=culprit):
        check_path(job.path)


# ----------------------------------------------------------------------- waypoints
@pytest.mark.parametrize("interpolation", ["cubic", "pchip", "linear"])
def test_waypoints_pass_through_the_file(tmp_path: Path, interpolation: str) -> None:
    file = _csv(tmp_path, "t,x,y,z\n5,10,0,45\n7,5,5,46\n10,0,8,45\n15,10,0,45\n")
    cfg = PathConfig(
        shape="waypoints",
        file=str(file),
        interpolation=interpolation,
        length_to_m=0.001,
        duration=20.0,
    )
    path = make_path(cfg)
    np.testing.assert_allclose(path.key_times, [0, 4, 10, 20])  # (t - 5) * 20 / 10
    np.testing.assert_allclose(
        path.position(path.key_times),
        np.array([[10, 0, 45], [5, 5, 46], [0, 8, 45], [10, 0, 45]]) * 1e-3,
        atol=1e-15,
    )
    t = np.array([1.0, 6.0, 13.0, 17.0])
    np.testing.assert_allclose(path.velocity(t), _fd_velocity(path, t), atol=1e-8)
    if interpolation == "cubic":  # clamped: at rest at both ends
        end = path.curve.evaluate(np.array([0.0, 20.0]))[1]
        np.testing.assert_allclose(end, 0.0, atol=1e-15)


def test_shipped_waypoints_config(tmp_path: Path) -> None:
    cfg = _path("path=waypoints")
    assert Path(cfg.file).is_file()
    path = make_path(cfg)
    np.testing.assert_allclose(path.position(0.0), [0.015, 0.0, 0.045])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("t,x,y\n0,1,2\n1,2,3\n", "has no column(s) z (it has: t, x, y"),
        ("t,x,y,z\n0,1,2,3\n", "needs at least 2 waypoints"),
        ("t,x,y,z\n0,1,2,3\n2,1,2,3\n2,1,2,4\n", "row 3: times must increase strictly"),
        ("t,x,y,z\n0,1,2,3\n1,a,2,3\n", "non-numeric values"),
        ("t,x,y,z\n0,1,2,3\n1,,2,3\n", "row 2: empty or non-finite"),
    ],
)
def test_bad_waypoint_files(tmp_path: Path, text: str, message: str) -> None:
    file = _csv(tmp_path, text)
    with pytest.raises(UserError, match="^path.file: ") as err:
        validate_stage(TRACK, ["path=waypoints", f"path.file={file}"], False)
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        (["path.shape=hexagon"], "path.shape"),
        (["path=polygon", "path.vertices=[[0.01,0],[0,0.01]]"], "path.vertices"),
        (["path=polygon", "path.vertices=[[0.01,0],[0,0.01],[0,0,0,1]]"], "path.vertices[2]"),
        (["path=polygon", "path.vertices=[[0.01,0],[0.01,0],[0,0.01]]"], "path.vertices[1]"),
        (["path=polygon", "path.side_timing=fast"], "path.side_timing"),
        (["path=waypoints", "path.interpolation=spline9"], "path.interpolation"),
        (["path=waypoints", "path.length_to_m=0"], "path.length_to_m"),
        (["path=waypoints", "path.file=null"], "path.file"),
        (["path=waypoints", "path.file=/nonexistent/wp.csv"], "path.file"),
        (["path=waypoints", "path.file=/tmp"], "path.file"),
    ],
)
def test_bad_path_config_is_one_line_error(overrides: list[str], field: str) -> None:
    with pytest.raises(UserError) as err:
        validate_stage(TRACK, overrides, False)
    assert str(err.value).startswith(f"{field}: ") and "\n" not in str(err.value)


def test_bad_path_through_the_cli_stores_nothing(tmp_path: Path) -> None:
    result = himpc("track", "path=polygon", "path.vertices=[[0.01,0]]", f"paths.root={tmp_path}")
    assert_user_error(result, "path.vertices: a polygon needs at least 3 vertices, got 1")
    assert not (tmp_path / "runs").exists()


# ----------------------------------------------------------------------- reachability
def test_unreachable_point_is_named_before_the_run() -> None:
    from himpc_cli.robot.config import RobotConfig
    from himpc_cli.robot.model import RobotModel
    from himpc_cli.tracking.setup import check_workspace

    # a 50 mm tool with all-positive link-length errors (the approximate tool 69.3 mm
    # long): a figure-eight about the tool axis has its crossing out of reach at z = 45 mm
    robot = RobotModel(
        dataclasses.replace(
            RobotConfig(),
            link_lengths=[3e-3, 8e-3, 10e-3, 8e-3, 10e-3, 6e-3, 5e-3],
            link_length_errors=[2e-3, 2e-3, 3e-3, 3e-3, 4e-3, 3e-3, 2.3e-3],
        )
    )
    cfg = dataclasses.replace(
        _path("path=lemniscate"),
        center=[0.0, 0.0],
        size=0.015,
        start_angle=math.pi / 2,
        duration=10.0,
    )
    with pytest.raises(UserError) as err:
        check_workspace(make_path(cfg), robot, 0.5)
    text = str(err.value)
    assert text.startswith("path: the point at τ = ") and "mm, is outside the workspace" in text
    assert "\n" not in text and "nothing was run" in text
    # the shipped one is reachable, corners of the triangle too (for the default robot too)
    for name, model in [
        (n, r) for n in ("lemniscate", "triangle") for r in (robot, RobotModel(RobotConfig()))
    ]:
        cfg = dataclasses.replace(_path(f"path={name}"), duration=10.0)
        theta = check_workspace(make_path(cfg), model, 1.0)
        assert theta.shape == (5,)


# ----------------------------------------------------------------------- identity
def test_paper_paths_keep_their_run_identity() -> None:
    """The run id hashes the path dict: for the paper's paths it is exactly the eight keys
    it always had (so stored runs of reproduce are reused, not recomputed)."""
    for name in ("circle", "square", "circle10"):
        cfg = _path(f"path={name}")
        assert cfg == PATH_PRESETS[name]
        as_dict = dataclasses.asdict(cfg)
        identity = path_identity(cfg, as_dict)
        assert identity == {k: as_dict[k] for k in PAPER_KEYS}
        assert list(identity) == list(PAPER_KEYS)


def test_waypoint_identity_is_the_file_content(tmp_path: Path) -> None:
    one = _csv(tmp_path, "t,x,y,z\n0,0,0,0\n1,1,1,1\n", "a.csv")
    two = _csv(tmp_path, "t,x,y,z\n0,0,0,0\n1,1,1,1\n", "b.csv")
    other = _csv(tmp_path, "t,x,y,z\n0,0,0,0\n1,1,1,2\n", "c.csv")

    def ident(file: Path) -> dict:
        cfg = PathConfig(shape="waypoints", file=str(file))
        return path_identity(cfg, dataclasses.asdict(cfg))

    assert ident(one) == ident(two) != ident(other)
    assert "file" not in ident(one) and len(ident(one)["file_sha256"]) == 64


def test_stored_run_config_matches_a_job_config_with_new_keys() -> None:
    """A run stored before the path group grew keys (reproduce finds runs by config)."""
    job = OmegaConf.to_container(split_hydra(compose_config("track", []))[0], resolve=True)
    old = {**job, "path": {k: job["path"][k] for k in PAPER_KEYS}}
    assert old != job and _comparable(old) == _comparable(job)
    assert normalise_path({"shape": "custom", "a": 1}) == {"shape": "custom", "a": 1}


# ----------------------------------------------------------------------- compare
def test_compare_puts_other_paths_in_a_table_of_their_own() -> None:
    paper = [make_run("run-c1", "himpc", "circle"), make_run("run-s1", "primary", "square")]
    tri = make_run("run-t1", "himpc", "circle")
    tri.manifest["path"] = {
        "shape": "polygon",
        "vertices": [[0, 0], [1, 0], [0, 1]],
        "duration": 60.0,
        "start": "on_path",
    }
    fig8 = make_run("run-l1", "primary", "circle", err_norm=3.25, tau=12.0)
    fig8.manifest["path"] = {
        "shape": "lemniscate",
        "size": 0.012,
        "duration": 60.0,
        "start": "on_path",
    }
    assert [path_role(r.path) for r in (tri, fig8)] == ["other", "other"]
    a, _ = table_ii([*paper, tri, fig8])
    assert [row[0][2] for row in a.rows] == ["run-c1", "run-s1"]
    other = other_paths_table([*paper, tri, fig8])
    assert [row[0][2] for row in other.rows] == ["run-t1", "run-l1"]
    assert other.rows[0][0][0].startswith("polygon 3 vertices, T = 60 s")
    assert other.rows[1][0][0].startswith("lemniscate 12 mm")
    cells = other.rows[1][1]
    assert cells[9].ours == 3.25 and all(c.paper is None for c in cells)
    assert cells[14].ours == pytest.approx(1.2) and cells[14].ours_mark  # beyond the bound
    assert other.rows[0][0][3] == tri.model
    assert other_paths_table(paper) is None


@pytest.mark.parametrize("value", ["-1", "two", "1.5"])
def test_bad_blas_threads_is_one_line_error(value: str) -> None:
    with pytest.raises(UserError) as err:
        validate_stage(TRACK, [f"run.blas_threads={value}"], False)
    assert str(err.value).startswith("run.blas_threads: ") and "\n" not in str(err.value)


def test_bad_home_roll_is_one_line_error() -> None:
    with pytest.raises(UserError) as err:
        validate_stage(TRACK, ["run.home_roll=datum"], False)
    assert str(err.value).startswith("run.home_roll: ") and "\n" not in str(err.value)
    validate_stage(TRACK, ["run.home_roll=zero"], False)


def test_closed_loop_blas_threads_are_limited_and_restored() -> None:
    """``run.blas_threads`` holds numpy's BLAS to that many threads inside the loop only."""
    from threadpoolctl import threadpool_info

    from himpc_cli.tracking.loop import _blas_threads

    def blas_threads() -> list[int]:
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before = blas_threads()
    with _blas_threads(1):
        assert blas_threads() and set(blas_threads()) == {1}
    assert blas_threads() == before
    with _blas_threads(0):
        assert blas_threads() == before
