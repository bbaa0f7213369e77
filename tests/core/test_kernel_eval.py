"""The cache-blocked spline evaluation against the plain formula."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from skrbf._core import _kernel as K


@pytest.mark.parametrize("n_q", [1, 17, 1000, 5003])
def test_evaluate_tps_equals_the_formula(n_q, monkeypatch):
    rng = np.random.default_rng(n_q)
    C = rng.uniform(-1, 1, (150, 2))
    coef = rng.normal(size=(150, 2))
    powers = K.polynomial_powers(2, 2)
    poly = rng.normal(size=(powers.shape[0], 2))
    Q = np.vstack([rng.uniform(-1, 1, (n_q - 1, 2)), C[:1]])  # a query on a centre
    ref = K.tps_from_sqdist(cdist(Q, C, "sqeuclidean")) @ coef
    ref += K.polynomial_matrix(Q, powers) @ poly
    monkeypatch.setattr(K, "_EVAL_BLOCK_BYTES", 8 * 150 * 16)  # blocks of 16 rows
    got = K.evaluate_tps(Q, C, coef, poly, powers)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    monkeypatch.undo()
    np.testing.assert_allclose(
        K.evaluate_tps(Q, C, coef, poly, powers), got, rtol=1e-13, atol=1e-13 * np.abs(ref).max()
    )


def test_evaluate_tps_same_bits_for_every_thread_count():
    # 6000 queries: split into _EVAL_MIN_CHUNKS chunks by the queries alone,
    # so every thread count gives the same bits
    rng = np.random.default_rng(5)
    C = rng.uniform(-1, 1, (120, 2))
    coef = rng.normal(size=(120, 1))
    powers = K.polynomial_powers(2, 1)
    poly = rng.normal(size=(3, 1))
    Q = rng.uniform(-1, 1, (6000, 2))
    ref = K.evaluate_tps(Q, C, coef, poly, powers, n_threads=1)
    for n_threads in (2, 3, 4):
        np.testing.assert_array_equal(
            K.evaluate_tps(Q, C, coef, poly, powers, n_threads=n_threads), ref
        )
    formula = K.tps_from_sqdist(cdist(Q, C, "sqeuclidean")) @ coef
    formula += K.polynomial_matrix(Q, powers) @ poly
    np.testing.assert_allclose(ref, formula, rtol=1e-12, atol=1e-12 * np.abs(formula).max())
    # a non-contiguous query array gives the same values
    Qf = np.asfortranarray(Q)
    np.testing.assert_array_equal(K.evaluate_tps(Qf, C, coef, poly, powers, n_threads=2), ref)


def test_tps_from_sqdist_half_false_is_exactly_twice_phi():
    d2 = np.concatenate([[0.0, -1e-18, 1e-300], np.random.default_rng(6).uniform(0, 9, 500)])
    phi = K.tps_from_sqdist(d2)
    np.testing.assert_array_equal(K.tps_from_sqdist(d2, half=False), 2.0 * phi)
    out, scratch = np.empty_like(d2), d2.copy()
    got = K.tps_from_sqdist(scratch, out=out, overwrite_d2=True, half=False)
    assert got is out
    np.testing.assert_array_equal(got, 2.0 * phi)
    assert (np.abs(phi[:3]) < 1e-297).all() and np.isfinite(phi).all()  # phi(0) ~ 0
