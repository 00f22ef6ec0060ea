"""One-pass evaluation of a cubic spline and its derivatives (issue 6 item 8: speed).

scipy's ``PPoly.__call__(s, nu)`` evaluates one derivative order per call: the interval search
and the power sum over every sample again for q, q' and q''. Here the interval of every sample is
found once and the orders wanted are summed together from per-interval coefficient tables, in
blocks of samples that stay in the processor cache (no (K, n) temporaries); the path kinematics
q(s), q'(s) sd and q''(s) sd^2 + q'(s) sdd (the chain rule of a path q(s) timed by s(t)) are
formed in the same blocks.

The results are bit-identical to scipy's ``spline(s, nu)`` (scipy 1.15, ``_ppoly.evaluate``;
tests/test_cubic.py checks it against the installed scipy), because the same floating-point
operations are made in the same order. For the local coordinate h = s - x[i] and the
coefficients c[0..3] (highest power first, ``CubicSpline.c``)
scipy sums the power series from the constant term up, each term
(c[3 - k] * h^(k - nu)) * k!/(k - nu)! with h^m formed by repeated multiplication, from 0.0:

- nu = 0: (((0 + c3) + c2 h) + c1 (h h)) + c0 ((h h) h)
- nu = 1: ((0 + c2) + (c1 h) 2) + (c0 (h h)) 3
- nu = 2: (0 + c1 2) + (c0 h) 6
- nu = 3: 0 + c0 6

The tables hold the first terms with the zero added (0 + c3, 0 + c2, 0 + 2 c1, 0 + 6 c0), and
(c1 h) 2 is taken as (2 c1) h: multiplying by 2 is exact, so both round the same product (for
results that are not subnormal, i.e. beyond 1e-308). A term that differs only in the sign of a
zero cannot change a sum that starts from 0 + c (never -0.0), hence the normalised tables
serve the later terms too. The interval is scipy's: x[i] <= s < x[i+1], the last breakpoint (and
beyond) in the last interval, before the first breakpoint in the first (extrapolation); NaN in s
gives NaN.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from scipy.interpolate import CubicSpline

BLOCK = 1024  # samples per block: the (BLOCK, n) float64 scratch arrays stay in the processor cache

# rows of CubicTable.coef
_C3, _C2, _C1, _C0, _C1X2, _C0X6 = range(6)


@dataclass(frozen=True, eq=False)
class CubicTable:
    """Per-interval coefficient tables of a cubic spline with n components.

    x : (M + 1,) strictly increasing breakpoints [the spline's abscissa unit].
    coef : (6, M, n): 0 + c3, 0 + c2, 0 + c1, c0, 0 + 2 c1, 0 + 6 c0 of each interval, c as in
        scipy's ``CubicSpline.c`` (c0 the coefficient of h^3); one contiguous (M, n) table each, so
        that a block's coefficients are gathered as contiguous (BLOCK, n) arrays.
    """

    x: np.ndarray
    coef: np.ndarray

    @property
    def n(self) -> int:
        return self.coef.shape[2]


def cubic_table(spline: CubicSpline) -> CubicTable:
    """The coefficient tables of a scipy CubicSpline (any PPoly of degree 3) along its axis 0."""
    c = np.asarray(spline.c, dtype=float)
    if c.shape[0] != 4:
        raise ValueError(f"a cubic has 4 coefficients per interval, got {c.shape[0]}")
    c = c.reshape(4, c.shape[1], -1)
    coef = np.stack([c[3] + 0.0, c[2] + 0.0, c[1] + 0.0, c[0], c[1] * 2.0 + 0.0, c[0] * 6.0 + 0.0])
    return CubicTable(x=np.asarray(spline.x, dtype=float), coef=coef)


class _Blocks:
    """The blocks of samples s (K,): interval, local coordinate h = s - x[i] and its powers as
    (m, n) arrays (scratch reused from block to block), and the coefficients gathered on demand."""

    def __init__(self, table: CubicTable, s: np.ndarray):
        self.table, self.s = table, s
        self.idx = np.clip(np.searchsorted(table.x, s, side="right") - 1, 0, table.x.size - 2)
        n = table.n
        self._h, self._h2, self._h3, self._t = (np.empty((BLOCK, n)) for _ in range(4))

    def __iter__(self):
        K, x = self.s.size, self.table.x
        for a in range(0, K, BLOCK):
            b = min(K, a + BLOCK)
            m = b - a
            self.i = self.idx[a:b]
            self.h, self.h2, self.h3, self.t = self._h[:m], self._h2[:m], self._h3[:m], self._t[:m]
            np.subtract(self.s[a:b, None], x[self.i, None], out=self.h)
            np.multiply(self.h, self.h, out=self.h2)  # scipy's z: h, h h, (h h) h
            np.multiply(self.h2, self.h, out=self.h3)
            yield a, b

    def coef(self, k: int) -> np.ndarray:
        """(m, n) contiguous copy of coefficient table k on the current block."""
        return self.table.coef[k].take(self.i, axis=0)

    def value(self, c3: np.ndarray, c2: np.ndarray, c1: np.ndarray, c0: np.ndarray, out: np.ndarray) -> None:
        """q = (((0 + c3) + c2 h) + c1 h^2) + c0 h^3 into out."""
        np.multiply(c2, self.h, out=out)
        out += c3
        np.multiply(c1, self.h2, out=self.t)
        out += self.t
        np.multiply(c0, self.h3, out=self.t)
        out += self.t

    def slope(self, c2: np.ndarray, c1x2: np.ndarray, c0: np.ndarray, out: np.ndarray) -> None:
        """q' = ((0 + c2) + (2 c1) h) + (c0 h^2) 3 into out."""
        np.multiply(c1x2, self.h, out=out)
        out += c2
        np.multiply(c0, self.h2, out=self.t)
        self.t *= 3.0
        out += self.t

    def curvature(self, c1x2: np.ndarray, c0: np.ndarray, out: np.ndarray) -> None:
        """q'' = (0 + 2 c1) + (c0 h) 6 into out."""
        np.multiply(c0, self.h, out=out)
        out *= 6.0
        out += c1x2


def cubic_derivatives(table: CubicTable, s: np.ndarray, orders: tuple[int, ...] = (0, 1, 2)) -> tuple[np.ndarray, ...]:
    """The derivatives of the given orders (each 0..3) at s (K,): one (K, n) array per order,
    bit-identical to ``spline(s, nu)`` (module docstring)."""
    s = np.asarray(s, dtype=float)
    if s.ndim != 1:
        raise ValueError(f"s must be 1-D, got shape {s.shape}")
    if any(o not in (0, 1, 2, 3) for o in orders):
        raise ValueError(f"orders {orders!r}: a cubic has derivatives of order 0 to 3")
    out = tuple(np.empty((s.size, table.n)) for _ in orders)
    uses = {0: (_C3, _C2, _C1, _C0), 1: (_C2, _C1X2, _C0), 2: (_C1X2, _C0), 3: (_C0X6,)}
    needed = sorted({k for o in orders for k in uses[o]})
    blocks = _Blocks(table, s)
    for a, b in blocks:
        c = {k: blocks.coef(k) for k in needed}  # each table gathered once per block
        for o, res in zip(orders, out):
            if o == 0:
                blocks.value(c[_C3], c[_C2], c[_C1], c[_C0], res[a:b])
            elif o == 1:
                blocks.slope(c[_C2], c[_C1X2], c[_C0], res[a:b])
            elif o == 2:
                blocks.curvature(c[_C1X2], c[_C0], res[a:b])
            else:
                res[a:b] = c[_C0X6]
    return out


def cubic_path_kinematics(table: CubicTable, s: np.ndarray, sd: np.ndarray, sdd: np.ndarray,
                          out: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, qdd), each (K, n), of the path q(s) timed by s(t): q(s), q'(s) sd and
    q''(s) sd^2 + q'(s) sdd (chain rule) for s, sd, sdd (K,) [path unit, /s, /s^2].

    Bit-identical to ``q = spline(s)``, ``dq = spline(s, 1)``, ``qd = dq * sd[:, None]``,
    ``qdd = spline(s, 2) * (sd**2)[:, None] + dq * sdd[:, None]``; q' and q'' exist only per block.
    ``out``: three float64 (K, n) arrays to write into (e.g. views into larger arrays), else new ones."""
    s, sd, sdd = (np.asarray(v, dtype=float) for v in (s, sd, sdd))
    if s.ndim != 1 or sd.shape != s.shape or sdd.shape != s.shape:
        raise ValueError(f"s, sd, sdd must be 1-D of one length, got {s.shape}, {sd.shape}, {sdd.shape}")
    K, n = s.size, table.n
    if out is None:
        q, qd, qdd = np.empty((K, n)), np.empty((K, n)), np.empty((K, n))
    else:
        q, qd, qdd = out
        if any(x.shape != (K, n) or x.dtype != np.float64 for x in out):
            raise ValueError(f"out must be three float64 arrays of shape {(K, n)}")
    d1, d2 = np.empty((BLOCK, n)), np.empty((BLOCK, n))
    sd2 = sd**2
    blocks = _Blocks(table, s)
    for a, b in blocks:
        p1, p2 = d1[:b - a], d2[:b - a]
        c3, c2, c1, c0, c1x2 = (blocks.coef(k) for k in (_C3, _C2, _C1, _C0, _C1X2))
        blocks.value(c3, c2, c1, c0, q[a:b])
        blocks.slope(c2, c1x2, c0, p1)
        blocks.curvature(c1x2, c0, p2)
        np.multiply(p1, sd[a:b, None], out=qd[a:b])
        p2 *= sd2[a:b, None]
        p1 *= sdd[a:b, None]
        np.add(p2, p1, out=qdd[a:b])
    return q, qd, qdd
