"""ThinPlateSplineCV against naive refits, and its interplay with the searches.

Every number the path engine reports is compared with a computation written
here from the definitions: explicit ThinPlateSplineRegressor refits per rho
and per bootstrap split, N refits for leave-one-out, and GCV from a hat
matrix built column by column from fits to unit vectors.
"""

import warnings

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import FunctionTransformer
from sklearn.utils.estimator_checks import parametrize_with_checks

import skrbf.model_selection._search as search_module
from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor, h_rho_grid
from skrbf._tps_cv import CV_CRITERIA
from skrbf.datasets import franke, make_franke
from skrbf.model_selection import BootstrapLOOSearchCV, BootstrapLOOSplitter

# Small samples and few bootstrap sets: some points are in every set (the
# estimators warn and leave them out of Eq. 7, as the naive code here does).
pytestmark = pytest.mark.filterwarnings("ignore:.*points were in every bootstrap set:UserWarning")

RTOL = 1e-8
RHOS = np.array([0.0, 1e-5, 1e-3, 1e-2, 1.0])
LOSS_COLUMNS = (
    "training_error",
    "bootstrap_loo_error",
    "split_mean_error",
    "error_632",
    "error_632plus",
    "loo_error",
)
ALL_COLUMNS = (*LOSS_COLUMNS, "gcv", "effective_dof")
BOOTSTRAP_COLUMNS = (
    "bootstrap_loo_error",
    "split_mean_error",
    "error_632",
    "error_632plus",
    "relative_overfitting_rate",
)
CRITERION_COLUMN = {
    "bootstrap_loo": "bootstrap_loo_error",
    "632": "error_632",
    "632plus": "error_632plus",
    "split_mean": "split_mean_error",
    "loo": "loo_error",
    "gcv": "gcv",
    "reml": "reml",
}


def soft_loss(y_true, y_pred):
    """A callable loss (pseudo-Huber), elementwise."""
    d = y_true - y_pred
    return np.sqrt(0.01 + d * d) - 0.1


# ---------------------------------------------------------------- data sets
def franke_data(n, seed, noise=0.05):
    return make_franke(n, noise=noise, random_state=seed)


def data_1d(n, seed):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0.0, 2.0, size=(n, 1))
    y = np.sin(3.0 * X[:, 0]) + 0.1 * rng.normal(size=n)
    return X, y


def data_3d(n, seed):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, size=(n, 3))
    y = np.exp(-(X**2).sum(axis=1)) + X[:, 2] + 0.05 * rng.normal(size=n)
    return X, y


def data_multi(n, seed):
    X, y = make_franke(n, noise=0.05, random_state=seed)
    rng = np.random.default_rng(seed)
    y2 = np.cos(3.0 * X[:, 0]) * X[:, 1] + 0.05 * rng.normal(size=n)
    return X, np.column_stack([y, y2])


def data_duplicates(n_distinct, n_extra, seed):
    """Points with exact duplicate rows (some three times); each copy its own noise."""
    rng = np.random.default_rng(seed)
    X0 = rng.uniform(size=(n_distinct, 2))
    extra = rng.choice(n_distinct, size=n_extra, replace=True)
    X = np.vstack([X0, X0[extra]])
    X = X[rng.permutation(X.shape[0])]
    y = franke(X) + 0.05 * rng.normal(size=X.shape[0])
    assert np.unique(X, axis=0).shape[0] < X.shape[0]
    return X, y


def data_zigzag(n, seed):
    """Alternating signs on a line: out-of-bag predictions from both neighbours have
    the wrong sign, so Err1 exceeds the no-information error gamma."""
    rng = np.random.default_rng(seed)
    X = np.sort(rng.uniform(0.0, 1.0, size=n))[:, None]
    y = (-1.0) ** np.arange(n) + 0.05 * rng.normal(size=n)
    return X, y


DATASETS = {
    "franke": lambda seed: franke_data(45, seed),
    "1d": lambda seed: data_1d(36, seed),
    "3d": lambda seed: data_3d(50, seed),
    "multi": lambda seed: data_multi(40, seed),
    "duplicates": lambda seed: data_duplicates(30, 12, seed),
    "zigzag": lambda seed: data_zigzag(40, seed),
}


# ------------------------------------------------------- naive computations
def fit(X, y, rho, degree, w=None):
    return ThinPlateSplineRegressor(rho=rho, degree=degree).fit(X, y, sample_weight=w)


def naive_loss(loss, y_true, y_pred):
    """Per-sample losses: built-ins and elementwise callables averaged over targets."""
    y_true = np.asarray(y_true, dtype=float)
    y_pred = np.asarray(y_pred, dtype=float).reshape(y_true.shape)
    if loss == "absolute":
        out = np.abs(y_true - y_pred)
    elif loss == "squared":
        out = (y_true - y_pred) ** 2
    else:
        out = np.asarray(loss(y_true, y_pred), dtype=float)
    if out.ndim == 2:
        out = out.mean(axis=1)
    assert out.shape == (y_true.shape[0],)
    return out


def naive_gamma(loss, y, f):
    """Mean of loss(y_i, f(x_j)) over all N**2 pairs (i, j)."""
    n = y.shape[0]
    yi = np.repeat(y, n, axis=0)  # y_0 n times, y_1 n times, ...
    fj = np.tile(f, (n,) + (1,) * (f.ndim - 1))  # f_0 .. f_{n-1}, n times
    return naive_loss(loss, yi, fj).mean()


def efron_632plus(err, err1, gamma):
    """Efron & Tibshirani (1997), Eq. 32.

    ``Err(.632+) = Err(.632) + (Err1' - err) .368 .632 R' / (1 - .368 R')`` with
    ``Err1' = min(Err1, gamma)``, ``R' = (Err1' - err) / (gamma - err)`` when
    ``Err1 > err`` and ``gamma > err`` (else 0) and ``Err(.632)`` from the
    unmodified ``Err1``.
    """
    err632 = 0.368 * err + 0.632 * err1
    err1p = min(err1, gamma)
    R = (err1p - err) / (gamma - err) if (err1 > err and gamma > err) else 0.0
    return err632 + (err1p - err) * 0.368 * 0.632 * R / (1.0 - 0.368 * R)


