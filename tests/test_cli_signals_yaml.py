"""Hostile config yamls and signals, each one line without a traceback: a python tag or a
YAML error in a ``--config-dir`` file (exit 2, the file and line named, nothing run or
stored), SIGINT / SIGTERM from the first instruction of ``himpc`` (start-up, after an
artifact was stored, after the command ended: exit 130 / 143, the line says what was
stored), an unknown command (exit 2), a run without tracking steps (no numpy warning)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from cli_helpers import assert_user_error, himpc

from himpc_cli import interrupts
from himpc_cli.config.yaml_errors import yaml_error_line
from himpc_cli.errors import EXIT_INTERRUPTED, EXIT_TERMINATED, Terminated
from himpc_cli.store import ArtifactStore

HIMPC_SCRIPT = Path(sys.executable).parent / "himpc"
"""The installed console script (the real entry point); ``python -m himpc_cli.cli``
without one."""
SIGTERM_BIT = 1 << (signal.SIGTERM - 1)
"""SIGTERM's bit in /proc/<pid>/status SigCgt (caught signals)."""


def _command() -> list[str]:
    if HIMPC_SCRIPT.is_file():
        return [str(HIMPC_SCRIPT)]
    return [sys.executable, "-m", "himpc_cli.cli"]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}


def _one_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


# ------------------------------------------------------------------ config yamls
PATH_YAML = """\
defaults:
  - circle
  - _self_
name: {name}
radius: {radius}
"""


def _config_dir(tmp_path: Path, name: str, radius: str) -> Path:
    folder = tmp_path / "my_conf"
    (folder / "path").mkdir(parents=True)
    (folder / "path" / f"{name}.yaml").write_text(PATH_YAML.format(name=name, radius=radius))
    return folder


@pytest.mark.parametrize(
    "tag",
    [
        '!!python/object/apply:os.system ["touch {marker}"]',
        "!!python/object/new:subprocess.Popen [[touch, {marker}]]",
        "!!python/name:os.system",
    ],
)
def test_python_tag_in_config_dir_is_one_line_and_runs_nothing(tmp_path: Path, tag: str) -> None:
    marker = tmp_path / "code_ran"
    folder = _config_dir(tmp_path, "evil", tag.format(marker=marker))
    root = tmp_path / "store"
    result = himpc(
        "track", "--config-dir", folder, "path=evil", "model=md-000000000000", f"paths.root={root}"
    )
    line = assert_user_error(
        result, str(folder / "path" / "evil.yaml"), "line 5", "python tags are not allowed"
    )
    assert tag.split()[0].split("[")[0] in line  # the tag as written
    assert not marker.exists()
    assert not root.exists()  # refused before any work: nothing stored, no Hydra record


def test_python_tag_in_info_is_one_line(tmp_path: Path) -> None:
    folder = tmp_path / "my_conf"
    (folder / "robot").mkdir(parents=True)
    (folder / "robot" / "evil.yaml").write_text("name: !!python/name:os.system\n")
    result = himpc("collect", "--config-dir", folder, "robot=evil", "--cfg", "job")
    assert_user_error(result, str(folder / "robot" / "evil.yaml"), "line 1", "refused")


@pytest.mark.parametrize(
    ("radius", "line_no", "problem"),
    [
        ("[0.01, 0.02\nduration: 3", "line 6", "expected ',' or ']'"),
        ("0.01\nradius: 0.02", "line 6", "duplicate key radius"),
        ("0.01\n\tduration: 3", "line 6", "cannot start any token"),
        ("a: b: c", "line 5", "mapping values are not allowed"),
    ],
)
def test_yaml_syntax_error_names_file_and_line(
    tmp_path: Path, radius: str, line_no: str, problem: str
) -> None:
    folder = _config_dir(tmp_path, "broken", radius)
    root = tmp_path / "store"
    result = himpc(
        "track",
        "--config-dir",
        folder,
        "path=broken",
        "model=md-000000000000",
        f"paths.root={root}",
    )
    assert_user_error(result, f"{folder / 'path' / 'broken.yaml'}, {line_no}", problem)
    assert not root.exists()


def test_python_tag_in_a_reproduce_step_is_a_user_error(tmp_path: Path) -> None:
    """A study step composed inside ``reproduce`` (its own composition)."""
    from himpc_cli.errors import UserError
    from himpc_cli.stages.reproduce import compose_stage

    folder = _config_dir(tmp_path, "evil", "!!python/name:os.system")
    with pytest.raises(UserError, match=r"evil\.yaml, line 5: tag '!!python/name:os\.system'"):
        compose_stage(
            "track", [f"hydra.searchpath=['file://{folder}']", "path=evil", "model=md-000000000000"]
        )


