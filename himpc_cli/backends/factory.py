"""Backend construction from the ``backend`` config group."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from himpc_cli import interrupts
from himpc_cli.backends.base import Backend
from himpc_cli.backends.config import DartBackendConfig, NoiseConfig
from himpc_cli.errors import UserError
from himpc_cli.robot.model import RobotModel


def make_backend(
    cfg: DartBackendConfig,
    robot: RobotModel,
    noise: NoiseConfig,
    seed: int,
    log_dir: Path | None = None,
) -> Backend:
    """The backend named by ``cfg.kind``, reset to the home configuration. ``log_dir``:
    the hardware session log's folder when ``backend.log_dir`` is null
    (``hardware.backend.session_log_dir``)."""
    if cfg.kind == "dart":
        from himpc_cli.backends.dart import DartBackend  # dartpy loads only when used

        return DartBackend(robot, cfg, noise, seed)
    if cfg.kind == "hardware":
        from himpc_cli.hardware.backend import HardwareBackend  # canopen loads only when used
        from himpc_cli.hardware.config import HardwareBackendConfig

        if not isinstance(cfg, HardwareBackendConfig):
            raise UserError(
                "backend.kind: 'hardware' needs the hardware backend's settings: "
                "select them with backend=hardware"
            )
        return HardwareBackend(robot, cfg, noise, seed, log_dir)
    raise UserError(f"backend.kind: unknown backend '{cfg.kind}' (available: dart, hardware)")


def stage_log_dir(cfg: DartBackendConfig, store_root: Path, stage: str) -> Path | None:
    """The folder of a stage's hardware session log when ``backend.log_dir`` is null:
    ``<store_root>/logs/<stage>-<UTC time>-<pid>/`` (``hardware.backend.session_log_dir``;
    created by the session); None for the other backends."""
    if cfg.kind != "hardware":
        return None
    from himpc_cli.hardware.backend import session_log_dir

    return session_log_dir(store_root, stage)


@contextmanager
def closing_backend(backend: Backend) -> Iterator[Backend]:
    """``backend``, closed on every exit; after Ctrl-C / SIGTERM the interrupt's line names
    a hardware session's log (a fault's message names it already)."""
    try:
        yield backend
    except KeyboardInterrupt:
        backend.close()
        log = getattr(backend, "session_log", None)
        if log is not None:
            interrupts.note_session_log(log)
        raise
    finally:
        backend.close()