def naive_bootstrap(X, y, rho, degree, loss, splits, w=None, scale_by_size=False):
    """Eq. 7 and the split mean from one refit per split."""
    N = X.shape[0]
    sums, counts, split_means = np.zeros(N), np.zeros(N), []
    for train, test in splits:
        r = rho * len(train) / N if scale_by_size else rho
        est = fit(X[train], y[train], r, degree, None if w is None else w[train])
        L = naive_loss(loss, y[test], est.predict(X[test]))
        sums[test] += L
        counts[test] += 1
        split_means.append(L.mean())
    tested = counts > 0
    return float(np.mean(sums[tested] / counts[tested])), float(np.mean(split_means))


def naive_loo(X, y, rho, degree, loss, w=None):
    """Leave out every copy of x_i, refit, predict x_i.

    The copies of one location leave out the same rows, so the refit is made
    once per distinct location and scored at each of its copies.
    """
    N = X.shape[0]
    out = np.full(N, np.nan)
    for i in range(N):
        if not np.isnan(out[i]):
            continue
        same = np.all(X == X[i], axis=1)
        keep = ~same
        est = fit(X[keep], y[keep], rho, degree, None if w is None else w[keep])
        out[same] = naive_loss(loss, y[same], est.predict(X[same]))
    assert not np.isnan(out).any()
    return float(out.mean())


def naive_hat(X, rho, degree, w=None):
    """H[:, j] = fit(X, e_j).predict(X).

    One regressor fit to the N unit vectors as N targets (the identity):
    each output column is fitted independently, so column j is the fit to
    ``e_j`` (equal to N single-target fits to rounding, ~1e-13, at a
    fortieth of their time).
    """
    N = X.shape[0]
    H = fit(X, np.eye(N), rho, degree, w).predict(X)
    assert H.shape == (N, N)
    return H


def naive_gcv(y, H):
    """N ||(I - H) y||^2 / trace(I - H)^2, averaged over targets."""
    N = H.shape[0]
    y2 = y.reshape(N, -1)
    resid = y2 - H @ y2
    return float(np.mean(N * (resid**2).sum(axis=0) / (N - np.trace(H)) ** 2))


def naive_full_columns(X, y, rhos, degree, loss, w=None):
    """The columns that need no bootstrap: training error, gamma, LOO, dof, GCV."""
    out = {
        k: np.full(len(rhos), np.nan)
        for k in ("training_error", "gamma", "loo_error", "effective_dof", "gcv")
    }
    for r, rho in enumerate(rhos):
        f = fit(X, y, rho, degree, w).predict(X)
        out["training_error"][r] = naive_loss(loss, y, f).mean()
        out["gamma"][r] = naive_gamma(loss, y, f)
        out["loo_error"][r] = naive_loo(X, y, rho, degree, loss, w)
        H = naive_hat(X, rho, degree, w)
        out["effective_dof"][r] = np.trace(H)
        if rho > 0:
            out["gcv"][r] = naive_gcv(y, H)
    return out


def naive_table(full, X, y, rhos, degree, loss, splits, w=None, scale_by_size=True):
    """Every criterion column of cv_results_ from explicit refits."""
    out = {k: v.copy() for k, v in full.items()}
    for key in BOOTSTRAP_COLUMNS:
        out[key] = np.full(len(rhos), np.nan)
    for r, rho in enumerate(rhos):
        err, gamma = full["training_error"][r], full["gamma"][r]
        err1, split_mean = naive_bootstrap(X, y, rho, degree, loss, splits, w, scale_by_size)
        out["bootstrap_loo_error"][r] = err1
        out["split_mean_error"][r] = split_mean
        out["error_632"][r] = 0.368 * err + 0.632 * err1
        out["error_632plus"][r] = efron_632plus(err, err1, gamma)
    return out


def assert_column(actual, expected, rtol=RTOL, name=""):
    """Relative agreement, measured against the column's largest value.

    Near-zero entries (the training error at rho = 0 is rounding noise on
    both sides) are compared to ``rtol`` times the column's scale.
    """
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert np.array_equal(np.isnan(actual), np.isnan(expected)), name
    if np.all(np.isnan(expected)):
        return
    scale = np.nanmax(np.abs(expected))
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale, err_msg=name)


def splits_of(N, B, seed):
    return list(BootstrapLOOSplitter(B, random_state=seed).split(np.zeros((N, 1))))


# ----------------------------------------------------- exactness, criteria
def test_naive_hat_is_the_fits_to_unit_vectors():
    """The reference hat matrix (one fit to the identity) column by column."""
    X, _ = data_duplicates(20, 6, seed=2)
    w = np.random.default_rng(2).uniform(0.5, 2.0, size=X.shape[0])
    for rho, degree in ((0.0, 1), (1e-3, 2)):
        H = naive_hat(X, rho, degree, w)
        for j in range(X.shape[0]):
            e = np.zeros(X.shape[0])
            e[j] = 1.0
            col = fit(X, e, rho, degree, w).predict(X)
            np.testing.assert_allclose(H[:, j], col, rtol=1e-10, atol=1e-12 * np.abs(H).max())


# One case per distinct path: both degrees, the three kinds of loss (built-in
# absolute and squared, a callable), 1, 2 and 3 features, multi-output with a
# built-in and with a callable loss, and the zigzag data where the .632+
# clamp min(Err1, gamma) acts. (1d with degree 2 and absolute loss, and 3d
# with degree 1 and squared loss, repeated paths these cover; they were cut
# for the suite's time.)
EXACT_CASES = [
    ("franke", 0, 1, "absolute"),
    ("franke", 1, 2, "squared"),
    ("1d", 2, 1, soft_loss),
    ("3d", 5, 2, "absolute"),
    ("multi", 6, 1, "absolute"),
    ("multi", 7, 2, soft_loss),
    ("zigzag", 8, 1, "absolute"),
]


