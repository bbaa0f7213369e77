"""Posterior variance of the smoothing spline against dense direct evaluations.

Points lie in [-1, 1]^d, the coordinates the core works in.
"""

import shutil
import subprocess

import numpy as np
import pytest

from skrbf._core._fit import fit_tps
from skrbf._core._kernel import evaluate_tps, polynomial_matrix, polynomial_powers, tps_kernel
from skrbf._core._uncertainty import (
    bootstrap_counts,
    bootstrap_predictions,
    fit_rss,
    noise_std,
    posterior_factor,
    posterior_variance,
)


def data(n, d, seed, noise=0.1, weights=True):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, size=(n, d))
    f = np.sin(2.0 * X.sum(axis=1)) + X[:, 0] ** 2
    y = np.column_stack([f, np.cos(2.0 * X[:, 0])]) + noise * rng.normal(size=(n, 2))
    w = rng.uniform(0.5, 2.0, size=n) if weights else np.ones(n)
    return X, y, w


def dense_kriging_variance(X, w, rho, powers, Xq):
    """``min_l l^T (A + rho W^-1) l - 2 l^T k  s.t.  P^T l = p`` by the dense saddle system."""
    n, m = X.shape[0], powers.shape[0]
    S = np.zeros((n + m, n + m))
    S[:n, :n] = tps_kernel(X) + np.diag(rho / w)
    P = polynomial_matrix(X, powers)
    S[:n, n:] = P
    S[n:, :n] = P.T
    rhs = np.vstack([tps_kernel(X, Xq), polynomial_matrix(Xq, powers).T])
    sol = np.linalg.solve(S, rhs)
    lw = sol[:n]
    return -np.einsum("iq,iq->q", sol, rhs) / rho, lw


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("rho", [1e-3, 0.1])
def test_matches_dense_kriging_variance(d, degree, rho):
    X, y, w = data(25, d, seed=d + degree)
    powers = polynomial_powers(d, degree)
    Xq = np.vstack([np.random.default_rng(9).uniform(-1.2, 1.2, size=(30, d)), X[:5]])
    factor = posterior_factor(X, w, rho, powers)
    var = posterior_variance(factor, Xq)
    dense, lw = dense_kriging_variance(X, w, rho, powers, Xq)
    np.testing.assert_allclose(var, dense, rtol=1e-8, atol=1e-10 * dense.max())
    # The kriging weights are the spline's equivalent kernel: l(x)^T y = s(x).
    fit = fit_tps(X, y, w, rho, powers)
    np.testing.assert_allclose(
        lw.T @ y, evaluate_tps(Xq, X, fit.coef, fit.poly_coef, powers), rtol=0, atol=1e-9
    )


def test_is_the_limit_of_a_proper_gaussian_process():
    # Flat prior on the polynomial as the limit of a N(0, tau^2) prior on its
    # coefficients: the posterior variance of the proper GP converges (O(1/tau^2)).
    X, _, w = data(20, 2, seed=3)
    rho, powers = 0.01, polynomial_powers(2, 1)
    Xq = np.random.default_rng(4).uniform(-1.0, 1.0, size=(15, 2))
    ours = posterior_variance(posterior_factor(X, w, rho, powers), Xq)
    b = 1.0 / rho  # sigma = 1
    P, Pq = polynomial_matrix(X, powers), polynomial_matrix(Xq, powers)
    errors = []
    for tau2 in [1e3, 1e4, 1e5]:
        C = b * (tps_kernel(X) + tau2 * P @ P.T) + np.diag(1.0 / w)
        c = b * (tps_kernel(X, Xq) + tau2 * P @ Pq.T)
        prior = b * tau2 * (Pq**2).sum(axis=1)
        post = prior - np.einsum("iq,iq->q", c, np.linalg.solve(C, c))
        errors.append(np.abs(post - ours).max() / ours.max())
    assert errors[2] < 1e-4
    assert errors[1] < errors[0] / 5 and errors[2] < errors[1] / 5


