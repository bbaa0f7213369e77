"""Exact derivatives of the thin plate spline against finite differences and closed forms.

Fits are made directly with the core (points in [-1, 1]^d, the coordinates
the core works in).
"""

import numpy as np
import pytest

from skrbf._core._derivatives import (
    CENTRE_TOL,
    evaluate_gradient,
    evaluate_hessian,
    polynomial_derivative_matrix,
)
from skrbf._core._fit import fit_tps
from skrbf._core._kernel import evaluate_tps, polynomial_matrix, polynomial_powers


def make_fit(n, d, degree, seed, rho=1e-3, n_targets=2):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, size=(n, d))
    y = np.column_stack(
        [np.sin(2.0 * X.sum(axis=1)), np.cos(3.0 * X[:, 0]) * X[:, -1], X[:, 0] ** 2]
    )[:, :n_targets]
    y = y + 0.05 * rng.normal(size=y.shape)
    w = rng.uniform(0.5, 2.0, size=n)
    powers = polynomial_powers(d, degree)
    fit = fit_tps(X, y, w, rho, powers)
    return X, fit.coef, fit.poly_coef, powers


def value(Xq, X, coef, poly, powers):
    return evaluate_tps(Xq, X, coef, poly, powers)


def fd_gradient(Xq, X, coef, poly, powers, h=1e-5):
    d = Xq.shape[1]
    out = np.empty((Xq.shape[0], d, coef.shape[1]))
    for k in range(d):
        e = np.zeros(d)
        e[k] = h
        out[:, k] = (
            value(Xq + e, X, coef, poly, powers) - value(Xq - e, X, coef, poly, powers)
        ) / (2 * h)
    return out


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("degree", [1, 2])
def test_gradient_matches_central_differences(d, degree):
    X, coef, poly, powers = make_fit(40, d, degree, seed=d + 10 * degree)
    rng = np.random.default_rng(1)
    Xq = rng.uniform(-1.1, 1.1, size=(30, d))
    g = evaluate_gradient(Xq, X, coef, poly, powers)
    assert g.shape == (30, d, 2)
    fd = fd_gradient(Xq, X, coef, poly, powers)
    np.testing.assert_allclose(g, fd, rtol=0, atol=1e-6 * np.abs(fd).max())


@pytest.mark.parametrize("d", [1, 2, 3])
def test_gradient_at_centres_is_finite_and_exact(d):
    # phi is C^1: central differences around a centre cancel the centre's own
    # term exactly, so they are as accurate there as anywhere.
    X, coef, poly, powers = make_fit(30, d, 1, seed=3)
    Xq = X[:10].copy()
    g = evaluate_gradient(Xq, X, coef, poly, powers)
    assert np.isfinite(g).all()
    fd = fd_gradient(Xq, X, coef, poly, powers, h=1e-6)
    np.testing.assert_allclose(g, fd, rtol=0, atol=1e-6 * np.abs(fd).max())


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("degree", [1, 2])
def test_gradient_of_reproduced_polynomial(d, degree):
    # The spline reproduces polynomials of its degree exactly (coef = 0), so
    # its gradient is the polynomial's.
    rng = np.random.default_rng(5)
    X = rng.uniform(-1.0, 1.0, size=(25, d))
    powers = polynomial_powers(d, degree)
    beta = rng.normal(size=(powers.shape[0], 2))
    y = polynomial_matrix(X, powers) @ beta
    fit = fit_tps(X, y, np.ones(25), 0.1, powers)
    Xq = rng.uniform(-1.0, 1.0, size=(20, d))
    g = evaluate_gradient(Xq, X, fit.coef, fit.poly_coef, powers)
    expected = np.stack(
        [polynomial_derivative_matrix(Xq, powers, (k,)) @ beta for k in range(d)], axis=1
    )
    np.testing.assert_allclose(g, expected, rtol=0, atol=1e-9 * np.abs(beta).max())
    if degree == 2:
        H, near = evaluate_hessian(Xq, X, fit.coef, fit.poly_coef, powers)
        assert not near.any()
        expected = np.stack(
            [
                np.stack(
                    [polynomial_derivative_matrix(Xq, powers, (k, j)) @ beta for j in range(d)],
                    axis=1,
                )
                for k in range(d)
            ],
            axis=1,
        )
        np.testing.assert_allclose(H, expected, rtol=0, atol=1e-7 * np.abs(beta).max())