@pytest.mark.parametrize(("dataset", "seed", "degree", "loss"), EXACT_CASES)
def test_every_column_equals_naive_refits(dataset, seed, degree, loss):
    """Both bootstrap rho conventions: scaled by n_b / N (the default) and plain."""
    X, y = DATASETS[dataset](seed)
    B = 8
    splits = splits_of(X.shape[0], B, seed)
    full = naive_full_columns(X, y, RHOS, degree, loss)
    for scale in (True, False):
        kw = {} if scale else {"scale_rho_by_size": False}
        cv = ThinPlateSplineCV(
            RHOS, degree=degree, n_bootstraps=B, loss=loss, random_state=seed, **kw
        ).fit(X, y)
        expected = naive_table(full, X, y, RHOS, degree, loss, splits, scale_by_size=scale)
        np.testing.assert_allclose(cv.rhos_, RHOS, rtol=1e-15)  # round trip via scale**2
        assert cv.n_splits_ == B and cv.bootstrap_computed_
        for key in ALL_COLUMNS:
            assert_column(cv.cv_results_[key], expected[key], name=f"{key} scale={scale}")
        assert np.isnan(cv.cv_results_["gcv"][0])  # undefined at rho = 0
        if dataset == "zigzag":  # the case where Err1' = min(Err1, gamma) matters
            res = cv.cv_results_
            assert np.any(res["bootstrap_loo_error"] > res["no_information_error"])


def test_multi_output_large_sample_bootstrap_equals_refits():
    X, y = data_multi(170, seed=30)  # bootstrap sets of ~107 distinct points
    B = 3
    splits = splits_of(X.shape[0], B, 30)
    rhos = RHOS[[0, 2, 4]]
    cv = ThinPlateSplineCV(rhos, cv=splits, loss="absolute").fit(X, y)
    for r, rho in enumerate(rhos):
        err1, split_mean = naive_bootstrap(X, y, rho, 1, "absolute", splits, None, True)
        assert_column(cv.cv_results_["bootstrap_loo_error"][r], err1, name="err1")
        assert_column(cv.cv_results_["split_mean_error"][r], split_mean, name="split")


@pytest.mark.parametrize(("degree", "loss"), [(1, "absolute"), (2, "squared")])
def test_duplicate_rows_every_column_but_gcv(degree, loss):
    """LOO leaves out a whole distinct location (every copy of x_i)."""
    X, y = data_duplicates(30, 12, seed=11 + degree)
    B = 8
    splits = splits_of(X.shape[0], B, 5)
    full = naive_full_columns(X, y, RHOS, degree, loss)
    for scale in (True, False):
        cv = ThinPlateSplineCV(RHOS, degree=degree, cv=splits, loss=loss, scale_rho_by_size=scale)
        cv.fit(X, y)
        expected = naive_table(full, X, y, RHOS, degree, loss, splits, scale_by_size=scale)
        for key in (*LOSS_COLUMNS, "effective_dof"):
            assert_column(cv.cv_results_[key], expected[key], name=f"{key} scale={scale}")


def test_duplicate_rows_loo_is_not_single_row_loo():
    """Leaving out one copy only would give a different number: the test discriminates."""
    X, y = data_duplicates(30, 12, seed=21)
    rho = 1e-3
    cv = ThinPlateSplineCV([rho], criterion="loo").fit(X, y)
    single = np.mean(
        [
            abs(y[i] - fit(np.delete(X, i, 0), np.delete(y, i), rho, 1).predict(X[i : i + 1])[0])
            for i in range(X.shape[0])
        ]
    )
    assert abs(cv.cv_results_["loo_error"][0] - single) > 1e-4 * single


def test_duplicate_rows_gcv_equals_hat_matrix_formula():
    X, y = data_duplicates(30, 12, seed=13)
    rhos = RHOS[1:]
    cv = ThinPlateSplineCV(rhos, criterion="gcv").fit(X, y)
    expected = [naive_gcv(y, naive_hat(X, rho, 1)) for rho in rhos]
    assert_column(cv.cv_results_["gcv"], expected, name="gcv")


def test_sample_weight_training_error_and_bootstrap_equal_weighted_refits():
    X, y = franke_data(40, seed=8)
    rng = np.random.default_rng(8)
    w = rng.uniform(0.5, 3.0, size=X.shape[0])
    w[[3, 17]] = 0.0  # zero weight: the point is removed (neither fitted nor scored)
    B = 6
    splits = splits_of(X.shape[0], B, 8)
    cv = ThinPlateSplineCV(RHOS, cv=splits, loss="squared").fit(X, y, sample_weight=w)
    # the splits of the kept samples, renumbered among them
    pos = w > 0
    new = np.cumsum(pos) - 1
    kept = [(new[tr[pos[tr]]], new[te[pos[te]]]) for tr, te in splits]
    Xp, yp, wp = X[pos], y[pos], w[pos]
    expected = {"training_error": [], "bootstrap_loo_error": [], "split_mean_error": []}
    for r, rho in enumerate(RHOS):
        f = fit(Xp, yp, rho, 1, wp).predict(Xp)
        expected["training_error"].append(np.mean((yp - f) ** 2))
        err1, split_mean = naive_bootstrap(Xp, yp, rho, 1, "squared", kept, wp, True)
        expected["bootstrap_loo_error"].append(err1)
        expected["split_mean_error"].append(split_mean)
        dof = np.trace(naive_hat(X, rho, 1, w))
        assert_column(cv.cv_results_["effective_dof"][r], dof, name="dof")
    # whole columns: the training error at rho = 0 is rounding noise on both
    # sides, compared to the column's scale
    for key, column in expected.items():
        assert_column(cv.cv_results_[key], column, name=key)
    # the weights matter
    unweighted = ThinPlateSplineCV(RHOS, cv=splits, loss="squared").fit(X, y)
    assert not np.allclose(
        unweighted.cv_results_["training_error"][1:], cv.cv_results_["training_error"][1:]
    )
    # the refitted estimator is the weighted fit
    np.testing.assert_allclose(
        cv.predict(X), fit(X, y, cv.rho_, 1, w).predict(X), rtol=1e-10, atol=1e-12
    )


@pytest.mark.parametrize("lowrank", [False, True])
def test_zero_weight_removes_the_sample_for_every_criterion(lowrank):
    # scikit-learn's convention (and the regressor's): a zero weight equals
    # removing the sample; the CV scored such samples in every criterion
    rng = np.random.default_rng(0)
    X = rng.uniform(size=(60, 2))
    y = np.sin(3 * X[:, 0]) + X[:, 1] + 0.05 * rng.normal(size=60)
    yb = y.copy()
    yb[:5] = 100.0  # gross values that a scored zero-weight sample would show
    w = np.ones(60)
    w[:5] = 0.0
    kw = dict(centers=X[5:35]) if lowrank else {}
    for criterion in CV_CRITERIA:
        params = dict(criterion=criterion, n_bootstraps=8, random_state=0, **kw)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # never out of bag
            got = ThinPlateSplineCV(**params).fit(X, yb, sample_weight=w)
            ref = ThinPlateSplineCV(**params).fit(X[5:], y[5:])
        assert got.rho_ == ref.rho_ and got.best_error_ == ref.best_error_, criterion
        for key, value in ref.cv_results_.items():
            if key not in ("params", "param_rho"):
                np.testing.assert_array_equal(got.cv_results_[key], value, err_msg=key)
        np.testing.assert_array_equal(got.predict(X), ref.predict(X))