@pytest.mark.parametrize("degree", [1, 2])
def test_data_sites_give_the_hat_matrix_and_its_trace(degree):
    # Wahba (1983): the posterior covariance at the data sites is sigma^2 H W^-1.
    X, _, w = data(30, 2, seed=5)
    rho, powers = 0.02, polynomial_powers(2, degree)
    fit = fit_tps(X, np.eye(30), w, rho, powers)
    H = evaluate_tps(X, X, fit.coef, fit.poly_coef, powers)  # column i: fit to e_i
    factor = posterior_factor(X, w, rho, powers)
    np.testing.assert_allclose(posterior_variance(factor, X), np.diag(H) / w, rtol=1e-8)
    np.testing.assert_allclose(factor.trace_hat, np.trace(H), rtol=1e-10)


def test_weighted_rss_and_noise_variance():
    X, y, w = data(40, 2, seed=6)
    rho, powers = 0.05, polynomial_powers(2, 1)
    fit = fit_tps(X, y, w, rho, powers)
    resid = y - evaluate_tps(X, X, fit.coef, fit.poly_coef, powers)
    rss = fit_rss(fit.coef, w, rho)
    np.testing.assert_allclose(rss, (w[:, None] * resid**2).sum(axis=0), rtol=1e-10)
    trace = posterior_factor(X, w, rho, powers).trace_hat
    np.testing.assert_allclose(noise_std(fit.coef, w, rho, trace) ** 2, rss / (40 - trace))
    pe = np.array([0.5, 0.25])
    np.testing.assert_allclose(
        noise_std(fit.coef, w, rho, trace, n_samples=45, pure_error=pe) ** 2,
        (rss + pe) / (45 - trace),
    )
    with pytest.raises(ValueError, match="does not exist"):
        noise_std(fit.coef, w, rho, 40.0)


def test_rho_zero_is_refused():
    X, _, w = data(20, 2, seed=7)
    with pytest.raises(ValueError, match="rho > 0"):
        posterior_factor(X, w, 0.0, polynomial_powers(2, 1))


def test_zero_noise_limit_at_the_data_sites():
    # Noise-free data: as rho -> 0 the estimated posterior std vanishes at the
    # data sites (sigma^2 -> 0 with H -> I) but not between them.
    rng = np.random.default_rng(8)
    X = rng.uniform(-1.0, 1.0, size=(40, 2))
    y = np.sin(2.0 * X[:, :1]) * np.cos(X[:, 1:])
    w = np.ones(40)
    powers = polynomial_powers(2, 1)
    Xq = rng.uniform(-0.8, 0.8, size=(20, 2))
    site_std, off_std = [], []
    for rho in [1e-2, 1e-4, 1e-6]:
        fit = fit_tps(X, y, w, rho, powers)
        factor = posterior_factor(X, w, rho, powers)
        s2 = noise_std(fit.coef, w, rho, factor.trace_hat)[0] ** 2
        site_std.append(np.sqrt(s2 * posterior_variance(factor, X)).max())
        off_std.append(np.sqrt(s2 * posterior_variance(factor, Xq)).max())
    assert site_std[1] < site_std[0] / 5 and site_std[2] < site_std[1] / 5
    assert site_std[2] < 1e-2 * off_std[2]


def test_chunks_and_threads_do_not_change_results():
    X, _, w = data(50, 2, seed=9)
    factor = posterior_factor(X, w, 0.01, polynomial_powers(2, 2))
    Xq = np.random.default_rng(1).uniform(-1, 1, size=(41, 2))
    full = posterior_variance(factor, Xq)
    small = posterior_variance(factor, Xq, chunk_bytes=1, n_threads=3)
    np.testing.assert_allclose(full, small, rtol=1e-10)
    assert posterior_variance(factor, np.empty((0, 2))).shape == (0,)