STUDY_YAML = """\
defaults:
  - smoke
  - _self_
name: mine
controllers: [pinv]
tracks: [circle, evil]
"""


def test_python_tag_in_a_study_path_stops_reproduce_before_its_first_step(tmp_path: Path) -> None:
    """The study's own config composes (the path is only a name there); its track step
    loads the file: checked before the collect step runs."""
    folder = _config_dir(tmp_path, "evil", "!!python/name:os.system")
    (folder / "experiment").mkdir()
    (folder / "experiment" / "mine.yaml").write_text(STUDY_YAML)
    root = tmp_path / "store"
    result = himpc("reproduce", "--config-dir", folder, "experiment=mine", f"paths.root={root}")
    assert_user_error(
        result, "track", f"{folder / 'path' / 'evil.yaml'}, line 5", "python tags are not allowed"
    )
    assert not root.exists()  # no dataset, no results folder, no Hydra record


@pytest.mark.slow
@pytest.mark.parametrize(
    "experiment", ["smoke", "paper", "cover", "real", "real_dart", "real_dir", "real_smoke"]
)
def test_every_step_of_a_packaged_study_passes_the_up_front_check(experiment: str) -> None:
    from himpc_cli.hydra_bridge import compose_config, split_hydra
    from himpc_cli.stages.reproduce import check_study

    job, _ = split_hydra(compose_config("reproduce", [f"experiment={experiment}"]))
    check_study(job.experiment, ["paths.root=/nonexistent/store"])


def test_config_yaml_is_read_with_safe_loaders_only() -> None:
    """No unsafe yaml call in the package (OmegaConf.load and yaml.safe_load are safe)."""
    package = Path(interrupts.__file__).parent
    unsafe = ("yaml.load(", "unsafe_load", "full_load", "FullLoader", "UnsafeLoader", "yaml.Loader")
    hits = [
        f"{path.relative_to(package)}: {word}"
        for path in package.rglob("*.py")
        for word in unsafe
        if word in path.read_text(encoding="utf-8")
    ]
    assert hits == []


def test_yaml_error_line_of_a_string() -> None:
    with pytest.raises(yaml.YAMLError) as raised:
        yaml.safe_load("a: 1\nb: !!python/object/apply:os.system [ls]\n")
    assert yaml_error_line(raised.value) == (
        "<unicode string>, line 2: tag '!!python/object/apply:os.system' refused (python "
        "tags are not allowed in config files: plain YAML only, nothing was run)"
    )


# ------------------------------------------------------------------ unknown command
@pytest.mark.parametrize(
    ("args", "named", "listed"),
    [
        (["frobnicate"], "frobnicate", "collect, train-bnn"),
        (["store", "frob"], "store frob", "verify, repair"),
    ],
)
def test_unknown_command_is_one_line(args: list[str], named: str, listed: str) -> None:
    line = assert_user_error(himpc(*args))
    assert line.startswith(f"error: no such command '{named}' (commands: {listed}")


# ------------------------------------------------------------------ signals
def _default_sigint() -> None:
    """SIGINT not ignored in the child (pytest may run as a shell's background job,
    whose SIGINT is ignored and stays ignored in ``himpc``)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _wait_for_handlers(proc: subprocess.Popen[str], timeout: float = 30.0) -> None:
    """Until ``proc`` catches SIGTERM (``interrupts.install`` ran; Python alone does not
    catch it)."""
    status = Path(f"/proc/{proc.pid}/status")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        fields = dict(line.split(":", 1) for line in status.read_text().splitlines() if ":" in line)
        if int(fields["SigCgt"].strip(), 16) & SIGTERM_BIT:
            return
        time.sleep(0.005)
    raise AssertionError("himpc never installed its SIGTERM handler")


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="needs /proc")
@pytest.mark.parametrize(
    ("sig", "code", "text"),
    [
        (signal.SIGINT, EXIT_INTERRUPTED, "interrupted (SIGINT)"),
        (signal.SIGTERM, EXIT_TERMINATED, "terminated (SIGTERM)"),
    ],
)
def test_signal_during_start_up_is_one_line(
    tmp_path: Path, sig: signal.Signals, code: int, text: str
) -> None:
    """The signal comes right after the entry point's first instruction, while it still
    imports torch and Hydra (seconds before the stage could store anything)."""
    root = tmp_path / "store"
    proc = subprocess.Popen(
        [*_command(), "collect", "collection=smoke", f"paths.root={root}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        cwd=tmp_path,
        preexec_fn=_default_sigint,
    )
    try:
        _wait_for_handlers(proc)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == code, (out, err)
    assert _one_line(err) == f"{text} during start-up: nothing was stored"
    assert out == ""
    assert not (root / "datasets").exists()


FAKE_COLLECT = textwrap.dedent("""
    import os, signal, sys, types

    when, sig, root = sys.argv[1], getattr(signal, sys.argv[2]), sys.argv[3]

    def run_collect(cfg, store):
        store.write_artifact("datasets", "ds-123456789abc", {"samples.txt": b"x"},
                             {"source": "test"})
        print("ds-123456789abc", flush=True)
        if when == "stored":
            os.kill(os.getpid(), sig)
        return "ds-123456789abc"

    module = types.ModuleType("himpc_cli.stages.collect")
    module.run_collect = run_collect
    sys.modules["himpc_cli.stages.collect"] = module  # the bridge imports this one
    if when == "finished":  # while the bridge finishes the command (Hydra's record)
        import himpc_cli.hydra_bridge as bridge
        bridge._keep_record = lambda record, target: os.kill(os.getpid(), sig)
    if when == "ended":  # while the interpreter shuts down
        import atexit, time
        atexit.register(lambda: (os.kill(os.getpid(), sig), time.sleep(30)))
    from himpc_cli.cli import main
    sys.argv = ["himpc", "collect", f"paths.root={root}"]
    main()