def test_zero_weight_leaves_a_given_cv_split_without_test_samples():
    X, y = franke_data(20, seed=3)
    w = np.ones(20)
    w[[0, 1]] = 0.0
    splits = [(np.arange(2, 20), np.array([0, 1]))]
    with pytest.raises(ValueError, match="cv: split 0 has no test sample with positive"):
        ThinPlateSplineCV(RHOS, cv=splits).fit(X, y, sample_weight=w)


def test_scale_rho_by_size_equals_refits_with_scaled_rho():
    X, y = franke_data(45, seed=9)
    B = 7
    splits = splits_of(X.shape[0], B, 9)
    rhos = RHOS[1:]
    assert ThinPlateSplineCV().get_params()["scale_rho_by_size"] is True  # the default
    plain = ThinPlateSplineCV(rhos, cv=splits, loss="absolute", scale_rho_by_size=False).fit(X, y)
    scaled = ThinPlateSplineCV(rhos, cv=splits, loss="absolute", scale_rho_by_size=True).fit(X, y)
    for r, rho in enumerate(rhos):
        for cv, flag in ((scaled, True), (plain, False)):
            err1, split_mean = naive_bootstrap(X, y, rho, 1, "absolute", splits, scale_by_size=flag)
            assert_column(cv.cv_results_["bootstrap_loo_error"][r], err1, name=f"err1 {flag}")
            assert_column(cv.cv_results_["split_mean_error"][r], split_mean, name=f"split {flag}")
    assert not np.allclose(
        plain.cv_results_["bootstrap_loo_error"], scaled.cv_results_["bootstrap_loo_error"]
    )
    for key in ("training_error", "loo_error", "gcv", "effective_dof"):
        np.testing.assert_array_equal(plain.cv_results_[key], scaled.cv_results_[key])


# --------------------------------------------- same splits, same numbers
def test_random_state_and_splitter_give_the_same_splits():
    X, y = franke_data(50, seed=10)
    B, s = 9, 3
    a = ThinPlateSplineCV(RHOS, n_bootstraps=B, random_state=s).fit(X, y)
    b = ThinPlateSplineCV(RHOS, cv=BootstrapLOOSplitter(B, random_state=s)).fit(X, y)
    c = ThinPlateSplineCV(RHOS, n_bootstraps=B, random_state=s + 1).fit(X, y)
    for key in BOOTSTRAP_COLUMNS:
        np.testing.assert_allclose(a.cv_results_[key], b.cv_results_[key], rtol=1e-10)
    np.testing.assert_array_equal(a.point_errors_, b.point_errors_)
    assert not np.allclose(
        a.cv_results_["bootstrap_loo_error"], c.cv_results_["bootstrap_loo_error"]
    )


SEARCH_COLUMNS = (
    "training_error",
    "bootstrap_loo_error",
    "split_mean_error",
    "error_632",
    "error_632plus",
    "no_information_error",
    "relative_overfitting_rate",
)


@pytest.mark.parametrize(("degree", "loss"), [(1, "absolute"), (2, soft_loss)])
def test_search_cv_reports_the_same_bootstrap_numbers(degree, loss):
    X, y = franke_data(45, seed=12)
    B, s = 8, 4
    # BootstrapLOOSearchCV refits with rho itself: compare with the paper's convention
    cv = ThinPlateSplineCV(
        RHOS, degree=degree, n_bootstraps=B, loss=loss, random_state=s, scale_rho_by_size=False
    ).fit(X, y)
    search = BootstrapLOOSearchCV(
        ThinPlateSplineRegressor(degree=degree),
        {"rho": list(RHOS)},
        n_bootstraps=B,
        loss=loss,
        random_state=s,
    ).fit(X, y)
    assert search.fast_path_
    for key in SEARCH_COLUMNS:
        assert_column(search.cv_results_[key], cv.cv_results_[key], rtol=1e-10, name=key)
    assert search.best_index_ == cv.best_index_
    assert search.best_params_["rho"] == cv.rho_


