"""Calling a ``casadi.Function`` on preallocated numpy buffers.

A plain call ``f(x, p)`` converts every argument to a ``DM`` and every result back: about
70-80 us per call here, whatever the function computes (the KKT Jacobian of the IWR's NLP takes
11 us to evaluate, its epigraph Hessian 0.4 us). The planner's continuation makes thousands of
such calls, so they go through CasADi's ``Function.buffer()`` instead: the inputs are copied into
numpy arrays the function reads directly and the outputs are written into numpy arrays.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike


class BufferedFunction:
    """``f`` evaluated on numpy buffers; returns dense arrays of the outputs' shapes.

    Every input must be dense. Each result is a new array (the buffers are reused by the next
    call). Not thread-safe: one instance per thread (its buffers are shared between calls).
    """

    def __init__(self, f: ca.Function):
        self.function = f
        for i in range(f.n_in()):
            if not f.sparsity_in(i).is_dense():
                raise ValueError(f"{f.name()}: input {f.name_in(i)} is sparse; BufferedFunction needs dense inputs")
        self._buf, self._eval = f.buffer()
        self._in = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._out = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, memoryview(a.data))
        for i, a in enumerate(self._out):
            self._buf.set_res(i, memoryview(a.data))
        self._shapes = [f.sparsity_out(i).shape for i in range(f.n_out())]
        self.dense_outputs = all(f.sparsity_out(i).is_dense() for i in range(f.n_out()))
        self._scatter: list[tuple[np.ndarray, np.ndarray] | None] = []
        for i in range(f.n_out()):
            sp = f.sparsity_out(i)
            if sp.is_dense():
                self._scatter.append(None)
            else:
                rows, cols = sp.get_triplet()
                self._scatter.append((np.asarray(rows, np.intp), np.asarray(cols, np.intp)))

    def __call__(self, *args: ArrayLike) -> list[np.ndarray]:
        """Dense outputs (r, c) for column-major flattened inputs (any array with nnz_in entries)."""
        outs = []
        for o, (r, c), sc in zip(self.raw(*args), self._shapes, self._scatter):
            if sc is None:
                outs.append(o.reshape(c, r).T.copy() if c > 1 else o.reshape(r, 1).copy())
            else:
                d = np.zeros((r, c))
                d[sc[0], sc[1]] = o
                outs.append(d)
        return outs

    def raw(self, *args: ArrayLike) -> list[np.ndarray]:
        """The outputs' nonzeros in column-major order (views of the buffers: copy to keep)."""
        for a, v in zip(self._in, args):
            # a column-major (n x m) input is the C-order ravel of its (m, n) transpose
            a[:] = np.ravel(v)
        self._eval()
        return self._out
