"""Batched numerical evaluation of CasADi functions over numpy arrays.

The stiffness model and the hybrid inverse kinematics are written once, as CasADi expressions
(so the NLP gets exact derivatives), and evaluated numerically for many configurations at a
time through ``Function.map`` in fixed-size chunks (maps are cached per chunk size).
"""
from __future__ import annotations

from collections.abc import Iterator

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from dynamics.fastcall import BufferedFunction


def map_size(n: int, chunk: int) -> int:
    """Size of the map that evaluates n points: small batches (DE populations, single points)
    get a map of their exact size; larger ones run in chunks whose size is a power of two (few
    cached maps, at most 2x padding), at most ``chunk``."""
    return n if n <= 64 else min(chunk, 1 << max(n - 1, 0).bit_length())


def padded_chunks(arrs: list[np.ndarray], n: int, size: int) -> Iterator[tuple[int, int, list[np.ndarray]]]:
    """(start, m, blocks) for each chunk of ``size`` rows of the (n, n_i) inputs: rows start ..
    start + m - 1, the last chunk padded with its last row to ``size`` rows. The C-order ravel of
    a (size, n_i) block is the (n_i x size) input of a serial map."""
    for start in range(0, n, size):
        m = min(size, n - start)
        blocks = []
        for a in arrs:
            blk = a[start:start + m]
            if m < size:
                blk = np.concatenate([blk, np.repeat(blk[-1:], size - m, axis=0)])
            blocks.append(blk)
        yield start, m, blocks


class Batched:
    """Evaluate a CasADi function with column-vector inputs on (N, n_i) numpy arrays.

    Each input i of ``fun`` must be a dense column (n_i x 1); each output a dense matrix
    (r x c), returned as an (N, r, c) array (or (N, r) when c == 1). The maps are called on
    numpy buffers (:class:`dynamics.fastcall.BufferedFunction`), so an instance is not
    thread-safe: one per thread.
    """

    def __init__(self, fun: ca.Function, chunk: int = 256):
        self.fun = fun
        self.chunk = chunk
        self._maps: dict[int, BufferedFunction] = {}
        self.out_shapes = [(fun.size1_out(k), fun.size2_out(k)) for k in range(fun.n_out())]
        self.in_sizes = [fun.size1_in(k) for k in range(fun.n_in())]

    def _map(self, n: int) -> BufferedFunction:
        if n not in self._maps:
            self._maps[n] = BufferedFunction(self.fun.map(n, "serial"))
        return self._maps[n]

    def __call__(self, *args: ArrayLike) -> list[np.ndarray]:
        arrs = [np.atleast_2d(np.asarray(a, dtype=float)) for a in args]
        n = max(a.shape[0] for a in arrs)
        for a, m in zip(arrs, self.in_sizes):
            if a.shape[1] != m:
                raise ValueError(f"input of width {a.shape[1]} where {m} expected")
        arrs = [np.broadcast_to(a, (n, a.shape[1])) for a in arrs]
        size = map_size(n, self.chunk)
        f = self._map(size)
        outs = [np.empty((n, r, c)) for r, c in self.out_shapes]
        for start, m, cols in padded_chunks(arrs, n, size):
            if f.dense_outputs:
                res = f.raw(*cols)
                for k, (r, c) in enumerate(self.out_shapes):
                    # a mapped r x c output is r x (c*size), column-major: entry (i, e*c + j) of
                    # evaluation e sits at i + r (e c + j)
                    outs[k][start:start + m] = res[k].reshape(size, c, r)[:m].transpose(0, 2, 1)
            else:
                res = f(*cols)
                for k, (r, c) in enumerate(self.out_shapes):
                    outs[k][start:start + m] = res[k].reshape(r, size, c)[:, :m, :].transpose(1, 0, 2)
        return [o if c > 1 else o[..., 0] for o, (r, c) in zip(outs, self.out_shapes)]


class MappedNonzeros:
    """A Function evaluated at m points (rows of its column inputs) through serial maps on
    numpy buffers, returning each output's nonzeros per point, (m, nnz) in the Function's own
    column-major nonzero order (:attr:`triplets` gives their (row, column)). The callers scatter
    them straight into their dense arrays, so no dense copy of a sparse mapped output is made.
    The chunks are those of :class:`Batched` (each point is evaluated alone, so
    the chunking does not change a value). Not thread-safe (its buffers): one per thread."""

    def __init__(self, f: ca.Function, chunk: int = 256):
        self.function, self.chunk = f, chunk
        self.nnz = [f.nnz_out(i) for i in range(f.n_out())]
        self.triplets = [tuple(np.asarray(t, np.intp) for t in f.sparsity_out(i).get_triplet())
                         for i in range(f.n_out())]
        self._maps: dict[int, BufferedFunction] = {}

    def _map(self, size: int) -> BufferedFunction:
        b = self._maps.get(size)
        if b is None:
            fm = self.function.map(size, "serial")
            for i, nz in enumerate(self.nnz):
                # a serial map's output i is the horizontal concatenation of the size outputs: the
                # nonzeros of point e are the e-th block of nnz_i
                if fm.nnz_out(i) != size * nz:
                    raise AssertionError(f"{fm.name()}: output {i} is not {size} blocks of {nz} nonzeros")
            b = self._maps[size] = BufferedFunction(fm)
        return b

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        m = len(args[0])
        size = map_size(m, self.chunk)
        f = self._map(size)
        outs = [np.empty((m, nz)) for nz in self.nnz]
        for start, k, cols in padded_chunks(args, m, size):
            for o, r, nz in zip(outs, f.raw(*cols), self.nnz):
                o[start:start + k] = r.reshape(size, nz)[:k]
        return outs
