"""Package layout that pyproject.toml cannot state by itself: the top-level ``conf/`` folder
ships as the package ``himpc_conf`` (its subfolders as ``himpc_conf.<group>``, the yaml files
as package data), so a wheel and an editable install both carry the config tree while the
repository keeps ``conf/`` at the top level. Everything else is in pyproject.toml."""

from pathlib import Path

from setuptools import find_namespace_packages, find_packages, setup

CONF = Path(__file__).parent / "conf"
groups = find_namespace_packages(where=str(CONF), exclude=["*__pycache__*"])
conf_packages = ["himpc_conf", *(f"himpc_conf.{name}" for name in groups)]

setup(
    packages=[*find_packages(include=["himpc_cli", "himpc_cli.*"]), *conf_packages],
    package_dir={"himpc_conf": "conf"},
    package_data={name: ["*.yaml", "*.yml", "*.csv"] for name in conf_packages},
)
