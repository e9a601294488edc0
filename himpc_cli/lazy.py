"""Lazy exports of a package: its public names imported on first use.

A package's ``__init__`` lists which submodule defines each name and installs the module
``__getattr__``/``__dir__`` pair ``lazy_exports`` returns, so ``import <package>`` stays
cheap (no torch or CasADi) until a name is used.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(
    package: str, sources: dict[str, tuple[str, ...]], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """(``__getattr__``, ``__dir__``) of ``package`` (its ``__name__``): a name of
    ``sources`` (submodule → names it defines) is imported from its submodule on first
    access and cached in ``namespace`` (the package's ``globals()``); a submodule name
    returns the submodule (as an eager ``import package.sub`` would); any other name
    raises AttributeError. ``__dir__`` lists the namespace and every exported name."""
    module_of = {name: module for module, names in sources.items() for name in names}

    def getattr_(name: str) -> Any:
        if name in sources:
            return importlib.import_module(f"{package}.{name}")
        module = module_of.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        namespace[name] = value
        return value

    def dir_() -> list[str]:
        return sorted({*namespace, *module_of})

    return getattr_, dir_
