"""Posterior std, intervals and derivatives of the fitted estimators (issue 14)."""

import pickle
import warnings

import numpy as np
import pytest

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf._core._kernel import polynomial_matrix, polynomial_powers, tps_kernel


def data(n=60, seed=0, n_targets=None, offset=(5.0, -3.0), scale=100.0):
    rng = np.random.default_rng(seed)
    U = rng.uniform(size=(n, 2))
    f = np.column_stack([np.sin(3 * U[:, 0]) + U[:, 1] ** 2, np.cos(2 * U[:, 1])])
    y = f + 0.1 * rng.normal(size=f.shape)
    X = offset + scale * U
    if n_targets is None:
        return X, y[:, 0]
    return X, y[:, :n_targets]


def dense_std(X, w, rho, degree, Xq):
    """Posterior std in the ORIGINAL coordinates from the dense kriging system."""
    n = X.shape[0]
    powers = polynomial_powers(X.shape[1], degree)
    m = powers.shape[0]
    P = polynomial_matrix(X, powers)
    S = np.zeros((n + m, n + m))
    S[:n, :n] = tps_kernel(X) + np.diag(rho / w)
    S[:n, n:], S[n:, :n] = P, P.T
    rhs = np.vstack([tps_kernel(X, Xq), polynomial_matrix(Xq, powers).T])
    return -np.einsum("iq,iq->q", np.linalg.solve(S, rhs), rhs) / rho


@pytest.mark.parametrize("degree", [1, 2])
def test_std_matches_dense_kriging_in_original_units(degree):
    X, y = data(50, seed=1)
    w = np.random.default_rng(2).uniform(0.5, 2.0, size=50)
    rho = 30.0  # original units (length^2): X spans ~100
    reg = ThinPlateSplineRegressor(rho=rho, degree=degree).fit(X, y, sample_weight=w)
    Xq = np.vstack([X[:5], 5.0 + 100 * np.random.default_rng(3).uniform(size=(20, 2))])
    pred, std = reg.predict(Xq, return_std=True)
    np.testing.assert_array_equal(pred, reg.predict(Xq))
    var = dense_std(X, w, rho, degree, Xq)
    sigma = reg.noise_std_
    np.testing.assert_allclose(std, sigma * np.sqrt(var), rtol=1e-7)


def test_noise_std_is_rss_over_residual_dof_with_duplicates_and_weights():
    X, y = data(40, seed=4)
    X = np.vstack([X, X[:6]])  # six duplicated sites
    y = np.concatenate([y, y[:6] + 0.05])
    w = np.random.default_rng(5).uniform(0.5, 2.0, size=46)
    rho = 20.0
    reg = ThinPlateSplineRegressor(rho=rho).fit(X, y, sample_weight=w)
    # Hat matrix on the samples: column i is the fit at the samples to e_i.
    H = np.column_stack(
        [
            ThinPlateSplineRegressor(rho=rho).fit(X, e, sample_weight=w).predict(X)
            for e in np.eye(46)
        ]
    )
    # tr of the hat matrix of the weighted problem: sum_i H_ii (duplicates included).
    rss = np.sum(w * (y - reg.predict(X)) ** 2)
    expected = np.sqrt(rss / (46 - np.trace(H)))
    assert isinstance(reg.noise_std_, float)
    np.testing.assert_allclose(reg.noise_std_, expected, rtol=1e-8)


def test_multi_output_shares_the_hat_matrix():
    X, Y = data(50, seed=6, n_targets=2)
    reg = ThinPlateSplineRegressor(rho=10.0).fit(X, Y)
    Xq = X[:10] + 1.0
    pred, std = reg.predict(Xq, return_std=True)
    assert pred.shape == std.shape == (10, 2)
    sig = reg.noise_std_
    assert sig.shape == (2,)
    np.testing.assert_allclose(std / sig, np.repeat((std[:, :1] / sig[0]), 2, axis=1), rtol=1e-12)
    one = ThinPlateSplineRegressor(rho=10.0).fit(X, Y[:, 1])
    np.testing.assert_allclose(one.predict(Xq, return_std=True)[1], std[:, 1], rtol=1e-8)


def test_given_noise_std_scales_the_std():
    X, y = data(40, seed=7)
    reg = ThinPlateSplineRegressor(rho=10.0).fit(X, y)
    _, std = reg.predict(X[:5], return_std=True)
    _, std2 = reg.predict(X[:5], return_std=True, noise_std=0.3)
    np.testing.assert_allclose(std2, std * 0.3 / reg.noise_std_, rtol=1e-12)
    for bad in [-1.0, np.nan, [0.1, 0.2]]:
        with pytest.raises(ValueError, match="noise_std"):
            reg.predict(X[:5], return_std=True, noise_std=bad)


