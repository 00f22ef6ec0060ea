"""One-pass spline evaluation (planner.cubic) and the other faster pieces of the timing stage
(issue 6 item 8), each against an independent route: scipy's separate ``CubicSpline(s, nu)``
calls, a cubic polynomial's closed-form derivatives, numpy's plain reductions, ruckig's own
``at_time`` and the copying concatenation."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from planner import cubic
from planner.cubic import cubic_derivatives, cubic_path_kinematics, cubic_table
from planner.timing import column_abs_max, concatenate, point_to_point, time_parameterise_path


def _spline(bc_type: str, n_knots: int = 40, n: int = 4, seed: int = 0) -> CubicSpline:
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.uniform(0.2, 1.8, n_knots)) * 1e-3  # uneven knots [m]
    return CubicSpline(x, rng.normal(size=(n_knots, n)), bc_type=bc_type)


def _samples(x: np.ndarray, seed: int = 1) -> np.ndarray:
    """Sorted random points, every breakpoint exactly, and points beyond both ends; more than one
    block and not a whole number of blocks."""
    rng = np.random.default_rng(seed)
    span = x[-1] - x[0]
    inner = rng.uniform(x[0], x[-1], 3 * cubic.BLOCK + 77)
    return np.sort(np.concatenate([inner, x, [x[0] - 0.1 * span, x[-1] + 0.1 * span]]))


@pytest.mark.parametrize("bc_type", ["not-a-knot", "natural", "clamped"])
def test_one_pass_derivatives_equal_scipys_separate_calls(bc_type):
    sp = _spline(bc_type)
    s = _samples(sp.x)
    got = cubic_derivatives(cubic_table(sp), s, (0, 1, 2, 3))
    for nu, g in enumerate(got):
        ref = sp(s, nu)
        np.testing.assert_allclose(g, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))
        np.testing.assert_array_equal(g, ref)  # bit-identical: the same operations in scipy's order
    unsorted = np.random.default_rng(2).permutation(s)  # order does not matter
    np.testing.assert_array_equal(cubic_derivatives(cubic_table(sp), unsorted, (1,))[0], sp(unsorted, 1))


def test_path_kinematics_equal_the_chain_rule_from_scipy():
    sp = _spline("not-a-knot", seed=3)
    s = _samples(sp.x, seed=4)
    rng = np.random.default_rng(5)
    sd, sdd = rng.uniform(0.0, 0.05, s.size), rng.normal(0.0, 0.5, s.size)
    q, qd, qdd = cubic_path_kinematics(cubic_table(sp), s, sd, sdd)
    dq = sp(s, 1)
    np.testing.assert_array_equal(q, sp(s))
    np.testing.assert_array_equal(qd, dq * sd[:, None])
    np.testing.assert_array_equal(qdd, sp(s, 2) * (sd**2)[:, None] + dq * sdd[:, None])
    out = tuple(np.full((s.size + 9, 4), np.nan)[4:4 + s.size] for _ in range(3))  # views into larger arrays
    res = cubic_path_kinematics(cubic_table(sp), s, sd, sdd, out=out)
    assert all(r is o for r, o in zip(res, out))
    np.testing.assert_array_equal(out[2], qdd)
    assert np.all(np.isnan(out[0].base[:4])) and np.all(np.isnan(out[0].base[-5:]))  # rows outside untouched


def test_path_kinematics_of_a_cubic_polynomial_timed_by_a_closed_form_law():
    """q(s) = 1 + 2 s - 3 s^2 + 4 s^3 (a not-a-knot spline through a cubic is that cubic) and
    s(t) = t^2 / 2 + t^3: q, dq/dt = q'(s) s', d2q/dt2 = q''(s) s'^2 + q'(s) s'' in closed form."""
    knots = np.linspace(0.0, 1.0, 11)
    poly = np.array([1.0, 2.0, -3.0, 4.0])
    p = lambda s: poly[0] + poly[1] * s + poly[2] * s**2 + poly[3] * s**3  # noqa: E731
    sp = CubicSpline(knots, p(knots)[:, None])
    t = np.linspace(0.0, 0.78, 2 * cubic.BLOCK + 5)
    s, sd, sdd = t**2 / 2 + t**3, t + 3 * t**2, 1 + 6 * t
    q, qd, qdd = cubic_path_kinematics(cubic_table(sp), s, sd, sdd)
    d1, d2 = 2.0 - 6.0 * s + 12.0 * s**2, -6.0 + 24.0 * s
    np.testing.assert_allclose(q[:, 0], p(s), rtol=0, atol=1e-12)
    np.testing.assert_allclose(qd[:, 0], d1 * sd, rtol=0, atol=1e-11)
    np.testing.assert_allclose(qdd[:, 0], d2 * sd**2 + d1 * sdd, rtol=0, atol=1e-10)


def test_column_abs_max_equals_numpys_reduction():
    rng = np.random.default_rng(6)
    for K, n in ((1, 3), (409, 10), (410, 10), (50_001, 10), (5000, 1)):
        x = rng.normal(size=(K, n))
        np.testing.assert_array_equal(column_abs_max(x), np.max(np.abs(x), axis=0))
    z = np.zeros((900, 2))
    z[:, 1] = -0.0
    assert not np.any(np.signbit(column_abs_max(z)))


def test_path_sampled_into_padding_equals_the_copying_concatenation():
    """time_parameterise_path pad_rows + concatenate into_padding: the same trajectory as the
    plain concatenation, the path not copied; without padding it falls back to copying."""
    s = np.linspace(0.0, 0.05, 41)
    q = np.column_stack([0.1 + s, 0.5 - 2.0 * s**2, 0.2 + np.sin(20.0 * s) * 0.01])
    v, a, j = np.full(3, 0.3), np.full(3, 0.8), np.full(3, 4.0)
    home = np.array([0.0, 0.4, 0.1])
    approach = point_to_point(home, q[0], v, a, j)
    retreat = point_to_point(q[-1], home, v, a, j)
    pad = (len(approach.t) - 1, len(retreat.t) - 1)
    padded = time_parameterise_path(s, q, v, a, 0.02, j_max=j, pad_rows=pad)
    plain = time_parameterise_path(s, q, v, a, 0.02, j_max=j)
    assert padded.success and plain.success
    np.testing.assert_array_equal(padded.qdd, plain.qdd)
    ref = concatenate([approach, plain, retreat])
    got = concatenate([approach, padded, retreat], into_padding=True)
    assert got.q is padded.q.base and got.qdd is padded.qdd.base  # the path sampled in place
    for k in ("t", "q", "qd", "qdd", "segment", "s", "sd", "sdd"):
        np.testing.assert_array_equal(getattr(got, k), getattr(ref, k))
    fallback = concatenate([approach, plain, retreat], into_padding=True)  # nothing to fill: copies
    assert not np.shares_memory(fallback.q, plain.q)
    np.testing.assert_array_equal(fallback.q, ref.q)


def test_sampled_moves_equal_ruckigs_at_time_for_dofs_of_different_profiles():
    """sample_ruckig (all DOFs at once): a DOF with a short move (resting profile phases of zero
    length), one that only cruises, and a long one, against ruckig's own at_time at every sample."""
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    from planner.timing import sample_ruckig
    inp = InputParameter(4)
    inp.current_position, inp.target_position = [0.0, 1.0, -0.5, 0.3], [0.7, 1.0 + 1e-4, 0.4, 0.3]
    inp.current_velocity, inp.target_velocity = [0.0, 0.0, 0.1, 0.0], [0.0, 0.0, 0.0, 0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.3, 0.2, 0.4, 0.1], [0.5, 0.3, 0.6, 0.2], [2.0] * 4
    tr = Trajectory(4)
    assert Ruckig(4).calculate(inp, tr) in (Result.Working, Result.Finished)
    t, q, qd, qdd = sample_ruckig(tr, 0.002, 4)
    ref = np.array([np.concatenate(tr.at_time(float(tk))[:3]) for tk in t])
    np.testing.assert_allclose(q, ref[:, 0:4], rtol=0, atol=1e-12)
    np.testing.assert_allclose(qd, ref[:, 4:8], rtol=0, atol=1e-12)
    np.testing.assert_allclose(qdd, ref[:, 8:12], rtol=0, atol=1e-10)
