"""dynamics.fastcall.BufferedFunction and dynamics.batch.Batched against CasADi's own call."""
import casadi as ca
import numpy as np
import pytest

from dynamics.batch import Batched
from dynamics.fastcall import BufferedFunction


def _function() -> ca.Function:
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 2)
    M = ca.SX.zeros(3, 4)  # sparse: structural zeros in column 3 and at (2, 0)
    M[0, 0], M[1, 0] = x[0] * p[0], ca.sin(x[1])
    M[0, 1], M[2, 1], M[1, 2] = x[2] ** 2, p[1] * x[0], x[0] * x[1] * x[2]
    dense = ca.vertcat(ca.exp(x[0]) + p[0], x[1] - p[1])
    return ca.Function("f", [x, p], [M, dense, ca.jacobian(M[:, 0:2], x)])


def test_buffered_outputs_equal_casadi_call_including_sparse_ones() -> None:
    f = _function()
    bf = BufferedFunction(f)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x, p = rng.standard_normal(3), rng.standard_normal(2)
        want = [np.asarray(o) for o in f(x, p)]
        got = bf(x, p)
        for w, g in zip(want, got):
            assert g.shape == w.shape
            np.testing.assert_array_equal(g, w)
    assert not bf.dense_outputs


def test_results_are_not_overwritten_by_the_next_call() -> None:
    bf = BufferedFunction(_function())
    a = bf(np.ones(3), np.ones(2))[1]
    first = a.copy()
    bf(np.zeros(3), np.zeros(2))
    np.testing.assert_array_equal(a, first)


def test_sparse_input_is_refused() -> None:
    x = ca.SX.sym("x", ca.Sparsity.diag(3))
    with pytest.raises(ValueError, match="sparse"):
        BufferedFunction(ca.Function("g", [x], [ca.sum1(ca.sum2(x))]))


@pytest.mark.parametrize("n", [1, 7, 64, 300])
def test_batched_matches_a_loop_of_calls(n: int) -> None:
    f = _function()
    rng = np.random.default_rng(n)
    X, P = rng.standard_normal((n, 3)), rng.standard_normal((n, 2))
    out = Batched(f, chunk=128)(X, P)
    for k in range(n):
        want = [np.asarray(o) for o in f(X[k], P[k])]
        np.testing.assert_allclose(out[0][k], want[0], rtol=0, atol=0)
        np.testing.assert_allclose(out[1][k], want[1][:, 0], rtol=0, atol=0)
        np.testing.assert_allclose(out[2][k], want[2], rtol=0, atol=0)


def test_batched_dense_outputs_take_the_raw_path_and_match() -> None:
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 2)
    f = ca.Function("d", [x, p], [ca.vertcat(ca.horzcat(x[0] * p[0], x[1] + 1.0), ca.horzcat(x[2], p[1] - x[0])),
                                  ca.cos(x)])
    rng = np.random.default_rng(11)
    X, P = rng.standard_normal((150, 3)), rng.standard_normal((150, 2))
    b = Batched(f, chunk=64)
    out = b(X, P)
    for k in range(150):
        want = [np.asarray(o) for o in f(X[k], P[k])]
        np.testing.assert_array_equal(out[0][k], want[0])
        np.testing.assert_array_equal(out[1][k], want[1][:, 0])
