"""Property tests (hypothesis) of the thin plate spline smoother."""

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from skrbf import ThinPlateSplineRegressor
from skrbf._core._kernel import polynomial_matrix, polynomial_powers

SETTINGS = settings(max_examples=25, deadline=None)

seeds = st.integers(0, 2**31 - 1)
rhos = st.one_of(st.just(0.0), st.floats(1e-6, 1e3))
dims = st.integers(1, 3)
degrees = st.sampled_from([1, 2])


def _points(seed, d, n=None):
    rng = np.random.default_rng(seed)
    n = n or 12 + 4 * d + int(rng.integers(0, 20))
    return rng, rng.uniform(-1, 1, size=(n, d))


def _rotation(rng, d):
    q, r = np.linalg.qr(rng.normal(size=(d, d)))
    return q * np.sign(np.diag(r))


@SETTINGS
@given(seed=seeds, d=dims, degree=degrees, rho=rhos)
def test_polynomials_of_the_degree_are_reproduced_for_every_rho(seed, d, degree, rho):
    rng, X = _points(seed, d)
    powers = polynomial_powers(d, degree)
    coef = rng.normal(size=powers.shape[0])
    y = polynomial_matrix(X, powers) @ coef
    reg = ThinPlateSplineRegressor(rho=rho, degree=degree).fit(X, y)
    Xq = rng.uniform(-1.5, 1.5, size=(40, d))
    expected = polynomial_matrix(Xq, powers) @ coef
    np.testing.assert_allclose(reg.predict(Xq), expected, atol=1e-8 * (1 + np.abs(coef).sum()))
    # zero up to the rounding of y, amplified by the condition of the system
    # (at rho = 0 on clustered points rcond reaches ~1e-9: seed 83772724, d = 1)
    rounding = 10 * np.finfo(float).eps / reg.condition_rcond_ * np.abs(y).max()
    np.testing.assert_allclose(reg.rbf_coef_, 0.0, atol=1e-8 * (1 + np.abs(coef).sum()) + rounding)


@SETTINGS
@given(seed=seeds, d=dims, degree=degrees)
def test_rho_zero_interpolates(seed, d, degree):
    rng, X = _points(seed, d)
    # Well-separated points: random draws can put two sites so close that
    # the system is ill-conditioned (rcond ~ 1e-11 in 1-D), and then the
    # rounding error, not the method, decides the residual.
    gaps = np.sqrt(((X[:, None, :] - X[None, :, :]) ** 2).sum(-1))
    assume(gaps[np.triu_indices(X.shape[0], 1)].min() > 0.02)
    y = rng.normal(size=X.shape[0])
    reg = ThinPlateSplineRegressor(rho=0.0, degree=degree).fit(X, y)
    np.testing.assert_allclose(reg.predict(X), y, atol=1e-7)
    # The residual is within what the condition estimate allows.
    resid = np.abs(reg.predict(X) - y).max()
    assert resid <= 1e4 * np.finfo(float).eps / reg.condition_rcond_ * np.abs(y).max()


@SETTINGS
@given(seed=seeds, d=st.integers(2, 3), degree=degrees, rho=rhos)
def test_translation_and_rotation_invariance(seed, d, degree, rho):
    rng, X = _points(seed, d)
    y = np.cos(3 * X).sum(axis=1)
    Xq = rng.uniform(-1, 1, size=(30, d))
    Q = _rotation(rng, d)
    t = rng.normal(scale=100.0, size=d)
    a = ThinPlateSplineRegressor(rho=rho, degree=degree).fit(X, y).predict(Xq)
    b = ThinPlateSplineRegressor(rho=rho, degree=degree).fit(X @ Q.T + t, y).predict(Xq @ Q.T + t)
    np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-6 * np.abs(a).max())


@SETTINGS
@given(seed=seeds, d=dims, degree=degrees, rho=rhos, log_c=st.floats(-4, 4))
def test_scaling_equivariance(seed, d, degree, rho, log_c):
    rng, X = _points(seed, d)
    c = 10.0**log_c
    y = np.cos(3 * X).sum(axis=1)
    Xq = rng.uniform(-1, 1, size=(30, d))
    a = ThinPlateSplineRegressor(rho=rho, degree=degree).fit(X, y).predict(Xq)
    b = ThinPlateSplineRegressor(rho=rho * c**2, degree=degree).fit(c * X, y).predict(c * Xq)
    np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-6 * np.abs(a).max())


@SETTINGS
@given(seed=seeds, d=dims, degree=degrees)
def test_large_rho_tends_to_least_squares_polynomial(seed, d, degree):
    rng, X = _points(seed, d)
    y = np.cos(3 * X).sum(axis=1) + rng.normal(size=X.shape[0])
    powers = polynomial_powers(d, degree)
    P = polynomial_matrix(X, powers)
    coef, *_ = np.linalg.lstsq(P, y, rcond=None)
    Xq = rng.uniform(-1, 1, size=(30, d))
    expected = polynomial_matrix(Xq, powers) @ coef
    reg = ThinPlateSplineRegressor(rho=1e10, degree=degree).fit(X, y)
    np.testing.assert_allclose(reg.predict(Xq), expected, atol=1e-5 * (1 + np.abs(y).max()))
