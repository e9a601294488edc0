"""SIGINT and SIGTERM as one line, from the first instruction of ``himpc`` to its exit.

``install`` is the first call of ``cli.main``, before torch, Hydra or a stage is imported:
from then on SIGINT raises ``KeyboardInterrupt`` and SIGTERM ``errors.Terminated`` (a
``KeyboardInterrupt``), so an interrupted stage cleans up as after Ctrl-C (an unfinished
artifact's temp folder is removed, nothing half-written stays). Whoever catches the
interrupt prints ``line(exc)`` on stderr and exits ``exit_code(exc)`` (130 after SIGINT,
143 after SIGTERM), without a traceback: ``cli.main`` around the imports,
``cli_group.HimpcGroup`` around a command, ``hydra_bridge.run_stage`` around a stage.

The line says what was stored. The stage runner reports the progress of the command:
``stage_started`` right before a stage's body runs, ``note_stored`` for every artifact the
stage's store wrote (or found already complete), ``stage_finished`` once the stage
returned. Before ``stage_started`` the command is in its start-up (imports, composition,
validation) and nothing was stored. ``at_exit`` (the command has ended, the interpreter
shuts down) makes a signal print the line and leave at once. A multirun's jobs may run in
other processes: its line does not list their artifacts.

A hardware run installs its own handlers for its duration (a quick stop first; see
``hardware/backend.py``) and puts these back when it closes.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from dataclasses import dataclass, field
from types import FrameType

from himpc_cli.errors import EXIT_INTERRUPTED, EXIT_TERMINATED, Terminated

SIGNALS = (signal.SIGINT, signal.SIGTERM)


@dataclass
class Progress:
    """How far the current command got (what an interrupt line reports)."""

    starting: bool = True
    """In start-up: imports, or a stage command's composition and validation (False in
    a command that is no stage)."""
    stage: str | None = None
    """The stage whose body was started (None: none yet)."""
    running: bool = False
    """Whether that stage's body is running (False once it returned)."""
    result: str | None = None
    """What the finished stage returned (its artifact id, a report's path)."""
    stored: list[tuple[str, str]] = field(default_factory=list)
    """(kind folder, id) of every artifact stored and complete, in order."""
    sweep: bool = False
    """A multirun: its jobs may run in other processes (their artifacts are not listed)."""
    ended: bool = False
    """The command has ended (the interpreter shuts down)."""
    session_log: str | None = None
    """A hardware session's log that the interrupt left (named on the line)."""


PROGRESS = Progress()
"""The progress of the command running in this process (``begin`` resets it)."""


def begin(starting: bool = True) -> None:
    """A new command starts in this process: nothing started, nothing stored;
    ``starting``: it is in start-up (False: a command that is no stage)."""
    PROGRESS.starting = starting
    PROGRESS.stage, PROGRESS.running, PROGRESS.result = None, False, None
    PROGRESS.stored.clear()
    PROGRESS.sweep = PROGRESS.ended = False
    PROGRESS.session_log = None


def sweep_started(name: str) -> None:
    """The jobs of a multirun of stage ``name`` are launched now."""
    PROGRESS.sweep = True
    PROGRESS.stage = PROGRESS.stage or name


def stage_started(name: str) -> None:
    """The body of stage ``name`` starts now (the start-up is over)."""
    PROGRESS.stage, PROGRESS.running, PROGRESS.starting = name, True, False


def stage_finished(result: object) -> None:
    """The running stage returned ``result``."""
    PROGRESS.running = False
    PROGRESS.result = None if result is None else str(result)


def note_stored(kind: str, artifact_id: str) -> None:
    """Artifact ``artifact_id`` of store folder ``kind`` (``datasets``, ``models``, ...) is
    stored and complete."""
    if (kind, artifact_id) not in PROGRESS.stored:
        PROGRESS.stored.append((kind, artifact_id))


def note_session_log(path: object) -> None:
    """An interrupted hardware session left its log at ``path``."""
    PROGRESS.session_log = str(path)


