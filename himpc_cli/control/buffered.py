"""Zero-copy numeric evaluation of CasADi Functions on numpy arrays.

A plain ``Function.__call__`` converts every numpy input to a DM and every output back,
element by element: for the MPCs' 100×100 dense Hessians that costs more than the QP
solve itself. ``BufferedFunction`` evaluates through
CasADi's ``Function.buffer()`` on preallocated numpy arrays instead.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class BufferedFunction:
    """``f`` evaluated on persistent numpy buffers.

    Every input must be dense (it is given as a numpy array of its full shape, or a
    vector of its nnz); outputs are densified. ``__call__`` returns the output arrays
    (2-D Fortran-ordered of each output's shape; (n,) for a column vector): VIEWS of the
    buffers, overwritten by the next call, so copy what must outlive it.
    """

    def __init__(self, f: ca.Function) -> None:
        for i in range(f.n_in()):
            if not f.sparsity_in(i).is_dense():
                raise ValueError(f"{f.name()}: input {f.name_in(i)} is sparse")
        if not all(f.sparsity_out(i).is_dense() for i in range(f.n_out())):
            ins = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
            outs = f.call(ins)
            f = ca.Function(
                f.name() + "_dense", ins, [ca.densify(o) for o in outs], f.name_in(), f.name_out()
            )
        self.function = f
        self.names_in = list(f.name_in())
        self._in = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._out = [np.zeros(f.size_out(i), order="F") for i in range(f.n_out())]
        self._buffer, self._trigger = f.buffer()
        for i, arr in enumerate(self._in):
            self._buffer.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self._out):
            self._buffer.set_res(i, memoryview(arr.reshape(-1, order="F")))
        self._views = [a[:, 0] if a.shape[1] == 1 else a for a in self._out]

    def __call__(self, *args: np.ndarray, **kwargs: np.ndarray) -> list[np.ndarray]:
        """Evaluate with positional and/or named inputs (missing ones are zero)."""
        for i, arr in enumerate(self._in):
            if i < len(args):
                value = args[i]
            elif self.names_in[i] in kwargs:
                value = kwargs[self.names_in[i]]
            else:
                arr[:] = 0.0
                continue
            arr[:] = np.ravel(value, order="F")
        self._trigger()
        if self._buffer.ret() != 0:
            raise RuntimeError(
                f"{self.function.name()}: evaluation failed (return flag {self._buffer.ret()})"
            )
        return self._views

    def stats(self) -> dict:
        """The solver statistics of the last call (for ``conic``/``nlpsol`` Functions)."""
        return self._buffer.stats()