@pytest.mark.parametrize("dataset", ["franke", "multi"])
def test_search_fast_path_equals_general_path(dataset, monkeypatch):
    X, y = DATASETS[dataset](14)
    B, s = 7, 5
    params = {"estimator": ThinPlateSplineRegressor(), "param_grid": {"rho": list(RHOS)}}
    fast = BootstrapLOOSearchCV(**params, n_bootstraps=B, random_state=s).fit(X, y)
    monkeypatch.setattr(search_module, "_try_fast_path", lambda *args, **kwargs: None)
    general = BootstrapLOOSearchCV(**params, n_bootstraps=B, random_state=s).fit(X, y)
    assert fast.fast_path_ and not general.fast_path_
    for key in (*SEARCH_COLUMNS, *(f"split{k}_error" for k in range(B))):
        assert_column(fast.cv_results_[key], general.cv_results_[key], rtol=1e-9, name=key)
    np.testing.assert_allclose(fast.point_errors_, general.point_errors_, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(fast.point_counts_, general.point_counts_)
    assert fast.best_index_ == general.best_index_
    np.testing.assert_allclose(
        fast.predict(X), general.predict(X), rtol=1e-10, atol=1e-12 * np.abs(y).max()
    )


def test_search_general_path_for_other_grids_and_pipelines():
    X, y = franke_data(35, seed=15)
    kw = {"n_bootstraps": 4, "random_state": 0}
    degree_grid = BootstrapLOOSearchCV(
        ThinPlateSplineRegressor(), {"rho": [0.0, 1e-2], "degree": [1, 2]}, **kw
    ).fit(X, y)
    assert not degree_grid.fast_path_
    pipe = make_pipeline(FunctionTransformer(), ThinPlateSplineRegressor())
    piped = BootstrapLOOSearchCV(pipe, {"thinplatesplineregressor__rho": [0.0, 1e-2]}, **kw)
    assert not piped.fit(X, y).fast_path_
    bare = BootstrapLOOSearchCV(ThinPlateSplineRegressor(degree=2), {"rho": [0.0, 1e-2]}, **kw)
    assert bare.fit(X, y).fast_path_


@pytest.mark.parametrize("n", [60, 170])  # 170: bootstrap sets above 96 points, tridiagonal
def test_n_jobs_bit_identical(n):
    X, y = franke_data(n, seed=16)
    kw = {"rhos": RHOS, "n_bootstraps": 6, "random_state": 1, "criterion": "632plus"}
    results = [ThinPlateSplineCV(**kw, n_jobs=j).fit(X, y).cv_results_ for j in (None, 1, 2)]
    for other in results[1:]:
        for key in (*ALL_COLUMNS, *BOOTSTRAP_COLUMNS, "no_information_error"):
            np.testing.assert_array_equal(results[0][key], other[key], err_msg=key)


# ------------------------------------------------ criteria, choice, refit
@pytest.mark.parametrize("criterion", ["loo", "gcv"])
def test_criteria_without_bootstrap(criterion):
    X, y = franke_data(40, seed=17)
    cv = ThinPlateSplineCV(RHOS, criterion=criterion, random_state=0).fit(X, y)
    assert cv.bootstrap_computed_ is False
    assert cv.n_splits_ == 0
    for key in BOOTSTRAP_COLUMNS:
        assert np.all(np.isnan(cv.cv_results_[key])), key
    for key in ("training_error", "loo_error", "effective_dof"):
        assert np.all(np.isfinite(cv.cv_results_[key])), key
    # the non-bootstrap columns are those of a bootstrap run
    full = ThinPlateSplineCV(RHOS, n_bootstraps=3, random_state=0).fit(X, y)
    for key in ("training_error", "loo_error", "gcv", "effective_dof"):
        np.testing.assert_allclose(cv.cv_results_[key], full.cv_results_[key], rtol=1e-12)


@pytest.mark.parametrize("criterion", list(CRITERION_COLUMN))
def test_choice_refit_and_predict(criterion):
    X, y = franke_data(45, seed=18)
    rhos = np.array([0.0, 1e-5, 1e-4, 1e-3, 3e-3, 1e-2, 0.1, 1.0])
    cv = ThinPlateSplineCV(rhos, criterion=criterion, n_bootstraps=6, random_state=2).fit(X, y)
    values = cv.cv_results_[CRITERION_COLUMN[criterion]]
    j = int(np.nanargmin(values))
    assert cv.best_index_ == j
    assert cv.rho_ == pytest.approx(rhos[j], rel=1e-15)
    assert cv.best_error_ == values[j]
    assert cv.best_score_ == -cv.best_error_
    assert type(cv.best_estimator_) is ThinPlateSplineRegressor
    assert cv.best_estimator_.rho == cv.rho_
    assert cv.best_estimator_.degree == 1
    Xq = np.random.default_rng(0).uniform(size=(25, 2))
    fresh = fit(X, y, cv.rho_, 1).predict(Xq)
    np.testing.assert_allclose(cv.best_estimator_.predict(Xq), fresh, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(cv.predict(Xq), cv.best_estimator_.predict(Xq))
    if criterion == "gcv":
        assert j > 0  # NaN at rho = 0 is never chosen


def test_refit_false_and_unfitted_predict():
    X, y = franke_data(30, seed=19)
    with pytest.raises(NotFittedError):
        ThinPlateSplineCV(RHOS).predict(X)
    cv = ThinPlateSplineCV(RHOS, n_bootstraps=3, refit=False, random_state=0)
    # refit=False: an AttributeError naming refit=False, as GridSearchCV's
    with pytest.raises(AttributeError) as info:
        cv.predict(X)
    assert "refit=False" in str(info.value.__cause__)
    cv.fit(X, y)
    assert not hasattr(cv, "best_estimator_")
    assert not hasattr(cv, "predict")
    with pytest.raises(AttributeError) as info:
        cv.predict(X)
    assert "refit=False" in str(info.value.__cause__)


def test_multi_output_predict_shape_and_choice():
    X, y = data_multi(40, seed=20)
    cv = ThinPlateSplineCV(RHOS, n_bootstraps=5, random_state=0).fit(X, y)
    assert cv.predict(X[:7]).shape == (7, 2)
    np.testing.assert_allclose(
        cv.predict(X[:7]), fit(X, y, cv.rho_, 1).predict(X[:7]), rtol=1e-12, atol=1e-14
    )


# ------------------------------------------------------------ the grid
@pytest.mark.parametrize(
    ("data", "degree", "m"),
    [(lambda: franke_data(60, 22), 1, 3), (lambda: data_3d(60, 23), 2, 10)],
)
def test_default_grid_spans_interpolation_to_polynomial(data, degree, m):
    X, y = data()
    N = X.shape[0]
    cv = ThinPlateSplineCV(degree=degree, criterion="gcv").fit(X, y)
    rhos = cv.rhos_
    assert rhos.shape == (30,)
    assert rhos[0] == 0.0
    assert np.all(np.diff(rhos) > 0)
    dof = cv.cv_results_["effective_dof"]
    assert dof[1] > 0.9 * N
    assert dof[-1] < m + 0.1 * N
    # effective dof from an explicit hat matrix at the two ends
    assert np.trace(naive_hat(X, rhos[1], degree)) > 0.9 * N
    assert np.trace(naive_hat(X, rhos[-1], degree)) < m + 0.1 * N
    np.testing.assert_allclose(np.trace(naive_hat(X, rhos[0], degree)), N, rtol=1e-8)
    assert np.all(np.diff(dof) < 0)


def test_int_rhos_gives_that_many():
    X, y = franke_data(40, seed=24)
    for k in (2, 7):
        cv = ThinPlateSplineCV(k, criterion="loo").fit(X, y)
        assert cv.rhos_.shape == (k,)
        assert cv.rhos_[0] == 0.0
        assert len(cv.cv_results_["params"]) == k
    ten = ThinPlateSplineCV(10, criterion="loo").fit(X, y).rhos_
    thirty = ThinPlateSplineCV(None, criterion="loo").fit(X, y).rhos_
    assert ten[1] == pytest.approx(thirty[1], rel=1e-12)
    assert ten[-1] == pytest.approx(thirty[-1], rel=1e-12)


ERROR_COLUMNS = (*ALL_COLUMNS, "no_information_error", "relative_overfitting_rate")


@pytest.mark.parametrize("criterion", ["bootstrap_loo", "gcv"])
def test_default_grid_is_scale_and_translation_free(criterion):
    X, y = franke_data(50, seed=25)
    kw = {"criterion": criterion, "n_bootstraps": 6, "random_state": 3}
    ref = ThinPlateSplineCV(**kw).fit(X, y)
    for c, shift in ((7.3, 0.0), (1e-3, 0.0), (1.0, np.array([5.0, -3.0])), (40.0, 100.0)):
        other = ThinPlateSplineCV(**kw).fit(c * X + shift, y)
        np.testing.assert_allclose(other.rhos_, c**2 * ref.rhos_, rtol=1e-10)
        assert other.best_index_ == ref.best_index_
        assert other.rho_ == pytest.approx(c**2 * ref.rho_, rel=1e-10)
        for key in ERROR_COLUMNS:
            assert_column(other.cv_results_[key], ref.cv_results_[key], name=key)
        Xq = np.random.default_rng(1).uniform(size=(10, 2))
        np.testing.assert_allclose(
            other.predict(c * Xq + shift), ref.predict(Xq), rtol=1e-8, atol=1e-10
        )


def test_user_grid_is_in_original_units():
    """rhos are in the units of X: the same as ThinPlateSplineRegressor's rho."""
    X, y = franke_data(40, seed=26)
    c = 5.0
    a = ThinPlateSplineCV(RHOS, criterion="loo").fit(X, y)
    b = ThinPlateSplineCV(c**2 * RHOS, criterion="loo").fit(c * X, y)
    assert_column(b.cv_results_["loo_error"], a.cv_results_["loo_error"], name="loo")


# ---------------------------------------------------------- refinement
def test_refine_uses_sorted_neighbours_edges_and_needs_two_rhos(monkeypatch):
    # the grid in any order: the neighbours in increasing order (a descending
    # grid gave scipy's "lower bound exceeds the upper bound")
    import skrbf._tps_cv as tps_cv

    X, y = franke_data(45, seed=27)
    seen = []
    original = tps_cv.refine_bounds

    def recording(rhos, j):
        seen.append(original(rhos, j))
        return seen[-1]

    monkeypatch.setattr(tps_cv, "refine_bounds", recording)
    kw = dict(criterion="gcv", refine=True)
    up = ThinPlateSplineCV(np.array([1e-4, 1e-2, 1.0]), **kw).fit(X, y)
    down = ThinPlateSplineCV(np.array([1.0, 1e-2, 1e-4]), **kw).fit(X, y)
    assert up.rho_ == down.rho_ and up.best_error_ == down.best_error_
    assert seen[0] == seen[1]
    lo, hi = seen[0]
    assert lo <= up.rho_ <= hi
    grid = np.array([1e-4, 1e-2, 1.0])
    j = int(np.searchsorted(grid, up.rhos_[up.best_index_]))
    assert lo == (grid[j - 1] if j > 0 else 1e-3 * grid[0])
    assert hi == (grid[j + 1] if j < 2 else 10 * grid[2])
    # the edges: a thousandth of the smallest positive rho below (also from
    # rho = 0), ten times the largest above
    assert tps_cv.refine_bounds(np.array([0.5, 0.0, 2.0]), 1) == (0.5e-3, 0.5)
    assert tps_cv.refine_bounds(np.array([0.5, 0.0, 2.0]), 0) == (0.5e-3, 2.0)
    assert tps_cv.refine_bounds(np.array([0.5, 0.0, 2.0]), 2) == (0.5, 20.0)
    # a one-point grid has no neighbours: refused before any work
    for rhos in ([1.0], [0.3, 0.3]):
        with pytest.raises(ValueError, match="at least two distinct rhos; got 1"):
            ThinPlateSplineCV(rhos, refine=True).fit(X, y)
    assert ThinPlateSplineCV([1.0]).fit(X, y).rho_ == 1.0  # without refine: fine


@pytest.mark.parametrize("criterion", ["bootstrap_loo", "loo", "gcv"])
def test_refine_is_no_worse_and_between_neighbours(criterion):
    X, y = franke_data(45, seed=27)
    rhos = np.geomspace(1e-5, 1.0, 6)
    kw = {"criterion": criterion, "loss": "absolute", "n_bootstraps": 6, "random_state": 4}
    grid = ThinPlateSplineCV(rhos, **kw).fit(X, y)
    refined = ThinPlateSplineCV(rhos, refine=True, **kw).fit(X, y)
    column = CRITERION_COLUMN[criterion]
    grid_min = np.nanmin(grid.cv_results_[column])
    assert refined.best_error_ <= grid_min + 1e-12 * abs(grid_min)
    assert refined.best_score_ == -refined.best_error_
    j = refined.best_index_
    assert j == grid.best_index_
    lo = rhos[j - 1] if j > 0 else 0.0
    hi = rhos[j + 1] if j + 1 < rhos.size else np.inf
    assert lo <= refined.rho_ <= hi
    assert refined.best_estimator_.rho == refined.rho_
    # the reported error is the criterion at rho_, recomputed naively
    if criterion == "bootstrap_loo":
        splits = splits_of(X.shape[0], 6, 4)
        expected, _ = naive_bootstrap(X, y, refined.rho_, 1, "absolute", splits, None, True)
    elif criterion == "loo":
        expected = naive_loo(X, y, refined.rho_, 1, "absolute")
    else:
        expected = naive_gcv(y, naive_hat(X, refined.rho_, 1))
    assert refined.best_error_ == pytest.approx(expected, rel=RTOL)


# ----------------------------------------------------------- h_rho_grid
def test_h_rho_grid_equals_naive_nearest_neighbour_mean():
    rng = np.random.default_rng(28)
    for d in (1, 2, 3):
        X = rng.uniform(size=(25, d)) * 3.0
        nearest = []
        for i in range(X.shape[0]):
            best = np.inf
            for j in range(X.shape[0]):
                if i != j:
                    best = min(best, float(np.sqrt(((X[i] - X[j]) ** 2).sum())))
            nearest.append(best)
        h = float(np.mean(nearest))
        default = (0.0, 0.05, 0.1, 0.5, 1.0, 5.0)
        np.testing.assert_allclose(h_rho_grid(X), np.array(default) * h, rtol=1e-12)
        np.testing.assert_allclose(h_rho_grid(X, [2.0, 0.3]), [2.0 * h, 0.3 * h], rtol=1e-12)


def test_h_rho_grid_bad_input():
    with pytest.raises(ValueError):
        h_rho_grid(np.zeros((1, 2)))
    with pytest.raises(ValueError):
        h_rho_grid(np.array([[0.0, np.nan], [1.0, 1.0]]))


# ------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"rhos": [0.0, -1e-3, 1.0]}, "rhos"),
        ({"rhos": [0.0, np.nan]}, "rhos"),
        ({"rhos": [0.1, np.inf]}, "rhos"),
        ({"rhos": []}, "rhos"),
        ({"rhos": 1}, "rhos"),
        ({"criterion": "aic"}, "criterion"),
        ({"loss": "hinge"}, "loss"),
        ({"n_bootstraps": 0}, "n_bootstraps"),
        ({"degree": 3}, "degree"),
        ({"cv": [(np.arange(20), np.array([], dtype=int))]}, "cv"),
        ({"cv": [(np.arange(10), np.arange(10, 20)), (np.arange(20), [])]}, "cv"),
    ],
)
def test_bad_parameters(params, match):
    X, y = franke_data(20, seed=29)
    with pytest.raises(ValueError, match=match):
        ThinPlateSplineCV(**params).fit(X, y)


