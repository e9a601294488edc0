"""The few math primitives the robot model needs, for numpy and for CasADi.

The kinematics and the transmission are written once against this interface, so the
same source evaluates numbers (numpy, float64) and builds symbolic CasADi SX graphs that
the MPC differentiates. Matrices are 2-D objects supporting ``@``, ``+``, ``*`` and
indexing in both backends.
"""

from __future__ import annotations

from typing import Any, Protocol

import casadi as ca
import numpy as np


class MathOps(Protocol):
    """Elementwise functions and matrix constructors of one numeric backend."""

    def sin(self, x: Any) -> Any: ...
    def cos(self, x: Any) -> Any: ...
    def arcsin(self, x: Any) -> Any: ...
    def sqrt(self, x: Any) -> Any: ...
    def matrix(self, rows: list[list[Any]]) -> Any: ...
    def column(self, items: list[Any]) -> Any: ...
    def hstack(self, blocks: list[Any]) -> Any: ...
    def vstack(self, blocks: list[Any]) -> Any: ...
    def cross(self, a: Any, b: Any) -> Any: ...


class NumpyOps:
    """float64 numpy backend; vectors are column arrays of shape (n, 1)."""

    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    arcsin = staticmethod(np.arcsin)
    sqrt = staticmethod(np.sqrt)

    @staticmethod
    def matrix(rows: list[list[Any]]) -> np.ndarray:
        return np.array(rows, dtype=float)

    @staticmethod
    def column(items: list[Any]) -> np.ndarray:
        return np.array(items, dtype=float).reshape(-1, 1)

    @staticmethod
    def hstack(blocks: list[Any]) -> np.ndarray:
        return np.hstack(blocks)

    @staticmethod
    def vstack(blocks: list[Any]) -> np.ndarray:
        return np.vstack(blocks)

    @staticmethod
    def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.cross(a.ravel(), b.ravel()).reshape(3, 1)


class CasadiOps:
    """CasADi backend: works for SX, MX and DM operands."""

    sin = staticmethod(ca.sin)
    cos = staticmethod(ca.cos)
    arcsin = staticmethod(ca.asin)
    sqrt = staticmethod(ca.sqrt)

    @staticmethod
    def matrix(rows: list[list[Any]]) -> Any:
        return ca.vertcat(*[ca.horzcat(*row) for row in rows])

    @staticmethod
    def column(items: list[Any]) -> Any:
        return ca.vertcat(*items)

    @staticmethod
    def hstack(blocks: list[Any]) -> Any:
        return ca.horzcat(*blocks)

    @staticmethod
    def vstack(blocks: list[Any]) -> Any:
        return ca.vertcat(*blocks)

    @staticmethod
    def cross(a: Any, b: Any) -> Any:
        return ca.cross(a, b)


NUMPY = NumpyOps()
CASADI = CasadiOps()
