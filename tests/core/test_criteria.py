"""REML, noise variance and effective dof against dense direct evaluations."""

import shutil
import subprocess

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.linalg import null_space
from scipy.optimize import minimize_scalar

from skrbf._core import _criteria as C
from skrbf._core._fit import unique_rows
from skrbf._core._kernel import polynomial_matrix, polynomial_powers, tps_kernel
from skrbf._core._path import decompose


def _data(n, t=1, *, dup=0, weighted=False, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(size=(n, 2))
    if dup:
        X = np.vstack([X, X[:dup]])
    N = X.shape[0]
    f = np.sin(3 * X[:, :1]) + np.cos(2 * X[:, 1:]) * np.arange(1, t + 1)
    y = f + 0.1 * rng.standard_normal((N, t))
    w = rng.uniform(0.5, 2.0, N) if weighted else np.ones(N)
    return X, y, w


def _spectral(X, y, w, degree=1):
    """The exact path's spectral quantities on merged sites (as ThinPlateSplineCV)."""
    Xu, g = unique_rows(X)
    wg = np.bincount(g, weights=w, minlength=Xu.shape[0])
    yg = np.zeros((Xu.shape[0], y.shape[1]))
    np.add.at(yg, g, w[:, None] * y)
    yg /= wg[:, None]
    P = polynomial_matrix(Xu, polynomial_powers(X.shape[1], degree))
    sp = decompose(tps_kernel(Xu), P, yg, np.sqrt(wg))
    r0, n = C.pure_error(g, w, y)
    return sp, r0, n, P.shape[1]


def _dense_neg_reml(X, y, w, rho, degree=1):
    """-l_R from the explicit N x N mixed-model covariance, sigma^2 profiled numerically.

    y = P a + f + e, cov(f) = b K, e ~ N(0, sigma^2 W^-1), rho = sigma^2 / b.
    The restricted likelihood is the density of the orthonormal contrasts
    z = C^T W^(1/2) y with C^T W^(1/2) P = 0 (per target, summed: returned per target).
    """
    D = np.sqrt(w)
    K = tps_kernel(X) * D[:, None] * D[None, :]
    P = polynomial_matrix(X, polynomial_powers(X.shape[1], degree)) * D[:, None]
    Cn = null_space(P.T)  # (N, N - m), orthonormal
    M = Cn.T @ K @ Cn
    nr = Cn.shape[1]
    out = []
    for j in range(y.shape[1]):
        z = Cn.T @ (D * y[:, j])
        if rho > 0:
            base = np.eye(nr) + M / rho  # cov = sigma^2 * base
        else:
            base = M  # cov = b * M
        sign, logdet = np.linalg.slogdet(base)
        assert sign > 0
        quad = z @ np.linalg.solve(base, z)

        def m2l(log_s2, logdet=logdet, quad=quad):
            s2 = np.exp(log_s2)
            return nr * np.log(2 * np.pi * s2) + logdet + quad / s2

        guess = np.log(quad / nr)
        res = minimize_scalar(
            m2l, bounds=(guess - 3, guess + 3), method="bounded", options={"xatol": 1e-10}
        )
        out.append(0.5 * res.fun)
    return np.array(out)


@pytest.mark.parametrize(
    "dup, weighted, t, rhos",
    [
        (0, False, 1, [0.0, 1e-4, 1e-2, 1.0]),
        (0, True, 2, [0.0, 3e-3, 0.3]),
        (5, False, 1, [1e-3, 0.1]),
        (6, True, 3, [1e-4, 1e-2, 2.0]),
    ],
)
def test_reml_matches_dense_restricted_likelihood(dup, weighted, t, rhos):
    X, y, w = _data(25, t, dup=dup, weighted=weighted, seed=dup + t)
    sp, r0, n, m = _spectral(X, y, w)
    got = C.reml_criterion(sp.ev, sp.beta, np.array(rhos), n_samples=n, n_null=m, r0=r0)
    assert got.shape == (len(rhos), t)
    want = np.array([_dense_neg_reml(X, y, w, r) for r in rhos])
    assert_allclose(got, want, rtol=1e-7, atol=1e-7)


def test_reml_finite_and_continuous_at_rho_zero():
    X, y, w = _data(30, 2)
    sp, r0, n, m = _spectral(X, y, w)
    v = C.reml_criterion(sp.ev, sp.beta, np.array([0.0, 1e-12]), n_samples=n, n_null=m, r0=r0)
    assert np.all(np.isfinite(v))
    assert_allclose(v[0], v[1], rtol=1e-6)


def test_reml_with_pure_error_is_infinite_at_rho_zero():
    X, y, w = _data(20, dup=4)
    sp, r0, n, m = _spectral(X, y, w)
    assert r0[0] > 0 and n == 24
    v = C.reml_criterion(sp.ev, sp.beta, np.array([0.0, 1e-3]), n_samples=n, n_null=m, r0=r0)
    assert v[0, 0] == np.inf and np.isfinite(v[1, 0])


def _dense_hat(X, w, rho):
    """Sample-level hat matrix of the weighted smoothing spline (rho > 0)."""
    N = X.shape[0]
    K = tps_kernel(X)
    P = polynomial_matrix(X, polynomial_powers(2, 1))
    m = P.shape[1]
    A = np.block([[K + rho * np.diag(1 / w), P], [P.T, np.zeros((m, m))]])
    sol = np.linalg.solve(A, np.vstack([np.eye(N), np.zeros((m, N))]))
    return K @ sol[:N] + P @ sol[N:]


@pytest.mark.parametrize("dup, weighted", [(0, False), (0, True), (5, True)])
def test_dof_rss_and_noise_variance_match_dense_hat_matrix(dup, weighted):
    X, y, w = _data(22, 2, dup=dup, weighted=weighted, seed=3)
    sp, r0, n, m = _spectral(X, y, w)
    rhos = np.array([1e-3, 0.05, 1.0])
    dof = C.effective_dof(sp.ev, rhos, m)
    rss = C.weighted_rss(sp.ev, sp.beta, rhos, r0)
    pen = C.penalized_rss(sp.ev, sp.beta, rhos, r0)
    s2 = C.noise_variance(rss, n, dof)
    for r, rho in enumerate(rhos):
        H = _dense_hat(X, w, rho)
        resid = y - H @ y
        want_rss = np.einsum("i,it->t", w, resid**2)
        assert_allclose(dof[r], np.trace(H), rtol=1e-8)
        assert_allclose(rss[r], want_rss, rtol=1e-7)
        assert_allclose(s2[r], want_rss / (X.shape[0] - np.trace(H)), rtol=1e-7)
        # RSS + rho * lam^T K lam with lam = W (y - s) / rho
        lam = w[:, None] * resid / rho
        want_pen = want_rss + rho * np.einsum("it,ij,jt->t", lam, tps_kernel(X), lam)
        assert_allclose(pen[r], want_pen, rtol=1e-6)


def test_noise_variance_undefined_at_interpolation():
    X, y, w = _data(15)
    sp, r0, n, m = _spectral(X, y, w)
    rhos = np.array([0.0, 0.1])
    dof = C.effective_dof(sp.ev, rhos, m)
    s2 = C.noise_variance(C.weighted_rss(sp.ev, sp.beta, rhos, r0), n, dof)
    assert_allclose(dof[0], n)
    assert np.isnan(s2[0, 0]) and s2[1, 0] > 0


def test_noise_variance_with_pure_error_at_interpolation():
    X, y, w = _data(15, dup=5)
    sp, r0, n, m = _spectral(X, y, w)
    dof = C.effective_dof(sp.ev, np.array([0.0]), m)
    s2 = C.noise_variance(C.weighted_rss(sp.ev, sp.beta, np.array([0.0]), r0), n, dof)
    assert_allclose(dof, [15.0])
    assert_allclose(s2[0], r0 / 5.0)


def test_pure_error_weighted():
    g = np.array([0, 1, 0, 2, 1])
    w = np.array([1.0, 2.0, 3.0, 1.0, 0.0])
    y = np.array([[1.0], [5.0], [2.0], [7.0], [9.0]])
    r0, n = C.pure_error(g, w, y)
    mean0 = (1 * 1 + 3 * 2) / 4
    assert_allclose(r0, [1 * (1 - mean0) ** 2 + 3 * (2 - mean0) ** 2])
    assert n == 4


def test_batched_problems_equal_separate():
    probs = [_spectral(*_data(18, 2, seed=s)) for s in range(3)]
    ev = np.stack([p[0].ev for p in probs])
    q = np.stack([p[0].beta for p in probs])
    rhos = np.array([0.0, 0.01, 1.0])
    got = C.reml_criterion(ev, q, rhos, n_samples=18, n_null=3)
    for b, p in enumerate(probs):
        assert_allclose(got[b], C.reml_criterion(p[0].ev, p[0].beta, rhos, n_samples=18, n_null=3))
    assert_allclose(C.effective_dof(ev, rhos, 3)[1], C.effective_dof(probs[1][0].ev, rhos, 3))


def test_pencil_form_matches_dense_mixed_model():
    """The rank-reduced path's form: basis X = [X0 | X1], penalty blkdiag(0, S1)."""
    rng = np.random.default_rng(7)
    N, m0, p1, t = 40, 3, 8, 2
    X0 = np.column_stack([np.ones(N), rng.standard_normal((N, m0 - 1))])
    X1 = rng.standard_normal((N, p1))
    B = rng.standard_normal((p1, p1))
    S1 = B @ B.T + 0.1 * np.eye(p1)
    y = rng.standard_normal((N, t))
    Xb = np.hstack([X0, X1])
    S = np.zeros((m0 + p1, m0 + p1))
    S[m0:, m0:] = S1
    # What the pencil path does: data-orthonormal basis, diagonal penalty.
    Q, R = np.linalg.qr(Xb)
    Ri = np.linalg.inv(R)
    s, U = np.linalg.eigh(Ri.T @ S @ Ri)
    qall = U.T @ (Q.T @ y)
    r0 = (y**2).sum(axis=0) - (qall**2).sum(axis=0)
    ev, q, n0 = C.spectral_from_pencil(s, qall)
    assert n0 == m0 and ev.size == p1
    rhos = np.array([1e-2, 0.3, 5.0])
    got = C.reml_criterion(ev, q, rhos, n_samples=N, n_null=n0, r0=r0)
    # Dense: beta1 ~ N(0, (sigma^2/rho) S1^-1), contrasts annihilating X0.
    Cn = null_space(X0.T)
    nr = Cn.shape[1]
    for r, rho in enumerate(rhos):
        base = np.eye(nr) + Cn.T @ X1 @ np.linalg.solve(S1, X1.T) @ Cn / rho
        _, logdet = np.linalg.slogdet(base)
        for j in range(t):
            z = Cn.T @ y[:, j]
            quad = z @ np.linalg.solve(base, z)
            want = 0.5 * (nr * np.log(2 * np.pi * quad / nr) + nr + logdet)
            assert_allclose(got[r, j], want, rtol=1e-9)
    # The dof and RSS of the pencil form: the penalised least-squares fit.
    for r, rho in enumerate(rhos):
        beta = np.linalg.solve(Xb.T @ Xb + rho * S, Xb.T @ y)
        H = Xb @ np.linalg.solve(Xb.T @ Xb + rho * S, Xb.T)
        assert_allclose(C.effective_dof(ev, rhos, n0)[r], np.trace(H), rtol=1e-9)
        assert_allclose(
            C.weighted_rss(ev, q, rhos, r0)[r], ((y - Xb @ beta) ** 2).sum(axis=0), rtol=1e-9
        )


def test_bad_input():
    with pytest.raises(ValueError, match="rhos"):
        C.reml_criterion(np.ones(3), np.ones((3, 1)), [-1.0], n_samples=6, n_null=3)
    with pytest.raises(ValueError, match="more samples"):
        C.reml_criterion(np.ones(3), np.ones((3, 1)), [1.0], n_samples=3, n_null=3)


def _have_fields():
    if shutil.which("Rscript") is None:
        return False
    r = subprocess.run(["Rscript", "-e", "library(fields)"], capture_output=True)
    return r.returncode == 0


@pytest.mark.skipif(not _have_fields(), reason="R with fields not available")
def test_against_fields_tps_reml(tmp_path):
    """fields::Tps(method="REML"): the same lambda, -lnLike Prof, eff.df and tauHat.

    Mapping: fields' kernel is r^2 log r / (8 pi) (radbas.constant(2, 2)) and
    its system is (K_fields + lambda W^-1), so rho = 8 pi lambda
    (scale.type="unscaled"; skrbf's internal normalisation is undone in rho).
    """
    X, y, w = _data(60, seed=11)
    path = tmp_path / "d.csv"
    np.savetxt(path, np.column_stack([X, y]), delimiter=",")
    script = (
        "suppressMessages(library(fields));"
        f"d<-as.matrix(read.csv('{path}',header=FALSE));"
        "g<-Tps(d[,1:2],d[,3],scale.type='unscaled',method='REML');"
        "e<-g$lambda.est['REML',];"
        "cat(sprintf('%.12g', c(g$lambda, e['-lnLike Prof'], g$eff.df, e['tauHat'])))"
    )
    out = subprocess.run(["Rscript", "-e", script], capture_output=True, text=True, check=True)
    lam, nll, edf, tau = map(float, out.stdout.split())
    sp, _, n, m = _spectral(X, y, w)

    def f(lr):
        return C.reml_criterion(sp.ev, sp.beta, np.exp([lr]), n_samples=n, n_null=m)[0, 0]

    res = minimize_scalar(
        f, bounds=(np.log(1e-7), np.log(10.0)), method="bounded", options={"xatol": 1e-9}
    )
    # fields' optimiser stops at a looser tolerance: compare the minimum value
    # tightly and the lambda loosely; then everything at fields' own lambda.
    assert_allclose(res.fun, nll, rtol=1e-6)
    assert_allclose(np.exp(res.x) / (8 * np.pi), lam, rtol=0.02)
    rho = np.array([8 * np.pi * lam])
    dof = C.effective_dof(sp.ev, rho, m)
    s2 = C.noise_variance(C.weighted_rss(sp.ev, sp.beta, rho), n, dof)
    assert_allclose(dof[0], edf, rtol=1e-6)
    assert_allclose(np.sqrt(s2[0, 0]), tau, rtol=1e-6)
    assert res.fun <= f(np.log(rho[0])) + 1e-9


# --------------------------------------------------------------------------
# ThinPlateSplineCV(criterion="reml"), noise_std_ and effective_dof_
# --------------------------------------------------------------------------
@pytest.mark.parametrize("dup, weighted, t", [(0, False, 1), (0, True, 2), (6, True, 2)])
def test_cv_reml_column_matches_dense(dup, weighted, t):
    from skrbf import ThinPlateSplineCV

    X, y, w = _data(24, t, dup=dup, weighted=weighted, seed=20 + dup)
    X = 3.0 * X + 1.0  # not the unit square: the normalisation must not matter
    rhos = np.array([0.0, 1e-3, 0.05, 2.0]) * 9.0
    yy = y[:, 0] if t == 1 else y
    cv = ThinPlateSplineCV(rhos, criterion="reml", refit=False).fit(X, yy, sample_weight=w)
    want = np.array(
        [_dense_neg_reml(X, y, w, r).mean() if (r > 0 or not dup) else np.inf for r in rhos]
    )
    assert_allclose(cv.cv_results_["reml"], want, rtol=1e-7)
    assert cv.best_index_ == int(np.argmin(want))
    assert cv.cv_results_["rank_reml"][cv.best_index_] == 1
    assert not cv.bootstrap_computed_


@pytest.mark.parametrize("dup, weighted, t", [(0, False, 1), (5, True, 2)])
def test_cv_noise_std_and_effective_dof_match_dense_hat(dup, weighted, t):
    from skrbf import ThinPlateSplineCV

    X, y, w = _data(26, t, dup=dup, weighted=weighted, seed=40 + dup)
    yy = y[:, 0] if t == 1 else y
    cv = ThinPlateSplineCV(criterion="reml", refine=True).fit(X, yy, sample_weight=w)
    H = _dense_hat(X, w, cv.rho_)
    resid = y - H @ y
    s2 = np.einsum("i,it->t", w, resid**2) / (X.shape[0] - np.trace(H))
    assert_allclose(cv.effective_dof_, np.trace(H), rtol=1e-7)
    if t == 1:
        assert isinstance(cv.noise_std_, float)
    assert_allclose(np.ravel(cv.noise_std_), np.sqrt(s2), rtol=1e-6)
    # the one estimator: the refitted regressor reports the same
    assert_allclose(cv.noise_std_, cv.best_estimator_.noise_std_, rtol=1e-7)


def test_cv_noise_std_nan_at_interpolation():
    from skrbf import ThinPlateSplineCV

    X, y, _ = _data(20)
    cv = ThinPlateSplineCV([0.0], criterion="gcv", refit=False)
    with pytest.raises(ValueError, match="undefined"):
        cv.fit(X, y[:, 0])  # GCV is undefined at rho = 0 ...
    cv = ThinPlateSplineCV([0.0], criterion="reml", refit=False).fit(X, y[:, 0])
    assert np.isfinite(cv.cv_results_["reml"][0])  # ... REML is not
    assert np.isnan(cv.noise_std_)
    assert_allclose(cv.effective_dof_, 20.0)


def test_cv_noise_std_and_dof_rank_reduced_with_all_centres_equal_exact():
    from skrbf import ThinPlateSplineCV

    X, y, _ = _data(40, 2, seed=5)
    rhos = np.array([1e-3, 1e-2, 0.1])
    exact = ThinPlateSplineCV(rhos, criterion="reml", refit=False).fit(X, y)
    low = ThinPlateSplineCV(rhos, criterion="reml", centers=X, refit=False).fit(X, y)
    assert low.rho_ == exact.rho_
    assert_allclose(low.effective_dof_, exact.effective_dof_, rtol=1e-7)
    assert_allclose(low.noise_std_, exact.noise_std_, rtol=1e-6)