def test_clone_keeps_parameters():
    cv = ThinPlateSplineCV(RHOS, degree=2, criterion="gcv", loss=soft_loss, n_jobs=1)
    params = clone(cv).get_params()
    assert params["degree"] == 2 and params["criterion"] == "gcv" and params["loss"] is soft_loss


# ------------------------------------------- bootstrap sets without a fit
def test_bootstrap_set_with_too_few_points_raises_value_error():
    rng = np.random.default_rng(0)
    X, y = rng.normal(size=(10, 4)), rng.normal(size=10)  # m = 5
    splits = [(np.arange(4), np.arange(4, 10))]  # 4 distinct training points
    with pytest.raises(ValueError, match="5"):
        fit(X[:4], y[:4], 0.1, 1)  # no spline exists on this training set
    with pytest.raises(ValueError):
        ThinPlateSplineCV([0.1], cv=splits).fit(X, y)


def _collinear_with_two_off_line(n_line):
    t = np.linspace(0.0, 1.0, n_line)
    X = np.vstack([np.column_stack([t, 2.0 * t]), [[0.5, 0.0], [0.2, 0.9]]])
    y = np.sin(X.sum(axis=1))
    return X, y, [(np.arange(n_line), np.array([n_line, n_line + 1]))]


@pytest.mark.parametrize("n_line", [18, 120])  # stacked and tridiagonal paths
def test_bootstrap_set_not_determining_the_polynomial_raises_value_error(n_line):
    X, y, splits = _collinear_with_two_off_line(n_line)
    with pytest.raises(ValueError, match="polynomial"):
        fit(X[splits[0][0]], y[splits[0][0]], 0.1, 1)
    with pytest.raises(ValueError):
        ThinPlateSplineCV([0.0, 0.1], cv=splits).fit(X, y)


