"""The many-small-problems engine of the point-cloud smoother against
ThinPlateSplineCV / ThinPlateSplineRegressor, problem by problem."""

import warnings

import numpy as np
import pytest

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf._core._bootstrap import draw_bootstrap
from skrbf._core._multi import make_problem, many_path_errors, stacked_fits
from skrbf.exceptions import ConditioningWarning

RHOS = np.array([0.0, 1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0])


def _problem(n, seed, *, duplicates=0, scale=1.0, shift=0.0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, size=(n, 2))
    y = np.sin(2 * X[:, 0]) * np.cos(X[:, 1]) + rng.normal(scale=0.1, size=n)
    if duplicates:
        pick = rng.choice(n, duplicates, replace=False)
        X = np.vstack([X, X[pick]])
        y = np.concatenate([y, y[pick] + rng.normal(scale=0.3, size=duplicates)])
    return X * scale + shift, y


def _problems():
    # different sizes (two of equal size, stacked together), other units, and
    # one with exact duplicate sites (different targets)
    return [
        _problem(15, 0),
        _problem(20, 1, scale=3.0, shift=5.0),
        _problem(20, 2, scale=0.01),
        _problem(24, 3, duplicates=6),
        _problem(40, 4),
    ]


def _reference(X, y, degree, splits, scale_rho_by_size):
    cv = ThinPlateSplineCV(
        rhos=RHOS,
        degree=degree,
        cv=splits,
        loss="absolute",  # many_path_errors' default loss
        scale_rho_by_size=scale_rho_by_size,
        refit=False,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditioningWarning)
        cv.fit(X, y)
    return cv


@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("scale_rho_by_size", [False, True])
def test_many_path_errors_equal_tps_cv(degree, scale_rho_by_size):
    data = _problems()
    rng = np.random.RandomState(0)
    splits = [draw_bootstrap(len(y), 25, rng) for _, y in data]
    problems, scales = zip(*(make_problem(X, y, degree) for X, y in data), strict=True)
    rhos_n = RHOS[None, :] / np.square(scales)[:, None]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditioningWarning)
        res = many_path_errors(
            list(problems), rhos_n, splits=splits, size_scaling=scale_rho_by_size
        )
    assert problems[3].trivial is False and all(p.trivial for i, p in enumerate(problems) if i != 3)
    for key in ("training_error", "loo_error", "gcv", "bootstrap_loo_error", "split_mean_error"):
        assert res[key].shape == (len(data), RHOS.size)
    for p, ((X, y), sp) in enumerate(zip(data, splits, strict=True)):
        ref = _reference(X, y, degree, sp, scale_rho_by_size).cv_results_
        for key in ("training_error", "loo_error", "bootstrap_loo_error", "split_mean_error"):
            np.testing.assert_allclose(
                res[key][p], ref[key], rtol=1e-7, atol=1e-9, err_msg=f"{key}, problem {p}"
            )
        np.testing.assert_allclose(res["gcv"][p], ref["gcv"], rtol=1e-7, equal_nan=True)
        assert np.isnan(res["gcv"][p][0])  # undefined at rho = 0


def test_many_path_errors_without_splits_and_shared_grid():
    data = _problems()[:3]
    problems = [make_problem(X, y, 1)[0] for X, y in data]
    res = many_path_errors(problems, RHOS)  # one grid (normalized units) for all
    assert set(res) == {"training_error", "loo_error", "gcv", "reml"}
    for p, (X, y) in enumerate(data):
        scale = make_problem(X, y, 1)[1]
        cv = ThinPlateSplineCV(rhos=RHOS * scale**2, criterion="loo", loss="absolute", refit=False)
        cv.fit(X, y)
        np.testing.assert_allclose(res["loo_error"][p], cv.cv_results_["loo_error"], rtol=1e-7)