R_SCRIPT = r"""
suppressMessages(library(fields))
x <- as.matrix(read.csv("x.csv", header = FALSE))
y <- read.csv("y.csv", header = FALSE)[, 1]
xq <- as.matrix(read.csv("xq.csv", header = FALSE))
lam <- scan("lambda.txt", quiet = TRUE)
f <- Tps(x, y, lambda = lam, scale.type = "unscaled")
write.table(predict(f, xq), "pred.csv", row.names = FALSE, col.names = FALSE)
write.table(predictSE(f, xq), "se.csv", row.names = FALSE, col.names = FALSE)
write.table(c(f$tauHat.GCV, f$tauHat.MLE, fields:::radbas.constant(2, 2)), "tau.csv",
            row.names = FALSE, col.names = FALSE)
"""


@pytest.mark.skipif(shutil.which("Rscript") is None, reason="R (Rscript) not installed")
def test_ratio_to_fields_predictSE_is_one_constant(tmp_path):
    probe = subprocess.run(
        ["Rscript", "-e", "library(fields)"], capture_output=True, text=True, check=False
    )
    if probe.returncode != 0:
        pytest.skip("R package fields not installed")
    X, y, _ = data(60, 2, seed=11)
    y = y[:, 0]
    Xq = np.random.default_rng(2).uniform(-1.0, 1.0, size=(25, 2))
    lam = 0.002
    for name, arr in [("x", X), ("y", y[:, None]), ("xq", Xq)]:
        np.savetxt(tmp_path / f"{name}.csv", arr, delimiter=",", fmt="%.17g")
    (tmp_path / "lambda.txt").write_text(repr(lam))
    (tmp_path / "run.R").write_text(R_SCRIPT)
    subprocess.run(["Rscript", "run.R"], cwd=tmp_path, check=True, capture_output=True)
    pred_r = np.loadtxt(tmp_path / "pred.csv")
    se_r = np.loadtxt(tmp_path / "se.csv")
    tau_gcv, tau_mle, const = np.loadtxt(tmp_path / "tau.csv")
    # fields' kernel is const * r^2 log r, so its lambda is our rho times const.
    rho = lam / const
    powers = polynomial_powers(2, 1)
    w = np.ones(60)
    fit = fit_tps(X, y[:, None], w, rho, powers)
    pred = evaluate_tps(Xq, X, fit.coef, fit.poly_coef, powers)[:, 0]
    np.testing.assert_allclose(pred, pred_r, rtol=0, atol=1e-8)  # the same fit
    factor = posterior_factor(X, w, rho, powers)
    sigma2 = noise_std(fit.coef, w, rho, factor.trace_hat)[0] ** 2
    se = np.sqrt(sigma2 * posterior_variance(factor, Xq))
    ratio = se / se_r
    np.testing.assert_allclose(ratio, ratio.mean(), rtol=1e-7)
    # The constant is the ratio of the two noise estimates: ours is fields'
    # tauHat.GCV (residual based); predictSE uses the likelihood pair tauHat.MLE.
    np.testing.assert_allclose(np.sqrt(sigma2), tau_gcv, rtol=1e-8)
    np.testing.assert_allclose(ratio.mean(), tau_gcv / tau_mle, rtol=1e-7)


def test_bootstrap_refits_are_fits_of_the_resample_with_repeats():
    from sklearn.utils import check_random_state

    from skrbf import ThinPlateSplineRegressor

    X, y, w = data(30, 2, seed=12, weights=False)
    rho, powers = 0.01, polynomial_powers(2, 1)
    counts = bootstrap_counts(30, 3, check_random_state(0))
    assert counts.shape == (3, 30) and (counts.sum(axis=1) == 30).all()
    Xq = np.random.default_rng(0).uniform(-1, 1, size=(7, 2))
    preds = bootstrap_predictions(X, y, w, rho, powers, Xq, counts)
    for b in range(3):
        idx = np.repeat(np.arange(30), counts[b])
        reg = ThinPlateSplineRegressor(rho=rho).fit(X[idx], y[idx])
        np.testing.assert_allclose(preds[b], reg.predict(Xq), rtol=0, atol=1e-9)