def signal_name(exc: BaseException) -> str:
    """``SIGTERM`` for ``errors.Terminated``, else ``SIGINT``."""
    return "SIGTERM" if isinstance(exc, Terminated) else "SIGINT"


def exit_code(exc: BaseException) -> int:
    """143 after SIGTERM (``errors.Terminated``), 130 after SIGINT."""
    return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED


MAX_NAMED = 4
"""An interrupt line names at most this many stored artifacts (the rest are counted)."""


def _stored_text(stored: list[tuple[str, str]]) -> str:
    """'dataset ds-… was stored and is complete' / '..., model md-… and 3 more artifacts
    were stored and are complete'."""
    names = [f"{kind.removesuffix('s')} {artifact_id}" for kind, artifact_id in stored]
    if len(names) == 1:
        return f"{names[0]} was stored and is complete"
    if len(names) > MAX_NAMED:
        names = [*names[: MAX_NAMED - 1], f"{len(names) - MAX_NAMED + 1} more artifacts"]
    return f"{', '.join(names[:-1])} and {names[-1]} were stored and are complete"


def line(exc: BaseException, progress: Progress = PROGRESS) -> str:
    """The one line an interrupt ``exc`` prints: the signal, when it came (start-up, a
    running stage, after the stage), what was stored and where an interrupted hardware
    session's log is."""
    text = _line(exc, progress)
    if progress.session_log is not None:
        text += f"; hardware session log: {progress.session_log}"
    return text


def _line(exc: BaseException, progress: Progress) -> str:
    sig = signal_name(exc)
    what = f"{'terminated' if sig == 'SIGTERM' else 'interrupted'} ({sig})"
    stored = _stored_text(progress.stored) if progress.stored else ""
    if progress.sweep:
        done = f"{stored}; " if stored else ""
        return (
            f"{progress.stage} multirun {what}: {done}the jobs that finished keep their "
            "artifacts, an unfinished one was not stored"
        )
    if progress.stage is None:
        when = (
            " after the command ended"
            if progress.ended
            else " during start-up"
            if progress.starting
            else ""
        )
        return f"{what}: {stored}" if stored else f"{what}{when}: nothing was stored"
    if progress.running:
        if stored:
            return f"{progress.stage} {what}: {stored}; anything unfinished was not stored"
        return f"{progress.stage} {what}: the unfinished artifact was not stored"
    if stored:
        return f"{what}: {stored}"
    done = f" ({progress.result})" if progress.result else ""
    return f"{what} after {progress.stage} finished{done}: nothing new was stored"


def report(exc: BaseException) -> int:
    """Print ``line(exc)`` on stderr (on a fresh line after a terminal's ``^C``); returns
    the exit code."""
    lead = "\n" if sys.stderr.isatty() else ""
    print(f"{lead}{line(exc)}", file=sys.stderr, flush=True)
    return exit_code(exc)


def _raise(signum: int, frame: FrameType | None) -> None:
    if signum == signal.SIGTERM:
        raise Terminated()
    raise KeyboardInterrupt


def _report_and_leave(signum: int, frame: FrameType | None) -> None:
    exc: BaseException = Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()
    code = report(exc)
    try:
        sys.stdout.flush()
    except (OSError, ValueError):  # a closed or broken stdout: nothing more to say
        pass
    os._exit(code)


def _set_handlers(handler: signal.Handlers | object) -> None:
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in SIGNALS:
        # an ignored signal stays ignored (SIGINT of a shell's background job, nohup)
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, handler)  # type: ignore[arg-type]


def install() -> None:
    """SIGINT raises ``KeyboardInterrupt``, SIGTERM ``Terminated`` (main thread only; a
    signal the process inherited as ignored stays ignored); the command's progress starts
    afresh."""
    begin()
    _set_handlers(_raise)


def at_exit() -> None:
    """The command has ended: a signal now prints its line and exits at once (the
    interpreter's shutdown has nothing a clean-up would need)."""
    PROGRESS.ended = True
    _set_handlers(_report_and_leave)