def test_many_path_errors_inner():
    X, y = _problem(30, 7)
    inner = 10
    data, scale = make_problem(X, y, 1)
    splits = draw_bootstrap(30, 40, np.random.RandomState(1))
    res = many_path_errors(
        [data], RHOS[None] / scale**2, splits=[splits], size_scaling=False, inner=inner
    )
    cv = _reference(X, y, 1, splits, False)
    expect = np.nanmean(cv.point_errors_[:inner], axis=0)
    np.testing.assert_allclose(res["bootstrap_loo_error"][0], expect, rtol=1e-7)
    for j, rho in enumerate(RHOS):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditioningWarning)
            fit = ThinPlateSplineRegressor(rho=rho).fit(X, y)
        train = np.abs(fit.predict(X[:inner]) - y[:inner]).mean()
        np.testing.assert_allclose(res["training_error"][0, j], train, rtol=1e-6, atol=1e-10)


def test_make_problem_merges_exact_duplicates():
    X, y = _problem(12, 5, duplicates=4)
    data, scale = make_problem(X, y, 1)
    assert data.K.shape == (12, 12) and data.y.shape == (16, 1)
    np.testing.assert_array_equal(X, np.unique(X, axis=0)[data.group_of])
    Xu = np.unique(X, axis=0)
    expect = np.sqrt(((Xu - Xu.mean(axis=0)) ** 2).sum(axis=1).max())
    assert scale == pytest.approx(expect)


def _phi(d2):
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 0.5 * d2 * np.log(d2)
    return np.where(d2 > 0, out, 0.0)


def _monomials(q, degree):
    cols = [np.ones(q.shape[0]), q[:, 0], q[:, 1]]
    if degree == 2:
        cols += [q[:, 0] ** 2, q[:, 0] * q[:, 1], q[:, 1] ** 2]
    return np.column_stack(cols)


@pytest.mark.parametrize("degree", [1, 2])
def test_stacked_fits_equal_regressor(degree):
    rng = np.random.default_rng(degree)
    P, n = 6, 18
    Xn = rng.uniform(-1, 1, size=(P, n, 2))
    y = np.sin(3 * Xn[..., 0]) + Xn[..., 1] ** 2 + rng.normal(scale=0.05, size=(P, n))
    rho = np.array([0.0, 1e-3, 1e-2, 0.1, 1.0, 100.0])
    fitted, coef, poly = stacked_fits(Xn, y, rho, degree)
    m = 3 if degree == 1 else 6
    assert fitted.shape == (P, n) and coef.shape == (P, n) and poly.shape == (P, m)
    q = rng.uniform(-1, 1, size=(40, 2))
    for p in range(P):
        reg = ThinPlateSplineRegressor(rho=rho[p], degree=degree).fit(Xn[p], y[p])
        np.testing.assert_allclose(fitted[p], reg.predict(Xn[p]), atol=1e-8)
        d2 = ((q[:, None, :] - Xn[p][None, :, :]) ** 2).sum(-1)
        mine = _phi(d2) @ coef[p] + _monomials(q, degree) @ poly[p]
        np.testing.assert_allclose(mine, reg.predict(q), atol=1e-8)
        # the RBF weights are orthogonal to the polynomials (side conditions)
        np.testing.assert_allclose(_monomials(Xn[p], degree).T @ coef[p], 0.0, atol=1e-8)
    # rho = 0 interpolates
    np.testing.assert_allclose(fitted[0], y[0], atol=1e-8)


def test_stacked_fits_with_exact_duplicates():
    rng = np.random.default_rng(9)
    base = rng.uniform(-1, 1, size=(3, 14, 2))
    Xn = np.concatenate([base, base[:, :4]], axis=1)  # 4 exact duplicates per problem
    y = np.cos(2 * Xn[..., 0]) + rng.normal(scale=0.1, size=Xn.shape[:2])
    rho = np.array([1e-3, 0.1, 10.0])
    fitted, _, _ = stacked_fits(Xn, y, rho, 1)
    for p in range(3):
        # duplicates count twice: the same as the regressor's merged, weighted fit
        reg = ThinPlateSplineRegressor(rho=rho[p]).fit(Xn[p], y[p])
        np.testing.assert_allclose(fitted[p], reg.predict(Xn[p]), atol=1e-7)
    # at rho = 0 the singular system is tolerated (minimum-norm): finite values
    fitted0, coef0, _ = stacked_fits(Xn, y, np.zeros(3), 1)
    assert np.all(np.isfinite(fitted0)) and np.all(np.isfinite(coef0))
    # distinct sites are still interpolated
    np.testing.assert_allclose(fitted0[:, 4:14], y[:, 4:14], atol=1e-6)