""")


@pytest.mark.parametrize(
    ("when", "sig", "code", "expected"),
    [
        (
            "stored",
            "SIGINT",
            EXIT_INTERRUPTED,
            "collect interrupted (SIGINT): dataset "
            "ds-123456789abc was stored and is complete; anything unfinished was not stored",
        ),
        (
            "stored",
            "SIGTERM",
            EXIT_TERMINATED,
            "collect terminated (SIGTERM): dataset "
            "ds-123456789abc was stored and is complete; anything unfinished was not stored",
        ),
        (
            "finished",
            "SIGTERM",
            EXIT_TERMINATED,
            "terminated (SIGTERM): dataset ds-123456789abc was stored and is complete",
        ),
        (
            "ended",
            "SIGINT",
            EXIT_INTERRUPTED,
            "interrupted (SIGINT): dataset ds-123456789abc was stored and is complete",
        ),
    ],
)
def test_signal_after_an_artifact_was_stored_says_what(
    tmp_path: Path, when: str, sig: str, code: int, expected: str
) -> None:
    """The real entry point and bridge; the stage is a stand-in that stores a dataset,
    prints its id and is signalled at a fixed point (deterministic)."""
    root = tmp_path / "store"
    proc = subprocess.run(
        [sys.executable, "-c", FAKE_COLLECT, when, sig, str(root)],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == code, (proc.stdout, proc.stderr)
    assert _one_line(proc.stderr) == expected
    assert proc.stdout.strip().splitlines()[-1] == "ds-123456789abc"
    ArtifactStore(root).verify("datasets", "ds-123456789abc")  # stored and complete
    leftovers = [p for p in (root / "datasets").iterdir() if p.name != "ds-123456789abc"]
    assert leftovers == []


def test_in_process_interrupt_names_what_was_stored(runner, fake_stage, tmp_path: Path) -> None:
    """A stage that stored an artifact, then a real SIGTERM: the store the bridge hands
    the stage reported it; the next command starts afresh."""
    app, stage = fake_stage
    root = tmp_path / "store"

    def store_then_die(cfg: object) -> None:
        stage.calls[-1]["store"].write_artifact(
            "datasets", "ds-aaaaaaaaaaaa", {"samples.txt": b"x"}, {}
        )
        os.kill(os.getpid(), signal.SIGTERM)

    stage.behaviour = store_then_die
    result = runner.invoke(app, ["collect", f"paths.root={root}"])
    assert result.exit_code == EXIT_TERMINATED
    assert _one_line(result.stderr) == (
        "collect terminated (SIGTERM): dataset "
        "ds-aaaaaaaaaaaa was stored and is complete; "
        "anything unfinished was not stored"
    )
    stage.behaviour = lambda cfg: KeyboardInterrupt()
    again = runner.invoke(app, ["collect", f"paths.root={root}"])
    assert again.exit_code == EXIT_INTERRUPTED
    assert _one_line(again.stderr) == (
        "collect interrupted (SIGINT): the unfinished artifact was not stored"
    )
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # restored


def test_interrupt_in_composition_is_start_up(monkeypatch, tmp_path: Path) -> None:
    import himpc_cli.hydra_bridge as bridge

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(bridge, "validate_stage", interrupted)
    result = himpc("collect", f"paths.root={tmp_path / 'store'}")
    assert result.exit_code == EXIT_INTERRUPTED
    assert _one_line(result.stderr) == "interrupted (SIGINT) during start-up: nothing was stored"
    assert not (tmp_path / "store").exists()


def test_interrupt_in_a_store_command_is_one_line(monkeypatch, tmp_path: Path) -> None:
    """Not a stage: the root command group prints the line (typer alone exits 130
    without a word, after SIGTERM too)."""
    import himpc_cli.views as views

    def terminated(*args: object, **kwargs: object) -> None:
        raise Terminated()

    monkeypatch.setattr(views, "print_listing", terminated)
    result = himpc("datasets", "--root", tmp_path)
    assert result.exit_code == EXIT_TERMINATED
    assert _one_line(result.stderr) == "terminated (SIGTERM): nothing was stored"


@pytest.mark.parametrize(
    ("progress", "exc", "expected"),
    [
        (
            interrupts.Progress(),
            KeyboardInterrupt(),
            "interrupted (SIGINT) during start-up: nothing was stored",
        ),
        (
            interrupts.Progress(ended=True),
            Terminated(),
            "terminated (SIGTERM) after the command ended: nothing was stored",
        ),
        (
            interrupts.Progress(starting=False),
            Terminated(),
            "terminated (SIGTERM): nothing was stored",
        ),
        (
            interrupts.Progress(stage="track", running=True),
            Terminated(),
            "track terminated (SIGTERM): the unfinished artifact was not stored",
        ),
        (
            interrupts.Progress(stage="collect", result="ds-1"),
            KeyboardInterrupt(),
            "interrupted (SIGINT) after collect finished (ds-1): nothing new was stored",
        ),
        (
            interrupts.Progress(
                stage="reproduce", running=True, stored=[("datasets", "ds-1"), ("models", "md-2")]
            ),
            KeyboardInterrupt(),
            "reproduce interrupted (SIGINT): dataset ds-1 and model md-2 "
            "were stored and are complete; anything unfinished was not stored",
        ),
        (
            interrupts.Progress(stage="reproduce", stored=[("runs", f"run-{i}") for i in range(6)]),
            KeyboardInterrupt(),
            "interrupted (SIGINT): run run-0, run run-1, run run-2 and 3 more "
            "artifacts were stored and are complete",
        ),
        (
            interrupts.Progress(stage="track", sweep=True),
            Terminated(),
            "track multirun terminated (SIGTERM): the jobs that finished keep their artifacts, "
            "an unfinished one was not stored",
        ),
    ],
)
def test_interrupt_line(progress: interrupts.Progress, exc: BaseException, expected: str) -> None:
    assert interrupts.line(exc, progress) == expected
    assert interrupts.exit_code(exc) == (
        EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED
    )


def test_install_keeps_an_ignored_signal_ignored() -> None:
    saved = {sig: signal.getsignal(sig) for sig in interrupts.SIGNALS}
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a shell's background job
        interrupts.install()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
        with pytest.raises(Terminated):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        interrupts.begin()


def test_entry_module_is_light() -> None:
    """Importing the entry point imports neither torch, Hydra nor the commands (so its
    handlers are in place before they load)."""
    code = (
        "import sys, himpc_cli.cli; print(sorted(m for m in ('torch', 'hydra', "
        "'typer', 'himpc_cli.commands') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=_env(), check=True
    ).stdout
    assert out.strip() == "[]"


# ------------------------------------------------------------------ a run without steps
def test_zero_step_run_computes_without_warnings() -> None:
    from himpc_cli.control.models import Bounds
    from himpc_cli.report.png import figure_files
    from himpc_cli.tracking.config import TrackSettings
    from himpc_cli.tracking.figures import path_figure, uncertainty_figure
    from himpc_cli.tracking.loop import RunRecord
    from himpc_cli.tracking.metrics import compute_metrics, summary_table

    bounds = Bounds(position=np.ones(2), velocity=np.ones(2), torque=np.ones(2))
    record = RunRecord(duration=1.0, dt=0.2, stop_reason="hardware fault at step 0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for start in ("home", "on_path"):
            metrics = compute_metrics(record, bounds, "himpc", start, TrackSettings(), ["a", "b"])
            assert metrics["n_steps"] == 0 and metrics["err_norm_mean_mm"] is None
            rows = {row[0]: row[1] for row in summary_table(metrics).rows}
            assert rows["tracking steps"].startswith("no steps")
        assert figure_files("p", path_figure(record, "himpc", "t"))["p.png"].startswith(b"\x89PNG")
        assert figure_files("u", uncertainty_figure(record, "himpc", "t"))["u.pdf"].startswith(
            b"%PDF"
        )