def test_rho_zero_has_no_posterior_std():
    X, y = data(30, seed=8)
    reg = ThinPlateSplineRegressor(rho=0.0).fit(X, y)
    assert np.isnan(reg.noise_std_)
    with pytest.raises(ValueError, match="rho = 0"):
        reg.predict(X, return_std=True)
    with pytest.raises(ValueError, match="rho = 0"):
        reg.predict(X, return_std=True, noise_std=0.1)
    with pytest.raises(ValueError, match="rho = 0"):
        reg.predict_interval(X)


def test_zero_noise_limit_at_the_data_sites():
    rng = np.random.default_rng(9)
    X = rng.uniform(size=(50, 2))
    y = np.sin(3 * X[:, 0]) * np.cos(2 * X[:, 1])
    Xq = rng.uniform(0.1, 0.9, size=(20, 2))
    sites, between = [], []
    for rho in [1e-3, 1e-5, 1e-7]:
        reg = ThinPlateSplineRegressor(rho=rho).fit(X, y)
        sites.append(reg.predict(X, return_std=True)[1].max())
        between.append(reg.predict(Xq, return_std=True)[1].max())
    assert sites[1] < sites[0] / 5 and sites[2] < sites[1] / 5
    assert sites[2] < 1e-2 * between[2]


def test_intervals():
    X, y = data(40, seed=10)
    reg = ThinPlateSplineRegressor(rho=10.0).fit(X, y)
    Xq = X[:8] + 0.5
    pred, std = reg.predict(Xq, return_std=True)
    lo, hi = reg.predict_interval(Xq)
    np.testing.assert_allclose(lo, pred - 1.959963984540054 * std, rtol=1e-12)
    np.testing.assert_allclose(hi, pred + 1.959963984540054 * std, rtol=1e-12)
    lo_p, hi_p = reg.predict_interval(Xq, kind="prediction", coverage=0.9)
    half = 1.6448536269514722 * np.sqrt(std**2 + reg.noise_std_**2)
    np.testing.assert_allclose(hi_p - pred, half, rtol=1e-12)
    np.testing.assert_allclose(pred - lo_p, half, rtol=1e-12)
    lo_b, hi_b = reg.predict_interval(Xq, kind="bootstrap", n_bootstraps=30, random_state=0)
    assert lo_b.shape == (8,) and np.all(lo_b <= hi_b)
    again = reg.predict_interval(Xq, kind="bootstrap", n_bootstraps=30, random_state=0)
    np.testing.assert_array_equal(again[0], lo_b)
    with pytest.raises(ValueError, match="kind"):
        reg.predict_interval(Xq, kind="credible")
    with pytest.raises(ValueError, match="coverage"):
        reg.predict_interval(Xq, coverage=1.5)
    with pytest.raises(ValueError, match="n_bootstraps"):
        reg.predict_interval(Xq, kind="bootstrap", n_bootstraps=1)


def test_posterior_factor_is_cached_but_not_pickled():
    X, y = data(40, seed=11)
    reg = ThinPlateSplineRegressor(rho=10.0).fit(X, y)
    plain = len(pickle.dumps(reg))
    _, std = reg.predict(X[:5], return_std=True)
    assert "_posterior_cache" in reg.__dict__
    loaded = pickle.loads(pickle.dumps(reg))
    assert len(pickle.dumps(reg)) == plain
    assert "_posterior_cache" not in loaded.__dict__
    np.testing.assert_allclose(loaded.predict(X[:5], return_std=True)[1], std, rtol=1e-12)
    # A refit drops the cache of the previous fit.
    reg.set_params(rho=20.0).fit(X, y)
    assert "_posterior_cache" not in reg.__dict__ or reg.__dict__["_posterior_cache"] is None


@pytest.mark.parametrize("n_targets", [None, 2])
def test_gradient_in_original_units(n_targets):
    X, y = data(50, seed=12, n_targets=n_targets)
    reg = ThinPlateSplineRegressor(rho=5.0, degree=2).fit(X, y)
    Xq = np.vstack([X[:4], 5.0 + 100 * np.random.default_rng(0).uniform(size=(10, 2))])
    g = reg.predict_gradient(Xq)
    assert g.shape == ((14, 2) if n_targets is None else (14, 2, 2))
    h = 1e-3  # X spans ~100
    fd = np.stack(
        [(reg.predict(Xq + h * e) - reg.predict(Xq - h * e)) / (2 * h) for e in np.eye(2)],
        axis=1,
    )
    np.testing.assert_allclose(g, fd, rtol=0, atol=1e-6 * np.abs(fd).max())


