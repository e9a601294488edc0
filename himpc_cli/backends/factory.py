"""Backend construction from the ``backend`` config group."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from himpc_cli.backends.base import Backend
from himpc_cli.backends.config import DartBackendConfig, NoiseConfig
from himpc_cli.errors import UserError
from himpc_cli.robot.model import RobotModel


def make_backend(cfg: DartBackendConfig, robot: RobotModel, noise: NoiseConfig,
                 seed: int, log_dir: Path | None = None) -> Backend:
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
            raise UserError("backend.kind: 'hardware' needs the hardware backend's settings: "
                            "select them with backend=hardware")
        return HardwareBackend(robot, cfg, noise, seed, log_dir)
    raise UserError(f"backend.kind: unknown backend '{cfg.kind}' (available: dart, hardware)")


@contextmanager
def backend_session(cfg: DartBackendConfig, robot: RobotModel, noise: NoiseConfig, seed: int,
                    store_root: Path, stage: str) -> Iterator[Backend]:
    """``make_backend`` for one stage (a ``ValueError`` of the backend's construction as a
    ``UserError``), closed on every exit. A hardware session logs to
    ``<store_root>/logs/<stage>-<UTC time>-<pid>/`` unless ``backend.log_dir`` is set;
    after Ctrl-C / SIGTERM a note on stderr names its log (a fault's message names it
    already)."""
    log_dir = None
    if cfg.kind == "hardware":
        from himpc_cli.hardware.backend import session_log_dir

        log_dir = session_log_dir(store_root, stage)
    try:
        backend = make_backend(cfg, robot, noise, seed, log_dir)
    except ValueError as exc:  # a setting the backend's own checks refuse
        raise UserError(f"backend: {exc}") from None
    try:
        yield backend
    except KeyboardInterrupt:
        backend.close()
        log = getattr(backend, "session_log", None)
        if log is not None:
            print(f"note: hardware session log (interrupted): {log}", file=sys.stderr)
        raise
    finally:
        backend.close()