@pytest.mark.parametrize("degree", [1, 2])
def test_stacked_fits_weighted_multi_output_equal_eigen_path(degree):
    from skrbf._core._path import decompose, path_fit_criteria, path_polynomial

    rng = np.random.default_rng(11 + degree)
    P, n, t = 5, 16, 3
    Xn = rng.uniform(-1, 1, size=(P, n, 2))
    y = np.stack([np.sin(Xn[..., 0] * (j + 1)) + Xn[..., 1] for j in range(t)], axis=-1)
    y += rng.normal(scale=0.05, size=y.shape)
    d = np.sqrt(rng.uniform(0.5, 3.0, size=(P, n)))
    rho = np.array([0.0, 1e-3, 0.1, 1.0, 50.0])
    from skrbf._core._kernel import polynomial_matrix, polynomial_powers, tps_kernel

    K = tps_kernel(Xn, Xn)
    Pm = polynomial_matrix(Xn, polynomial_powers(2, degree))
    sp = decompose(K, Pm, y, d)
    pf = path_fit_criteria(sp, y, rho[:, None])
    ref_a = path_polynomial(sp, pf.coef)[:, :, 0]
    for weights in (d, None):
        fitted, lam, a, loo = stacked_fits(Xn, y, rho, degree, d=weights, return_loo=True)
        assert fitted.shape == lam.shape == (P, n, t) and loo.shape == (P, t)
        if weights is None:
            # each target column alone gives the same as the stack
            for j in range(t):
                f1, l1, a1 = stacked_fits(Xn, y[..., j], rho, degree)
                np.testing.assert_allclose(fitted[..., j], f1, atol=1e-12)
                np.testing.assert_allclose(lam[..., j], l1, atol=1e-9)
                np.testing.assert_allclose(a[..., j], a1, atol=1e-9)
            continue
        np.testing.assert_allclose(fitted, pf.fitted[:, :, 0], atol=1e-8)
        np.testing.assert_allclose(lam, pf.mu[:, :, 0] * d[..., None], atol=1e-6)
        np.testing.assert_allclose(a, ref_a, atol=1e-6)
        np.testing.assert_allclose(loo, y[:, 0] - pf.loo[:, 0, 0], atol=1e-8)


@pytest.mark.parametrize("inner", [None, 7])
@pytest.mark.parametrize("loss", ["absolute", "squared"])
def test_many_path_errors_stacked_criteria_equal_problem_by_problem(loss, inner):
    # a stack of equal-size problems takes the batched mean-loss path; a
    # callable loss (the same function) goes problem by problem
    from skrbf._core._bootstrap import resolve_loss
    from skrbf._core._multi import make_problems

    rng = np.random.default_rng(5)
    X = rng.uniform(-1, 1, size=(6, 25, 2))
    y = np.sin(2 * X[..., 0]) + rng.normal(scale=0.1, size=X.shape[:2])
    problems = [p for p, _ in make_problems(X, y, 2)]
    fn = resolve_loss(loss)
    fast = many_path_errors(problems, RHOS, loss, inner=inner)
    slow = many_path_errors(problems, RHOS, lambda a, b: fn(a, b), inner=inner)
    for column in ("training_error", "loo_error"):
        np.testing.assert_allclose(fast[column], slow[column], rtol=1e-13, atol=0)
    np.testing.assert_array_equal(fast["gcv"], slow["gcv"])


def test_stacked_fits_extras_do_not_change_the_fit():
    # the LOO residual and gradients are extra work only: the fit, its
    # coefficients and polynomial part are the same without them
    rng = np.random.default_rng(6)
    X = rng.uniform(-1, 1, size=(9, 30, 2))
    y = X[..., 0] ** 2 + rng.normal(scale=0.05, size=X.shape[:2])
    rho = rng.uniform(0, 0.1, size=9)
    full = stacked_fits(X, y, rho, 2, return_loo=True, return_gradient=True)
    bare = stacked_fits(X, y, rho, 2)
    assert len(bare) == 3
    for a, b in zip(full[:3], bare, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