def test_hessian_and_laplacian_in_original_units():
    X, y = data(50, seed=13)
    reg = ThinPlateSplineRegressor(rho=5.0).fit(X, y)
    Xq = 5.0 + 100 * np.random.default_rng(1).uniform(size=(10, 2))
    H = reg.predict_hessian(Xq)
    assert H.shape == (10, 2, 2)
    h = 1e-3
    fd = np.stack(
        [
            (reg.predict_gradient(Xq + h * e) - reg.predict_gradient(Xq - h * e)) / (2 * h)
            for e in np.eye(2)
        ],
        axis=1,
    )
    np.testing.assert_allclose(H, fd, rtol=0, atol=1e-5 * np.abs(fd).max())
    np.testing.assert_allclose(reg.predict_laplacian(Xq), np.trace(H, axis1=1, axis2=2))
    with pytest.warns(UserWarning, match="singular"):
        Hc = reg.predict_hessian(np.vstack([X[0], Xq[0]]))
    assert np.isnan(Hc[0]).all() and np.isfinite(Hc[1]).all()
    with pytest.warns(UserWarning, match="singular"):
        lap = reg.predict_laplacian(X[:2])
    assert np.isnan(lap).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.isfinite(reg.predict_gradient(X)).all()


def test_cv_delegates_to_its_best_estimator():
    X, y = data(60, seed=14)
    cv = ThinPlateSplineCV(criterion="gcv").fit(X, y)
    best = cv.best_estimator_
    Xq = X[:7] + 0.3
    pred, std = cv.predict(Xq, return_std=True)
    pred_b, std_b = best.predict(Xq, return_std=True)
    np.testing.assert_array_equal(pred, pred_b)
    np.testing.assert_array_equal(std, std_b)
    # The CV's noise_std_ (from its spectral path) and the refit's (from its
    # factor) are the same estimator.
    np.testing.assert_allclose(cv.noise_std_, best.noise_std_, rtol=1e-8)
    np.testing.assert_array_equal(cv.predict_gradient(Xq), best.predict_gradient(Xq))
    np.testing.assert_array_equal(cv.predict_hessian(Xq), best.predict_hessian(Xq))
    np.testing.assert_array_equal(cv.predict_laplacian(Xq), best.predict_laplacian(Xq))
    for kind in ["confidence", "prediction"]:
        np.testing.assert_array_equal(
            cv.predict_interval(Xq, kind=kind)[1], best.predict_interval(Xq, kind=kind)[1]
        )
    np.testing.assert_array_equal(
        cv.predict_interval(Xq, kind="bootstrap", n_bootstraps=20, random_state=1)[0],
        best.predict_interval(Xq, kind="bootstrap", n_bootstraps=20, random_state=1)[0],
    )


def test_rank_reduced_posterior_std():
    # Centres on all the sites, no truncation: the same fit; the rank-reduced
    # posterior equals the exact one at the sites (sigma^2 H W^-1) and omits
    # the prior variance outside its span between them (never larger there).
    rng = np.random.default_rng(15)
    X = rng.uniform(size=(60, 2))
    y = np.sin(3 * X[:, 0]) + X[:, 1] ** 2 + 0.1 * rng.normal(size=60)
    w = rng.uniform(0.5, 2.0, size=60)
    exact = ThinPlateSplineRegressor(rho=1e-3).fit(X, y, sample_weight=w)
    low = ThinPlateSplineRegressor(rho=1e-3, centers=X).fit(X, y, sample_weight=w)
    np.testing.assert_allclose(low.noise_std_, exact.noise_std_, rtol=1e-8)
    np.testing.assert_allclose(
        low.predict(X, return_std=True)[1], exact.predict(X, return_std=True)[1], rtol=1e-7
    )
    Xq = rng.uniform(size=(20, 2))
    assert np.all(low.predict(Xq, return_std=True)[1] <= exact.predict(Xq, return_std=True)[1])
    # Truncated basis: the GAM posterior sigma^2 z^T (Z^T W Z + rho S)^-1 z, dense.
    trunc = ThinPlateSplineRegressor(rho=1e-3, n_basis=25, random_state=0).fit(X, y)
    post = trunc._uq
    from skrbf._core._lowrank import design_rows

    Zq = design_rows(post.basis, (Xq - trunc.shift_) / trunc.scale_)
    Z = design_rows(post.basis, (X - trunc.shift_) / trunc.scale_)
    S = np.diag(np.concatenate([post.basis.penalty, np.zeros(3)]))
    rho_n = 1e-3 / trunc.scale_**2
    V = np.linalg.inv(Z.T @ Z + rho_n * S)
    H = Z @ V @ Z.T
    sigma = np.sqrt(np.sum((y - trunc.predict(X)) ** 2) / (60 - np.trace(H)))
    np.testing.assert_allclose(trunc.noise_std_, sigma, rtol=1e-7)
    np.testing.assert_allclose(
        trunc.predict(Xq, return_std=True)[1],
        sigma * np.sqrt(np.einsum("qi,ij,qj->q", Zq, V, Zq)),
        rtol=1e-6,
    )
    with pytest.raises(NotImplementedError, match="rank-reduced"):
        trunc.predict_interval(Xq, kind="bootstrap")
