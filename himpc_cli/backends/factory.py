"""Backend construction from the ``backend`` config group."""

from __future__ import annotations

from himpc_cli.backends.base import Backend
from himpc_cli.backends.config import DartBackendConfig, NoiseConfig
from himpc_cli.errors import UserError
from himpc_cli.robot.model import RobotModel


def make_backend(cfg: DartBackendConfig, robot: RobotModel, noise: NoiseConfig,
                 seed: int) -> Backend:
    """The backend named by ``cfg.kind``, reset to the home configuration."""
    if cfg.kind == "dart":
        from himpc_cli.backends.dart import DartBackend  # dartpy loads only when used

        return DartBackend(robot, cfg, noise, seed)
    if cfg.kind == "hardware":
        from himpc_cli.hardware.backend import HardwareBackend  # canopen loads only when used
        from himpc_cli.hardware.config import HardwareBackendConfig

        if not isinstance(cfg, HardwareBackendConfig):
            raise UserError("backend.kind: 'hardware' needs the hardware backend's settings: "
                            "select them with backend=hardware")
        return HardwareBackend(robot, cfg, noise, seed)
    raise UserError(f"backend.kind: unknown backend '{cfg.kind}' (available: dart, hardware)")
