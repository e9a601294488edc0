"""Where the config tree and the default artifact store are.

The config tree is the top-level ``conf/`` folder of the repository, shipped as the Python
package ``himpc_conf`` (``pyproject.toml``: ``package-dir`` maps ``himpc_conf`` to
``conf``; the yaml files are its package data). A wheel installs it as
``site-packages/himpc_conf``; an editable install maps the name to the checkout's
``conf/``. A source tree used without any install (``PYTHONPATH=<checkout>``) is found
next to ``himpc_cli`` first, so a checkout always runs its own config tree even when
another checkout is installed in the same environment.

The default store (``paths.root``) is ``$HIMPC_ROOT`` if set, else ``./data`` in the
working directory, made absolute when the config is resolved (resolver
``himpc_default_root``), the same for every stage and for the listing commands.
"""

from __future__ import annotations

import importlib.resources
import os
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

CONF_PACKAGE = "himpc_conf"
"""Import name of the packaged config tree."""
ROOT_ENV = "HIMPC_ROOT"
"""Environment variable naming the default artifact store."""
DEFAULT_ROOT_NAME = "data"
"""Default store folder, relative to the working directory."""
_MARKER = "_himpc_hydra.yaml"
"""A file only himpc's config tree has (tells it from any other ``conf/`` folder)."""


@dataclass(frozen=True)
class ConfSource:
    """The config tree in use and how it was found."""

    path: Path
    """Absolute directory holding the primary configs (``collect.yaml`` ...)."""
    origin: str
    """``checkout`` (the ``conf/`` beside ``himpc_cli``) or ``package`` (``himpc_conf``
    from an installed wheel or an editable install)."""


def find_conf() -> ConfSource:
    """Locate the config tree (see the module docstring for the order)."""
    checkout = Path(__file__).resolve().parents[2] / "conf"
    if (checkout / _MARKER).is_file() and (checkout / "__init__.py").is_file():
        return ConfSource(checkout, "checkout")
    try:
        packaged = Path(str(importlib.resources.files(CONF_PACKAGE)))
    except ModuleNotFoundError:
        packaged = None
    if packaged is None or not (packaged / _MARKER).is_file():
        raise RuntimeError(
            f"himpc's config tree was not found: no {checkout} and no "
            f"installed package '{CONF_PACKAGE}' (reinstall himpc)"
        )
    return ConfSource(packaged.resolve(), "package")


CONF: ConfSource = find_conf()
CONF_DIR: Path = CONF.path
"""Directory of the Hydra config tree (absolute)."""


def default_root() -> str:
    """The default store: ``$HIMPC_ROOT`` or ``./data``, as an absolute path."""
    return os.path.abspath(os.path.expanduser(os.environ.get(ROOT_ENV) or DEFAULT_ROOT_NAME))


def default_root_origin() -> str:
    """Where :func:`default_root` came from, for ``himpc info``."""
    if os.environ.get(ROOT_ENV):
        return f"${ROOT_ENV}"
    return f"./{DEFAULT_ROOT_NAME} in the working directory"


def _conf_dir() -> str:
    return str(CONF_DIR)


if not OmegaConf.has_resolver("himpc_default_root"):
    OmegaConf.register_new_resolver("himpc_default_root", default_root)
if not OmegaConf.has_resolver("himpc_conf_dir"):  # files shipped beside the configs
    OmegaConf.register_new_resolver("himpc_conf_dir", _conf_dir)
