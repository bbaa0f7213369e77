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
