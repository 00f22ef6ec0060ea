"""dynamics.batch: the mapped nonzeros of a sparse CasADi Function, scattered into dense arrays
by their triplets, equal the Function evaluated point by point (CasADi's own call, the
independent route), for batches that fit one map, need a padded chunk, or span several chunks."""
import casadi as ca
import numpy as np
import pytest

from dynamics.batch import Batched, MappedNonzeros, map_size, padded_chunks


def _sparse_function() -> ca.Function:
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 2)
    f = ca.vertcat(x[0] * p[0], ca.sin(x[1]) + p[1], x[2] ** 2)
    return ca.Function("f", [x, p], [ca.jacobian(f, x), f], ["x", "p"], ["J", "f"])  # J is diagonal: sparse


@pytest.mark.parametrize("m", [1, 70, 300])
def test_mapped_nonzeros_scatter_to_the_pointwise_values(m):
    fun = _sparse_function()
    rng = np.random.default_rng(3)
    X, P = rng.normal(size=(m, 3)), rng.normal(size=(m, 2))
    mapped = MappedNonzeros(fun, chunk=256)
    nz_J, nz_f = mapped(X, P)
    (rJ, cJ), _ = mapped.triplets
    assert nz_J.shape == (m, fun.nnz_out(0)) and len(rJ) == 3  # only the diagonal is stored
    for k in range(m):
        J = np.zeros((3, 3))
        J[rJ, cJ] = nz_J[k]
        want_J, want_f = (np.array(v) for v in fun(X[k], P[k]))
        np.testing.assert_array_equal(J, want_J)
        np.testing.assert_array_equal(nz_f[k], want_f[:, 0])
    # and Batched gives the same dense values
    dense_J, dense_f = Batched(fun)(X, P)
    np.testing.assert_array_equal(dense_f, nz_f)


def test_chunks_cover_every_row_once_and_pad_with_the_last():
    a = np.arange(10.0).reshape(5, 2)
    assert map_size(5, 256) == 5 and map_size(65, 256) == 128 and map_size(1000, 256) == 256
    chunks = list(padded_chunks([a], 5, 2))
    assert [(s, m) for s, m, _ in chunks] == [(0, 2), (2, 2), (4, 1)]
    np.testing.assert_array_equal(chunks[-1][2][0], [[8.0, 9.0], [8.0, 9.0]])