def test_polynomial_derivative_matrix_closed_form():
    powers = polynomial_powers(2, 2)  # 1, x, y, x^2, xy, y^2
    X = np.array([[2.0, 3.0]])
    np.testing.assert_array_equal(
        polynomial_derivative_matrix(X, powers, (0,)), [[0, 1, 0, 4, 3, 0]]
    )
    np.testing.assert_array_equal(
        polynomial_derivative_matrix(X, powers, (0, 1)), [[0, 0, 0, 0, 1, 0]]
    )
    np.testing.assert_array_equal(
        polynomial_derivative_matrix(X, powers, (1, 1)), [[0, 0, 0, 0, 0, 2]]
    )


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("degree", [1, 2])
def test_hessian_matches_differences_of_the_gradient(d, degree):
    X, coef, poly, powers = make_fit(30, d, degree, seed=7 + d)
    rng = np.random.default_rng(2)
    Xq = rng.uniform(-1.0, 1.0, size=(25, d))
    H, near = evaluate_hessian(Xq, X, coef, poly, powers)
    assert H.shape == (25, d, d, 2) and not near.any()
    h = 1e-6
    fd = np.empty_like(H)
    for k in range(d):
        e = np.zeros(d)
        e[k] = h
        gp = evaluate_gradient(Xq + e, X, coef, poly, powers)
        gm = evaluate_gradient(Xq - e, X, coef, poly, powers)
        fd[:, k] = (gp - gm) / (2 * h)
    np.testing.assert_allclose(H, fd, rtol=0, atol=1e-5 * np.abs(fd).max())
    np.testing.assert_allclose(H, np.swapaxes(H, 1, 2))
    lap, near = evaluate_hessian(Xq, X, coef, poly, powers, laplacian_only=True)
    np.testing.assert_allclose(lap, np.trace(H, axis1=1, axis2=2), rtol=1e-12, atol=1e-10)


def test_hessian_is_nan_near_centres_only():
    X, coef, poly, powers = make_fit(30, 2, 1, seed=4)
    Xq = np.vstack([X[0], X[1] + 0.5 * CENTRE_TOL, X[2] + 10 * CENTRE_TOL, [0.123, -0.456]])
    H, near = evaluate_hessian(Xq, X, coef, poly, powers)
    np.testing.assert_array_equal(near, [True, True, False, False])
    assert np.isnan(H[:2]).all() and np.isfinite(H[2:]).all()
    lap, near_l = evaluate_hessian(Xq, X, coef, poly, powers, laplacian_only=True)
    np.testing.assert_array_equal(near_l, near)
    assert np.isnan(lap[:2]).all() and np.isfinite(lap[2:]).all()


def test_chunking_does_not_change_results():
    X, coef, poly, powers = make_fit(50, 2, 2, seed=8)
    Xq = np.random.default_rng(3).uniform(-1, 1, size=(37, 2))
    g = evaluate_gradient(Xq, X, coef, poly, powers)
    g_small = evaluate_gradient(Xq, X, coef, poly, powers, chunk_bytes=1, n_threads=3)
    # Row blocks change only the BLAS rounding.
    np.testing.assert_allclose(g, g_small, rtol=1e-12, atol=1e-13)
    H, _ = evaluate_hessian(Xq, X, coef, poly, powers)
    H_small, _ = evaluate_hessian(Xq, X, coef, poly, powers, chunk_bytes=1, n_threads=2)
    np.testing.assert_allclose(H, H_small, rtol=1e-12, atol=1e-12)
    empty = evaluate_gradient(np.empty((0, 2)), X, coef, poly, powers)
    assert empty.shape == (0, 2, 2)
