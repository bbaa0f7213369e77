"""The upper-triangle kernel of the exact fit against the one kernel definition."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from skrbf._core import _kernel as K


# 1500: several chunks, threaded (n * n >= 2 * _PARALLEL_MIN_ENTRIES, asserted)
@pytest.mark.parametrize("n", [1, 2, 7, 300, 1500])
def test_tps_kernel_upper_is_tps_from_sqdist(n):
    if n == 1500:
        assert n * n >= 2 * K._PARALLEL_MIN_ENTRIES and len(K._upper_chunks(n)) > 2
    rng = np.random.default_rng(n)
    X = rng.uniform(-1, 1, size=(n, 2))
    X[-1] = X[0]  # a repeated point: phi(0) on and off the diagonal
    d = rng.uniform(0.5, 2.0, size=n)
    iu = np.triu_indices(n)
    phi = K.tps_from_sqdist(cdist(X, X, "sqeuclidean"))
    for n_threads in (1, 2):
        upper = K.tps_kernel_upper(X, n_threads=n_threads)
        assert upper.flags.f_contiguous and upper.shape == (n, n)
        # the same operations on the same squared distances: the same bits
        np.testing.assert_array_equal(upper[iu], phi[iu])
        weighted = K.tps_kernel_upper(X, weights=d, n_threads=n_threads)
        assert weighted.flags.f_contiguous
        # entry (i, j), i <= j, is (phi_ij d_j) d_i (the rows of a C-ordered
        # lower triangle are the columns of the result)
        np.testing.assert_array_equal(weighted[iu], ((phi * d[None, :]) * d[:, None])[iu])


def test_tps_kernel_upper_weighted_within_rounding_of_the_formula():
    # d_i phi_ij d_j against the formula written out, r^2 log r = 0.5 t log t
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, size=(500, 2))
    d = rng.uniform(0.5, 2.0, size=500)
    t = np.maximum(cdist(X, X, "sqeuclidean"), 1e-300)
    ref = (t * d[:, None] * d[None, :]) * (0.5 * np.log(t))
    iu = np.triu_indices(500)
    got = K.tps_kernel_upper(X, weights=d)[iu]
    np.testing.assert_allclose(got, ref[iu], rtol=1e-14, atol=1e-300)


def test_tps_kernel_upper_uses_the_one_kernel_definition(monkeypatch):
    # a changed phi (here 2 phi) changes tps_kernel_upper with it: the kernel
    # formula is written in one place, tps_from_sqdist
    X = np.random.default_rng(4).uniform(size=(40, 2))
    d = np.linspace(0.5, 2.0, 40)
    iu = np.triu_indices(40)
    before = K.tps_kernel_upper(X)[iu], K.tps_kernel_upper(X, weights=d)[iu]
    real = K.tps_from_sqdist

    def doubled(d2, out=None, *, overwrite_d2=False, half=True):
        res = real(d2, out=out, overwrite_d2=overwrite_d2, half=half)
        res *= 2.0
        return res

    monkeypatch.setattr(K, "tps_from_sqdist", doubled)
    np.testing.assert_array_equal(K.tps_kernel_upper(X)[iu], 2.0 * before[0])
    np.testing.assert_array_equal(K.tps_kernel_upper(X, weights=d)[iu], 2.0 * before[1])
