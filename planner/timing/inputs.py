"""Validation of what the timing functions are handed: vectors, limits, the period, the path.

Each function returns the validated float array (or value) or raises ValueError naming the
argument, the entry and what is allowed."""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike


def vector(x: ArrayLike, name: str, n: int | None = None) -> np.ndarray:
    """x as a 1-D float array of length n (if given), all entries finite."""
    a = np.atleast_1d(np.asarray(x, dtype=float))
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    if n is not None and a.size != n:
        raise ValueError(f"{name} must have {n} entries, got {a.size}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}[{i}] = {float(a[i])!r} is not finite")
    return a


def limit_vector(x: ArrayLike, name: str, n: int, allow_inf: bool) -> np.ndarray:
    """Per-joint limit vector (n,): strictly positive, finite unless allow_inf (NaN never)."""
    a = np.atleast_1d(np.asarray(x, dtype=float))
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    for i, v in enumerate(a):
        if math.isnan(v) or v <= 0.0 or (math.isinf(v) and not allow_inf):
            kind = "positive" if allow_inf else "positive and finite"
            raise ValueError(f"{name}[{i}] = {float(v)!r} must be {kind}")
    return a


def period(dt: float) -> float:
    """The sampling period dt [s]: positive and finite."""
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt = {dt!r} must be positive and finite")
    return dt


def feed(path_speed_max: float) -> float:
    """The tool feed [m/s], the bound on ds/dt: positive (inf allowed)."""
    f = float(path_speed_max)
    if math.isnan(f) or f <= 0.0:
        raise ValueError(f"path_speed_max = {path_speed_max!r} must be positive")
    return f


def tries(max_tries: int) -> int:
    """The bound on the solves of a path timing: >= 1."""
    if max_tries < 1:
        raise ValueError(f"max_tries = {max_tries!r} must be >= 1")
    return int(max_tries)


def path_inputs(s: ArrayLike, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Validate s (N,) strictly increasing and q (N, n) (or (N,) for one joint), both finite."""
    s = vector(s, "s")
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[:, None]
    if q.ndim != 2 or q.shape[0] != s.size:
        raise ValueError(f"q must have shape ({s.size}, n), got {q.shape}")
    if s.size < 2:
        raise ValueError("need at least 2 path points")
    bad = np.argwhere(~np.isfinite(q))
    if bad.size:
        k, j = bad[0]
        raise ValueError(f"q[{k}, {j}] = {float(q[k, j])!r} is not finite")
    steps = np.diff(s)
    if np.any(steps <= 0.0):
        k = int(np.flatnonzero(steps <= 0.0)[0])
        raise ValueError(f"s must be strictly increasing: s[{k}] = {float(s[k])!r} >= s[{k + 1}] = {float(s[k + 1])!r}")
    return s, q


def path_problem(s: ArrayLike, q: ArrayLike, v_max: ArrayLike, a_max: ArrayLike, path_speed_max: float, dt: float,
                 max_tries: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float]:
    """The validated (s, q, v_max, a_max, feed, dt) of a path timing (:func:`path_inputs`, the
    limits positive with inf allowed, :func:`feed`, :func:`period`, :func:`tries`)."""
    s, q = path_inputs(s, q)
    n = q.shape[1]
    v = limit_vector(v_max, "v_max", n, allow_inf=True)
    a = limit_vector(a_max, "a_max", n, allow_inf=True)
    tries(max_tries)
    return s, q, v, a, feed(path_speed_max), period(dt)


def pad_rows(rows: tuple[int, int]) -> tuple[int, int]:
    """(before, after) row counts >= 0."""
    pad = tuple(int(r) for r in rows)
    if len(pad) != 2 or min(pad) < 0:
        raise ValueError(f"pad_rows = {rows!r} must be two rows counts >= 0")
    return pad[0], pad[1]