# ------------------------------------------------------- sklearn checks
# Each entry is a check that cannot pass for a mathematical reason: the data
# of the check admit no thin plate spline on some fit the search must make.
# The polynomial part (degree >= 1; r^2 log r is only conditionally positive
# definite of order 2) needs n_features + 1 affinely independent points.
EXPECTED_FAILED_CHECKS = {
    "check_sample_weight_equivalence_on_dense_data": (
        "15 samples (fewer after zero weights) in 30 features: no spline exists "
        "on the full data, which needs 31 affinely independent points"
    ),
    "check_regressor_multioutput": (
        "11 samples in 10 features: the full data determine the linear polynomial "
        "exactly (11 = n_features + 1), so a bootstrap set would have to hold all 11 "
        "points and leave none out of the bag; fit raises a clear ValueError (see "
        "test_bootstrap_sets_that_cannot_fit_the_polynomial_are_redrawn)"
    ),
}


@parametrize_with_checks(
    [ThinPlateSplineCV(n_bootstraps=5, random_state=0)],
    expected_failed_checks=lambda est: EXPECTED_FAILED_CHECKS,
)
def test_sklearn_compatible_tps_cv(estimator, check):
    check(estimator)


# ------------------------------- one path engine, one table, fresh state
def near_duplicate_data():
    rng = np.random.default_rng(0)
    X = rng.uniform(size=(30, 2))
    X = np.vstack([X, X[:5] + 1e-9])
    y = np.sin(3 * X[:, 0]) + 0.1 * rng.normal(size=X.shape[0])
    return X, y


def caught_warnings(fn):
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn()
    return [(w.category, str(w.message)) for w in caught]


def test_search_fast_path_lets_conditioning_warnings_through_once(monkeypatch):
    from skrbf.exceptions import ConditioningWarning

    X, y = near_duplicate_data()
    grid = {"rho": [0.0, 1e-4, 1e-2]}
    kw = {"n_bootstraps": 5, "random_state": 0}

    def fast():
        assert BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, **kw).fit(X, y).fast_path_

    fast_warnings = caught_warnings(fast)
    monkeypatch.setattr(search_module, "_try_fast_path", lambda *args, **kwargs: None)
    general = caught_warnings(
        lambda: BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, **kw).fit(X, y)
    )
    conditioning = [w for w in fast_warnings if w[0] is ConditioningWarning]
    assert len(conditioning) == 1  # once, not silenced and not repeated by the refit
    assert set(fast_warnings) == set(general)  # the same warnings as the general path
    assert len(fast_warnings) == len(set(fast_warnings))  # no duplicates


def test_tps_cv_warns_conditioning_once_and_refit_does_not_repeat_it():
    from skrbf.exceptions import ConditioningWarning

    X, y = near_duplicate_data()
    cv = ThinPlateSplineCV([0.0], n_bootstraps=5, random_state=0)
    got = caught_warnings(lambda: cv.fit(X, y))
    assert [c for c, _ in got].count(ConditioningWarning) == 1
    assert "rho=0" in next(m for c, m in got if c is ConditioningWarning)
    # a well-conditioned grid warns nothing
    X2, y2 = franke_data(30, seed=3)
    ok = caught_warnings(
        lambda: ThinPlateSplineCV([1e-3, 1e-2], n_bootstraps=30, random_state=0).fit(X2, y2)
    )
    assert not [c for c, _ in ok if c is ConditioningWarning]


def test_refit_after_set_params_leaves_no_stale_state():
    X, y = franke_data(40, seed=21)
    cv = ThinPlateSplineCV(RHOS, n_bootstraps=5, random_state=0).fit(X, y)
    assert cv.bootstrap_computed_ and cv.point_errors_.shape == (40, RHOS.size)
    cv.set_params(criterion="loo").fit(X, y)
    assert not cv.bootstrap_computed_ and cv.n_splits_ == 0
    for name in ("point_errors_", "_oob", "_cached_splits", "_fitted_values"):
        assert not hasattr(cv, name), name
    fresh = ThinPlateSplineCV(RHOS, criterion="loo", n_bootstraps=5, random_state=0).fit(X, y)
    assert sorted(vars(cv)) == sorted(vars(fresh))
    cv.set_params(refit=False).fit(X, y)
    assert not hasattr(cv, "best_estimator_")


def test_one_criterion_table_serves_cv_and_search():
    from skrbf._core._rho_cv import CRITERIA, rank_errors

    cv_options = ThinPlateSplineCV._parameter_constraints["criterion"][0].options
    search_options = BootstrapLOOSearchCV._parameter_constraints["criterion"][0].options
    assert cv_options == {n for n, c in CRITERIA.items() if c.role == "select"}
    assert search_options == {
        n for n, c in CRITERIA.items() if c.role == "select" and c.source != "path"
    }
    assert cv_options == set(CRITERION_COLUMN)
    assert {CRITERIA[n].column for n in CRITERION_COLUMN} == set(CRITERION_COLUMN.values())
    # NaN ranks last, after every defined value, in both estimators
    np.testing.assert_array_equal(rank_errors([np.nan, 2.0, 1.0, 2.0]), [4, 2, 1, 2])
    X, y = franke_data(30, seed=22)
    cv = ThinPlateSplineCV(RHOS, criterion="gcv", random_state=0).fit(X, y)
    assert np.isnan(cv.cv_results_["gcv"][0])
    assert cv.cv_results_["rank_gcv"][0] == RHOS.size
    for c in CRITERIA.values():
        assert f"rank_{c.column}" in cv.cv_results_


def test_cv_results_records_the_rho_scaling():
    X, y = franke_data(30, seed=23)
    scaled = ThinPlateSplineCV(RHOS, n_bootstraps=3, random_state=0).fit(X, y)
    plain = ThinPlateSplineCV(RHOS, n_bootstraps=3, random_state=0, scale_rho_by_size=False)
    plain.fit(X, y)
    assert scaled.cv_results_["rho_scaled_by_size"].tolist() == [True] * RHOS.size
    assert plain.cv_results_["rho_scaled_by_size"].tolist() == [False] * RHOS.size
    loo = ThinPlateSplineCV(RHOS, criterion="loo").fit(X, y)  # no bootstrap fits to scale
    assert loo.cv_results_["rho_scaled_by_size"].tolist() == [False] * RHOS.size


# ------------------------------------- input preparation and rho range
@pytest.mark.parametrize(("c", "rho"), [(1.0, 1e308), (1e-300, 1.0), (1e160, 0.0)])
def test_extreme_rho_and_coordinate_scales_give_the_polynomial_limit(c, rho):
    import warnings

    X = np.random.default_rng(0).uniform(size=(12, 2))
    y = X[:, 0] + X[:, 1]  # a plane: both rho = 0 and the polynomial limit reproduce it
    with warnings.catch_warnings():
        warnings.filterwarnings("error", category=RuntimeWarning)
        cv = ThinPlateSplineCV([rho], n_bootstraps=5, random_state=0).fit(X * c, y)
    for key in ("training_error", "bootstrap_loo_error", "loo_error", "error_632plus"):
        assert np.all(np.isfinite(cv.cv_results_[key])), key
    np.testing.assert_allclose(cv.predict(X * c), y, atol=1e-9)


def test_y_is_prepared_as_the_regressor_prepares_it():
    import scipy.sparse as sp

    X = np.random.default_rng(0).uniform(size=(12, 2))
    y = X[:, 0] + X[:, 1] ** 2
    kw = {"n_bootstraps": 5, "random_state": 0}
    # numeric strings are numbers, as for the regressor
    as_str = ThinPlateSplineCV([0.0, 0.1], **kw).fit(X, y.astype(str))
    as_float = ThinPlateSplineCV([0.0, 0.1], **kw).fit(X, y)
    np.testing.assert_allclose(
        as_str.cv_results_["bootstrap_loo_error"], as_float.cv_results_["bootstrap_loo_error"]
    )
    # sparse or non-numeric y: the regressor's error, word for word
    for bad in (sp.csr_matrix(y[:, None]), np.array(["a"] * 12)):
        with pytest.raises((ValueError, TypeError)) as cv_info:
            ThinPlateSplineCV([0.0, 0.1], **kw).fit(X, bad)
        with pytest.raises((ValueError, TypeError)) as reg_info:
            ThinPlateSplineRegressor().fit(X, bad)
        assert type(cv_info.value) is type(reg_info.value)
        assert str(cv_info.value) == str(reg_info.value)


def test_rank_errors_equals_scipy_min_ranking():
    # ranks by sorted search: scipy's rankdata(method="min") with NaN last
    from scipy.stats import rankdata

    from skrbf._core._rho_cv import rank_errors

    rng = np.random.RandomState(0)
    for trial in range(300):
        if trial % 2:
            v = rng.choice([0.0, -0.0, 1.0, 2.0, np.nan, np.inf, 3.5], size=rng.randint(0, 12))
        else:
            v = rng.normal(size=rng.randint(0, 40))
        nan = np.isnan(v)
        ref = rankdata(np.where(nan, np.inf, v), method="min").astype(np.int32)
        ref[nan] = np.count_nonzero(~nan) + 1
        got = rank_errors(v)
        assert got.dtype == np.int32
        np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("criterion", ["loo", "gcv", "reml"])
def test_as_many_points_as_polynomial_terms_says_why_no_criterion(criterion):
    # 3 points, 3 terms of the linear polynomial: every fit interpolates them,
    # so no criterion is defined at any rho; the message says why.
    X = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="undefined on every candidate") as info:
        ThinPlateSplineCV(criterion=criterion).fit(X, [1.0, 2.0, 3.0])
    assert "no more distinct points than the polynomial has terms" in str(info.value)
