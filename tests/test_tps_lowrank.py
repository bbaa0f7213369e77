"""ThinPlateSplineRegressor(n_basis=..., centers=...): the rank-reduced path."""

import warnings

import numpy as np
import pytest

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf.datasets import make_franke
from skrbf.exceptions import ConditioningWarning


def data(n=120, seed=0, t=1):
    X, y = make_franke(n, noise=0.05, random_state=seed)
    if t == 2:
        y = np.column_stack([y, np.sin(3 * X[:, 0])])
    return X, y


def assert_rel(actual, expected, rtol):
    scale = np.abs(expected).max()
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale)


@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("t", [1, 2])
def test_all_points_equals_exact(degree, t):
    X, y = data(100, t=t)
    w = np.random.default_rng(1).uniform(0.5, 2.0, 100)
    Q = np.random.default_rng(2).uniform(size=(30, 2))
    for rho in (1e-5, 1e-3, 1e-1):
        exact = ThinPlateSplineRegressor(rho, degree=degree).fit(X, y, sample_weight=w)
        low = ThinPlateSplineRegressor(rho, degree=degree, n_basis=100).fit(X, y, sample_weight=w)
        given = ThinPlateSplineRegressor(rho, degree=degree, centers=X).fit(X, y, sample_weight=w)
        assert_rel(low.predict(Q), exact.predict(Q), 1e-8)
        assert_rel(given.predict(Q), exact.predict(Q), 1e-8)
        assert low.n_basis_ == 100 and exact.n_basis_ == 100
        assert low.predict(Q).shape == exact.predict(Q).shape
        # the centres are the data points, in some order: same spline
        order = np.lexsort(low.centers_.T)
        ref = np.lexsort(exact.centers_.T)
        assert_rel(low.rbf_coef_[order], exact.rbf_coef_[ref], 1e-7)
        assert_rel(low.poly_coef_, exact.poly_coef_, 1e-7)


def test_fitted_attributes_and_determinism():
    X, y = data(2000, seed=1)
    a = ThinPlateSplineRegressor(1e-4, n_basis=60, random_state=0).fit(X, y)
    b = ThinPlateSplineRegressor(1e-4, n_basis=60, random_state=0).fit(X, y)
    np.testing.assert_array_equal(a.predict(X[:50]), b.predict(X[:50]))
    assert a.n_basis_ == 60
    assert a.centers_.shape == (200, 2)  # MIN_CANDIDATES, eigen-truncated to k
    assert a.rbf_coef_.shape == (200,) and a.poly_coef_.shape == (3,)
    assert 3 < a.effective_dof_ <= 60
    assert set(a.k_check_) == {"n_basis", "effective_dof", "k_index", "p_value", "adequate"}
    # the attributes describe the spline: evaluate them by hand
    from skrbf._core._kernel import polynomial_matrix, tps_kernel

    Q = X[:20]
    manual = (
        tps_kernel(Q, a.centers_) @ a.rbf_coef_
        + polynomial_matrix(Q, a.poly_powers_) @ a.poly_coef_
    )
    assert_rel(manual, a.predict(Q), 1e-8)


def test_k_check_flags_too_small_k():
    X, y = data(4000, seed=2)
    small = ThinPlateSplineRegressor(1e-8, n_basis=8, random_state=0).fit(X, y)
    assert not small.k_check_["adequate"]
    big = ThinPlateSplineRegressor(1e-4, n_basis=150, random_state=0).fit(X, y)
    assert big.k_check_["adequate"]


def test_zero_weights_and_duplicates():
    X, y = data(300, seed=3)
    X = np.vstack([X, X[:10]])
    y = np.concatenate([y, y[:10] + 0.1])
    w = np.ones(310)
    w[5] = 0.0
    low = ThinPlateSplineRegressor(1e-3, n_basis=200, random_state=0).fit(X, y, sample_weight=w)
    keep = w > 0
    ref = ThinPlateSplineRegressor(1e-3, n_basis=200, random_state=0).fit(X[keep], y[keep])
    assert_rel(low.predict(X[:40]), ref.predict(X[:40]), 1e-10)


# --------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "bad",
    [
        pytest.param(lambda n: np.r_[np.nan, np.ones(n - 1)], id="nan"),
        pytest.param(lambda n: np.r_[-1.0, np.ones(n - 1)], id="negative"),
        pytest.param(lambda n: np.zeros(n), id="all-zero"),
        pytest.param(lambda n: np.r_[np.inf, np.ones(n - 1)], id="inf"),
        pytest.param(lambda n: np.ones(n - 1), id="short"),
    ],
)
def test_bad_weights_same_message_as_exact(bad):
    X, y = data(60)
    w = bad(60)
    messages = []
    for est in (
        ThinPlateSplineRegressor(1e-3),
        ThinPlateSplineRegressor(1e-3, n_basis=30, random_state=0),
        ThinPlateSplineCV([1e-3, 1e-1], n_basis=30, random_state=0),
    ):
        with pytest.raises(ValueError) as exc:
            est.fit(X, y, sample_weight=w)
        messages.append(str(exc.value))
    assert messages[0]  # a message, and the same one on every path
    assert messages[1] == messages[0]
    assert messages[2] == messages[0]
    part = ThinPlateSplineRegressor(1e-3, n_basis=30, random_state=0)
    with pytest.raises(ValueError) as exc:
        part.partial_fit(X, y, sample_weight=w)
    assert str(exc.value) == messages[0]


def test_n_basis_not_above_polynomial():
    X, y = data(50)
    with pytest.raises(ValueError, match="n_basis"):
        ThinPlateSplineRegressor(n_basis=3).fit(X, y)
    with pytest.raises(ValueError, match="n_basis"):
        ThinPlateSplineRegressor(n_basis=6, degree=2).fit(X, y)
    with pytest.raises(ValueError, match="n_basis"):
        ThinPlateSplineRegressor(n_basis=True).fit(X, y)


def test_n_basis_above_distinct_points_is_clipped():
    X, y = data(50)
    X = np.vstack([X, X[:5]])
    y = np.concatenate([y, y[:5]])
    with pytest.warns(UserWarning, match="using n_basis=50"):
        reg = ThinPlateSplineRegressor(1e-3, n_basis=80).fit(X, y)
    assert reg.n_basis_ == 50
    exact = ThinPlateSplineRegressor(1e-3).fit(X, y)
    assert_rel(reg.predict(X), exact.predict(X), 1e-8)


def test_bad_centers():
    X, y = data(50)
    with pytest.raises(ValueError, match=r"centers must have shape \(n_centers, 2\)"):
        ThinPlateSplineRegressor(centers=np.zeros((5, 3))).fit(X, y)
    line = np.column_stack([np.linspace(0, 1, 10), np.linspace(0, 1, 10)])
    with pytest.raises(ValueError, match="centers do not determine"):
        ThinPlateSplineRegressor(centers=line).fit(X, y)
    with pytest.raises(ValueError, match="n_basis=20 is larger than the 10 distinct centers"):
        ThinPlateSplineRegressor(centers=X[:10], n_basis=20).fit(X, y)
    with pytest.raises(ValueError, match="NaN"):
        ThinPlateSplineRegressor(centers=np.full((5, 2), np.nan)).fit(X, y)


def test_smaller_n_basis_truncates_given_centers():
    X, y = data(400, seed=4)
    full = ThinPlateSplineRegressor(1e-4, centers=X[:100]).fit(X, y)
    cut = ThinPlateSplineRegressor(1e-4, centers=X[:100], n_basis=40).fit(X, y)
    assert full.n_basis_ == 100 and cut.n_basis_ == 40
    assert cut.effective_dof_ < 40


def test_duplicate_centres_warn():
    X, y = data(200, seed=5)
    C = np.vstack([X[:30], X[:3] + 1e-14])
    with pytest.warns(ConditioningWarning):
        reg = ThinPlateSplineRegressor(1e-4, centers=C).fit(X, y)
    assert np.all(np.isfinite(reg.predict(X)))


# --------------------------------------------------------------------------
# The path: with centres = all points it is the exact ThinPlateSplineCV
# --------------------------------------------------------------------------
@pytest.mark.parametrize("criterion", ["gcv", "loo", "bootstrap_loo"])
def test_cv_with_all_points_equals_exact_cv(criterion):
    X, y = data(80, seed=6)
    X = np.vstack([X, X[:4]])  # duplicates: LOO leaves a location out with its copies
    y = np.concatenate([y, y[:4] - 0.05])
    rhos = np.array([1e-5, 1e-4, 1e-3, 1e-2])
    from skrbf._core._bootstrap import draw_bootstrap

    splits = draw_bootstrap(X.shape[0], 8, np.random.RandomState(0))
    kw = {"criterion": criterion, "cv": splits, "loss": "absolute"}
    cv = ThinPlateSplineCV(rhos, **kw).fit(X, y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditioningWarning)
        low = ThinPlateSplineCV(rhos, n_basis=80, random_state=0, **kw).fit(X, y)
    keys = ["training_error", "loo_error", "gcv", "effective_dof", "no_information_error"]
    if criterion == "bootstrap_loo":
        keys += ["bootstrap_loo_error", "error_632", "error_632plus", "split_mean_error"]
    for key in keys:
        assert_rel(low.cv_results_[key], cv.cv_results_[key], 1e-8)
    assert low.best_index_ == cv.best_index_ and low.rho_ == cv.rho_
    assert low.n_basis_ == 80
    assert_rel(low.predict(X[:20]), cv.predict(X[:20]), 1e-8)


@pytest.mark.parametrize(("n", "n_centres"), [(38, 40), (50, 150)])
def test_cv_with_fewer_samples_than_centres_fits_as_the_regressor(n, n_centres):
    # the directions the rows do not see are fully penalised (they were
    # counted as unpenalised, and every criterion failed with REML's message)
    X, y = data(n)
    C = make_franke(n_centres, random_state=5)[0]
    rhos = np.array([1e-3, 1e-2, 1e-1])
    for criterion in ("gcv", "loo", "reml", "bootstrap_loo"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # never-out-of-bag points; conditioning
            cv = ThinPlateSplineCV(
                rhos, criterion=criterion, centers=C, n_bootstraps=5, random_state=0
            ).fit(X, y)
        assert np.isfinite(cv.best_error_)
        for column in ("gcv", "loo_error", "reml", "training_error", "effective_dof"):
            assert np.all(np.isfinite(cv.cv_results_[column])), column
    for j, rho in enumerate(rhos):
        # the hat matrix column by column: the regressor fitted to unit targets
        reg = ThinPlateSplineRegressor(rho, centers=C).fit(X, np.eye(n))
        H = reg.predict(X)
        dof = np.trace(H)
        assert_rel(cv.cv_results_["effective_dof"][j], dof, 1e-8)
        rss = np.sum((y - H @ y) ** 2)
        assert_rel(cv.cv_results_["gcv"][j], n * rss / (n - dof) ** 2, 1e-8)
        assert_rel(cv.cv_results_["training_error"][j], rss / n, 1e-8)


def test_cv_criterion_undefined_without_residual_rows_names_it():
    X, y = data(3)
    C = make_franke(40, random_state=5)[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for criterion in ("reml", "gcv"):
            with pytest.raises(ValueError, match=f"criterion '{criterion}' is undefined"):
                ThinPlateSplineCV(criterion=criterion, centers=C).fit(X, y)
        # REML is NaN there (3 rows, 3 polynomial terms), not an error of LOO
        cv = ThinPlateSplineCV(criterion="loo", centers=C).fit(X, y)
    assert np.all(np.isnan(cv.cv_results_["reml"]))


def test_cv_rank_reduced_refine_and_reml_column():
    X, y = data(3000, seed=8)
    cv = ThinPlateSplineCV(n_basis=60, criterion="gcv", refine=True, random_state=0).fit(X, y)
    assert cv.n_basis_ == 60 and cv.best_estimator_.n_basis_ == 60
    res = cv.cv_results_
    assert np.all(np.isfinite(res["reml"][1:])) and np.isinf(res["reml"][0])
    grid = res["gcv"][cv.best_index_]
    assert cv.best_error_ <= grid
    # the refit is the regressor at the chosen rho with the same centres
    reg = ThinPlateSplineRegressor(cv.rho_, n_basis=60, random_state=0).fit(X, y)
    assert_rel(cv.predict(X[:50]), reg.predict(X[:50]), 1e-10)


def test_partial_fit_equals_fit_with_the_same_centres():
    X, y = data(3000, seed=9, t=2)
    w = np.random.default_rng(4).uniform(0.5, 2.0, 3000)
    C = X[:80]
    full = ThinPlateSplineRegressor(1e-4, centers=C, n_basis=50).fit(X, y, sample_weight=w)
    part = ThinPlateSplineRegressor(1e-4, centers=C, n_basis=50)
    for s in range(0, 3000, 700):
        part.partial_fit(X[s : s + 700], y[s : s + 700], sample_weight=w[s : s + 700])
    assert_rel(part.predict(X[:100]), full.predict(X[:100]), 1e-8)
    assert part.effective_dof_ == pytest.approx(full.effective_dof_, rel=1e-8)
    # fit starts afresh
    part.fit(X[:500], y[:500])
    again = ThinPlateSplineRegressor(1e-4, centers=C, n_basis=50).fit(X[:500], y[:500])
    assert_rel(part.predict(X[:10]), again.predict(X[:10]), 1e-12)


def test_partial_fit_bad_input():
    X, y = data(200, seed=10)
    with pytest.raises(AttributeError, match="partial_fit"):
        ThinPlateSplineRegressor(1e-3).partial_fit(X, y)
    assert not hasattr(ThinPlateSplineRegressor(), "partial_fit")
    reg = ThinPlateSplineRegressor(1e-3, n_basis=20, random_state=0).partial_fit(X, y)
    with pytest.raises(ValueError, match="features"):
        reg.partial_fit(np.ones((5, 3)), np.ones(5))
    with pytest.raises(ValueError, match="target"):
        reg.partial_fit(X[:10], np.ones((10, 2)))


# each criterion once, each number of targets once (the pairs repeat paths)
@pytest.mark.parametrize(("criterion", "t"), [("gcv", 2), ("reml", 1)])
def test_cv_partial_fit_equals_fit_with_the_same_centres(criterion, t):
    X, y = data(3000, seed=11, t=t)
    w = np.random.default_rng(5).uniform(0.5, 2.0, 3000)
    C = X[:90]
    kw = dict(criterion=criterion, centers=C, n_basis=60)
    full = ThinPlateSplineCV(**kw).fit(X, y, sample_weight=w)
    part = ThinPlateSplineCV(**kw)
    for s in range(0, 3000, 700):
        assert part.partial_fit(X[s : s + 700], y[s : s + 700], sample_weight=w[s : s + 700])
    assert part.rho_ == pytest.approx(full.rho_, rel=1e-10)
    assert part.best_index_ == full.best_index_
    assert_rel(part.rhos_, full.rhos_, 1e-10)
    for col in ("gcv", "reml", "effective_dof"):
        ok = np.isfinite(full.cv_results_[col])
        np.testing.assert_array_equal(np.isfinite(part.cv_results_[col]), ok)
        assert_rel(part.cv_results_[col][ok], full.cv_results_[col][ok], 1e-10)
    assert part.effective_dof_ == pytest.approx(full.effective_dof_, rel=1e-10)
    np.testing.assert_allclose(part.noise_std_, full.noise_std_, rtol=1e-10)
    assert_rel(part.predict(X[:100]), full.predict(X[:100]), 1e-10)
    assert part.n_basis_ == full.n_basis_ == 60
    # the columns that need the rows again are not computed
    for col in ("loo_error", "training_error", "bootstrap_loo_error"):
        assert np.isnan(part.cv_results_[col]).all()
    # an explicit grid, and refine, work from the factor alone
    rhos = full.rhos_[1::3]
    a = ThinPlateSplineCV(rhos, refine=True, **kw).fit(X, y, sample_weight=w)
    b = ThinPlateSplineCV(rhos, refine=True, **kw)
    for s in range(0, 3000, 1000):
        b.partial_fit(X[s : s + 1000], y[s : s + 1000], sample_weight=w[s : s + 1000])
    assert b.rho_ == pytest.approx(a.rho_, rel=1e-6)
    assert_rel(b.predict(X[:20]), a.predict(X[:20]), 1e-6)


@pytest.mark.parametrize("cls", [ThinPlateSplineRegressor, ThinPlateSplineCV])
def test_partial_fit_refuses_a_changed_stream_parameter(cls):
    # set_params(degree=2, n_basis=60) between batches was ignored silently
    X, y = data(600, seed=3)
    base = dict(n_basis=30, random_state=0)
    base.update(rho=1e-3) if cls is ThinPlateSplineRegressor else base.update(criterion="gcv")
    C = X[:40]
    changes = [
        ("degree", dict(degree=2)),
        ("n_basis", dict(n_basis=60)),
        ("centers", dict(centers=C)),
        ("random_state", dict(random_state=1)),
        ("discretize", dict(discretize=10)),
    ]
    for name, change in changes:
        est = cls(**base).partial_fit(X[:300], y[:300])
        before = est.predict(X[:20])
        est.set_params(**change)
        with pytest.raises(ValueError, match=f"^{name} changed since the first partial_fit"):
            est.partial_fit(X[300:], y[300:])
        np.testing.assert_array_equal(est.predict(X[:20]), before)  # the stream is kept
        first = cls(**base).get_params()
        est.set_params(**{k: first[k] for k in change})  # back: the stream goes on
        est.partial_fit(X[300:], y[300:])
        ref = cls(**base).partial_fit(X[:300], y[:300]).partial_fit(X[300:], y[300:])
        np.testing.assert_array_equal(est.predict(X[:20]), ref.predict(X[:20]))
    # given centres: a changed array (same shape) is refused, an equal copy is not
    est = cls(**dict(base, centers=C)).partial_fit(X[:300], y[:300])
    est.set_params(centers=C.copy())
    est.partial_fit(X[300:400], y[300:400])
    est.set_params(centers=C + 1e-9)
    with pytest.raises(ValueError, match=r"^centers changed .*array of shape \(40, 2\)"):
        est.partial_fit(X[400:], y[400:])
    # partial_fit after fit starts a new stream: the fit's data are not in it
    est = cls(**base).fit(X, y).partial_fit(X[:300], y[:300])
    fresh = cls(**base).partial_fit(X[:300], y[:300])
    np.testing.assert_array_equal(est.predict(X[:20]), fresh.predict(X[:20]))
    est.set_params(degree=2).fit(X[:300], y[:300])  # fit after a change: fine


def test_partial_fit_rho_may_change_between_batches():
    X, y = data(600, seed=3)
    reg = ThinPlateSplineRegressor(1e-3, centers=X[:30])
    reg.partial_fit(X[:300], y[:300]).set_params(rho=1e-1).partial_fit(X[300:], y[300:])
    ref = ThinPlateSplineRegressor(1e-1, centers=X[:30]).fit(X, y)
    assert_rel(reg.predict(X[:50]), ref.predict(X[:50]), 1e-8)


def test_cv_partial_fit_chooses_centres_from_the_first_batch():
    X, y = data(2000, seed=12)
    cv = ThinPlateSplineCV(criterion="gcv", n_basis=40, random_state=0)
    cv.partial_fit(X[:1000], y[:1000]).partial_fit(X[1000:], y[1000:])
    # the same basis as a fit on the first batch, then the factor of all rows
    C = ThinPlateSplineCV(criterion="gcv", n_basis=40, random_state=0).fit(X[:1000], y[:1000])
    C = C.best_estimator_.centers_
    np.testing.assert_array_equal(cv.best_estimator_.centers_, C)
    ref = ThinPlateSplineCV(criterion="gcv", n_basis=40, centers=C).fit(X, y)
    assert_rel(cv.predict(X[:50]), ref.predict(X[:50]), 1e-8)
    # fit starts afresh (the streamed factor is dropped)
    cv.fit(X[:500], y[:500])
    again = ThinPlateSplineCV(criterion="gcv", n_basis=40, random_state=0).fit(X[:500], y[:500])
    assert_rel(cv.predict(X[:10]), again.predict(X[:10]), 1e-12)


@pytest.mark.parametrize("criterion", ["loo", "bootstrap_loo", "632", "632plus", "split_mean"])
def test_cv_partial_fit_rejects_criteria_that_need_the_data(criterion):
    X, y = data(300, seed=13)
    cv = ThinPlateSplineCV(criterion=criterion, n_basis=30, random_state=0)
    with pytest.raises(ValueError, match="needs the whole data again"):
        cv.partial_fit(X, y)
    assert not hasattr(cv, "rho_")


def test_cv_partial_fit_bad_input():
    X, y = data(300, seed=14)
    assert not hasattr(ThinPlateSplineCV(), "partial_fit")
    with pytest.raises(AttributeError, match="partial_fit"):
        ThinPlateSplineCV().partial_fit(X, y)
    cv = ThinPlateSplineCV(criterion="gcv", n_basis=30, random_state=0).partial_fit(X, y)
    with pytest.raises(ValueError, match="features"):
        cv.partial_fit(np.ones((5, 3)), np.ones(5))
    with pytest.raises(ValueError, match="target"):
        cv.partial_fit(X[:10], np.ones((10, 2)))


def test_cv_partial_fit_checks_the_largest_target_of_all_batches_as_fit():
    # partial_fit after batches 1..j refuses or accepts what fit on their
    # concatenation does: the largest |y| over every row of positive weight
    # so far (a zero weight removes the row; a tiny later batch is fine after
    # a unit-sized one)
    X, y = data(600, seed=15)
    rhos = np.logspace(-7, -1, 13)
    params = dict(criterion="gcv", n_basis=30, random_state=0, rhos=rhos)
    w = np.ones(600)
    w[7] = 0.0
    huge = y.copy()
    huge[8] = 1e200
    with pytest.raises(ValueError, match=r"largest \|y\|") as mem:
        ThinPlateSplineCV(**params).fit(X, huge, sample_weight=w)
    with pytest.raises(ValueError, match=r"largest \|y\|") as stream:
        ThinPlateSplineCV(**params).partial_fit(X[:300], huge[:300], w[:300])
    assert str(stream.value) == str(mem.value)
    huge = y.copy()
    huge[7] = 1e200  # on the zero-weight row: removed, as without the row
    keep = w > 0
    ref = ThinPlateSplineCV(**params).fit(X[keep], y[keep])
    got = ThinPlateSplineCV(**params).fit(X, huge, sample_weight=w)
    np.testing.assert_array_equal(got.cv_results_["gcv"], ref.cv_results_["gcv"])
    got = ThinPlateSplineCV(**params).partial_fit(X[:300], huge[:300], w[:300])
    ref = ThinPlateSplineCV(**params).partial_fit(X[:300][keep[:300]], y[:300][keep[:300]])
    np.testing.assert_array_equal(got.cv_results_["gcv"], ref.cv_results_["gcv"])
    tiny = y.copy()
    tiny[300:] *= 1e-200
    ref = ThinPlateSplineCV(**params).fit(X[:300], tiny[:300])
    C = ref.best_estimator_.centers_
    # accepted: the largest |y| over all rows is about 1
    ref = ThinPlateSplineCV(criterion="gcv", n_basis=30, centers=C, rhos=rhos).fit(X, tiny)
    cv = ThinPlateSplineCV(**params).partial_fit(X[:300], tiny[:300])
    cv.partial_fit(X[300:], tiny[300:])
    assert cv.best_index_ == ref.best_index_
    assert_rel(cv.predict(X[:20]), ref.predict(X[:20]), 1e-8)
    # a tiny first batch alone is refused, as fit on it is
    with pytest.raises(ValueError, match=r"largest \|y\|"):
        ThinPlateSplineCV(**params).fit(X[300:], tiny[300:])
    with pytest.raises(ValueError, match=r"largest \|y\|"):
        ThinPlateSplineCV(**params).partial_fit(X[300:], tiny[300:])
    # a refused batch leaves the stream as it was, and fit starts afresh
    before = cv.predict(X[:20])
    with pytest.raises(ValueError, match=r"largest \|y\|"):
        cv.partial_fit(X[:10], np.full(10, 1e200))
    np.testing.assert_array_equal(cv.predict(X[:20]), before)
    cv.fit(X[300:], y[300:])
    cv.partial_fit(X[300:], tiny[300:] * 0)  # all zero after a fresh start: fine


def test_k_check_on_first_access_equals_the_eager_check():
    # k_check_ is computed when first read, from the rows drawn at fit time
    # and the generator's state after the draw: the same dict as the check
    # computed at once (k_check), for a held and a streamed design
    from skrbf._core._fit import rho_to_normalized
    from skrbf._lowrank_fit import fit_at_rho, k_check, prepare_lowrank

    for n, hold in ((3000, True), (7000, False)):  # all rows / a subsample of K_CHECK_ROWS
        X, y = data(n, seed=4)
        reg = ThinPlateSplineRegressor(1e-4, n_basis=40, random_state=3).fit(X, y)
        assert reg._k_check._result is None  # not computed yet
        got = reg.k_check_
        assert reg.k_check_ is got  # computed once
        prob = prepare_lowrank(
            X, y[:, None], np.ones(n), degree=1, n_basis=40, centers=None, random_state=3,
            hold=hold,
        )  # fmt: skip
        res = fit_at_rho(prob, float(rho_to_normalized(1e-4, prob.norm.scale)))
        ref = k_check(prob, res["path"], 0, 3)
        assert got["p_value"] == ref["p_value"] and got["adequate"] == ref["adequate"]
        assert got["k_index"] == pytest.approx(ref["k_index"], rel=1e-10)
        assert got["effective_dof"] == pytest.approx(ref["effective_dof"], rel=1e-12)
    assert not hasattr(ThinPlateSplineRegressor(1e-4).fit(X[:50], y[:50]), "k_check_")


def test_k_check_with_a_generator_instance_draws_at_fit_time():
    # a RandomState instance advances during fit (as before), whether or not
    # k_check_ is read, so later draws from it do not depend on reading it
    X, y = data(1500, seed=5)
    states = []
    for read in (False, True):
        rng = np.random.RandomState(7)
        reg = ThinPlateSplineRegressor(1e-4, n_basis=30, random_state=rng).fit(X, y)
        if read:
            assert reg.k_check_["n_basis"] == 30
        states.append(rng.randint(2**31))
    assert states[0] == states[1]
    assert reg._k_check._result is not None


def test_gcv_row_pass_only_up_to_row_pass_max(monkeypatch):
    # with GCV/REML the row-based columns are computed up to ROW_PASS_MAX
    # samples and NaN beyond; the choice of rho is the same either way
    from skrbf import _lowrank_fit as lf

    X, y = data(1200, seed=6)
    fits = {}
    for limit in (1200, 1199):
        monkeypatch.setattr(lf, "ROW_PASS_MAX", limit)
        fits[limit] = ThinPlateSplineCV(criterion="gcv", n_basis=40, random_state=0).fit(X, y)
    full, one_pass = fits[1200].cv_results_, fits[1199].cv_results_
    for col in ("loo_error", "training_error", "no_information_error"):
        assert np.isfinite(full[col]).all() and np.isnan(one_pass[col]).all()
    # (the held design and the streamed one are blocked differently: rounding)
    np.testing.assert_allclose(one_pass["gcv"], full["gcv"], rtol=1e-12)
    assert fits[1199].best_index_ == fits[1200].best_index_
    assert fits[1199].rho_ == pytest.approx(fits[1200].rho_, rel=1e-12)  # the grid: same


# --------------------------------------------------------------------------
# discretize: the binned design
# --------------------------------------------------------------------------
def replaced_by_sites(X, w, bins):
    """Every point replaced by its cell's weighted centroid, computed by a loop."""
    pos = w > 0
    lo, hi = X[pos].min(axis=0), X[pos].max(axis=0)
    width = (hi - lo).max() / bins
    shape = np.maximum(1, np.ceil((hi - lo) / width - 1e-9)).astype(int)
    idx = np.clip(np.floor((X - lo) / width), 0, shape - 1).astype(int)
    Xr = X.copy()
    for cell in {tuple(i) for i in idx[pos]}:
        members = np.all(idx == cell, axis=1)
        wm = np.where(members & pos, w, 0.0)
        Xr[members] = (wm[:, None] * X).sum(axis=0) / wm.sum()
    return Xr, len({tuple(i) for i in idx[pos]})


# each degree once, each number of targets once (the pairs repeat paths)
@pytest.mark.parametrize(("degree", "t"), [(1, 2), (2, 1)])
def test_discretize_equals_the_fit_on_replaced_points(degree, t):
    X, y = data(1500, seed=3, t=t)
    X = np.vstack([X, X[:30]])  # duplicates
    y = np.concatenate([y, y[:30] + 0.05])
    w = np.random.default_rng(5).uniform(0.5, 2.0, X.shape[0])
    w[::23] = 0.0
    # a cell with zero-weight points only (they keep their positions)
    lo, width = X.min(axis=0), (X.max(axis=0) - X.min(axis=0)).max() / 12
    mid = np.floor((X - lo) / width).astype(int)
    w[np.all(mid == mid[np.argmin(((X - 0.5) ** 2).sum(axis=1))], axis=1)] = 0.0
    Xr, n_cells = replaced_by_sites(X, w, 12)
    assert n_cells < len({tuple(i) for i in mid})
    Q = np.random.default_rng(2).uniform(size=(40, 2))
    for rho in (1e-5, 1e-3):
        binned = ThinPlateSplineRegressor(
            rho, degree=degree, n_basis=30, discretize=12, random_state=0
        ).fit(X, y, sample_weight=w)
        # the centres are chosen among the sites ...
        assert binned.n_cells_ == n_cells
        assert all(np.isclose(Xr, c).all(axis=1).any() for c in binned.centers_)
        # ... and with them the fit is the ordinary one on the replaced points
        ref = ThinPlateSplineRegressor(rho, degree=degree, n_basis=30, centers=binned.centers_).fit(
            Xr, y, sample_weight=w
        )
        assert_rel(binned.predict(Q), ref.predict(Q), 1e-8)
        assert binned.predict(Q).shape == ref.predict(Q).shape
        np.testing.assert_allclose(binned.effective_dof_, ref.effective_dof_, rtol=1e-8)
        np.testing.assert_allclose(binned.noise_std_, ref.noise_std_, rtol=1e-8)
    rhos = np.geomspace(1e-6, 1e-1, 6)
    for criterion in ("gcv", "reml", "loo"):
        cv = ThinPlateSplineCV(
            rhos, degree=degree, criterion=criterion, n_basis=30, discretize=12, random_state=0
        ).fit(X, y, sample_weight=w)
        cref = ThinPlateSplineCV(
            rhos, degree=degree, criterion=criterion, centers=cv.best_estimator_.centers_,
            n_basis=30,
        ).fit(Xr, y, sample_weight=w)  # fmt: skip
        # exact LOO leaves a cell out with all its rows: the replaced rows
        # share the cell's site, a location the ordinary fit leaves out whole
        for col in (
            "gcv", "reml", "effective_dof", "loo_error", "training_error",
            "no_information_error",
        ):  # fmt: skip
            np.testing.assert_allclose(cv.cv_results_[col], cref.cv_results_[col], rtol=1e-8)
        assert np.isfinite(cv.cv_results_["loo_error"]).all()
        assert cv.rho_ == cref.rho_ and cv.n_cells_ == n_cells
        assert_rel(cv.predict(Q), cref.predict(Q), 1e-8)


def test_discretize_ignores_row_order_and_is_deterministic():
    X, y = data(3000, seed=4)
    w = np.random.default_rng(6).uniform(0.5, 2.0, 3000)
    perm = np.random.default_rng(7).permutation(3000)
    a = ThinPlateSplineCV(criterion="gcv", n_basis=40, discretize=25, random_state=1)
    b = ThinPlateSplineCV(criterion="gcv", n_basis=40, discretize=25, random_state=1)
    a.fit(X, y, sample_weight=w)
    b.fit(X[perm], y[perm], sample_weight=w[perm])
    # the same sites (to the rounding of the sums, which follow the row order)
    np.testing.assert_allclose(a.best_estimator_.centers_, b.best_estimator_.centers_, rtol=1e-13)
    np.testing.assert_allclose(a.cv_results_["gcv"], b.cv_results_["gcv"], rtol=1e-10)
    assert_rel(b.predict(X[:30]), a.predict(X[:30]), 1e-10)
    c = ThinPlateSplineCV(criterion="gcv", n_basis=40, discretize=25, random_state=1)
    np.testing.assert_array_equal(c.fit(X, y, sample_weight=w).predict(X[:30]), a.predict(X[:30]))


def test_discretize_auto_and_fine_grid():
    from skrbf._lowrank_fit import default_bins

    X, y = data(2000, seed=8)
    auto = ThinPlateSplineRegressor(1e-4, n_basis=40, discretize="auto", random_state=0)
    auto.fit(X, y)
    b = default_bins(40)
    same = ThinPlateSplineRegressor(1e-4, n_basis=40, discretize=b, random_state=0).fit(X, y)
    np.testing.assert_array_equal(auto.predict(X[:20]), same.predict(X[:20]))
    assert auto.n_cells_ <= b * b
    # a grid so fine that every point has its own cell is the ordinary fit
    fine = ThinPlateSplineRegressor(1e-4, n_basis=40, discretize=10**6, random_state=0)
    fine.fit(X, y)
    assert fine.n_cells_ == 2000
    ref = ThinPlateSplineRegressor(1e-4, n_basis=40, centers=fine.centers_).fit(X, y)
    assert_rel(fine.predict(X[:20]), ref.predict(X[:20]), 1e-8)
    # refitting without discretize removes n_cells_
    assert not hasattr(fine.set_params(discretize=None).fit(X, y), "n_cells_")


def test_discretize_bad_input():
    from sklearn.utils._param_validation import InvalidParameterError

    X, y = data(500)
    for bad in (0, -3, 2.5, True, "fine"):
        with pytest.raises(InvalidParameterError, match="discretize"):
            ThinPlateSplineRegressor(n_basis=20, discretize=bad).fit(X, y)
        with pytest.raises(InvalidParameterError, match="discretize"):
            ThinPlateSplineCV(criterion="gcv", n_basis=20, discretize=bad).fit(X, y)
    with pytest.raises(ValueError, match="set n_basis=k"):
        ThinPlateSplineRegressor(discretize=10).fit(X, y)
    with pytest.raises(ValueError, match="set n_basis=k"):
        ThinPlateSplineCV(criterion="gcv", discretize=10).fit(X, y)
    for criterion in ("bootstrap_loo", "632plus", "split_mean"):
        with pytest.raises(ValueError, match="needs the rows themselves"):
            ThinPlateSplineCV(criterion=criterion, n_basis=20, discretize=10).fit(X, y)
    with pytest.raises(ValueError, match="partial_fit does not support discretize"):
        ThinPlateSplineRegressor(n_basis=20, discretize=10).partial_fit(X, y)
    with pytest.raises(ValueError, match="partial_fit does not support discretize"):
        ThinPlateSplineCV(criterion="gcv", n_basis=20, discretize=10).partial_fit(X, y)
    # one bin: every point in one cell, which cannot determine the polynomial
    with pytest.raises(ValueError, match="polynomial|distinct"):
        ThinPlateSplineRegressor(n_basis=20, discretize=1).fit(X, y)


def test_discretize_with_given_centers_and_one_dimension():
    X, y = data(1200, seed=9)
    C = X[:50]
    binned = ThinPlateSplineRegressor(1e-4, centers=C, n_basis=30, discretize=15).fit(X, y)
    Xr, _ = replaced_by_sites(X, np.ones(1200), 15)
    ref = ThinPlateSplineRegressor(1e-4, centers=C, n_basis=30).fit(Xr, y)
    assert_rel(binned.predict(X[:40]), ref.predict(X[:40]), 1e-8)
    np.testing.assert_array_equal(binned.centers_, ref.centers_)  # the given centres
    x1 = X[:, :1]
    one = ThinPlateSplineRegressor(1e-5, n_basis=12, discretize=40, random_state=0).fit(x1, y)
    assert one.n_cells_ == 40
    x1r, _ = replaced_by_sites(x1, np.ones(1200), 40)
    ref1 = ThinPlateSplineRegressor(1e-5, centers=one.centers_, n_basis=12).fit(x1r, y)
    assert_rel(one.predict(x1[:40]), ref1.predict(x1[:40]), 1e-8)


@pytest.mark.parametrize("discretize", [None, 20])
def test_huge_span_is_the_fit_of_the_rescaled_data(discretize):
    # coordinates spanning 1e200: scale**2 overflows a Python float, and used
    # to raise a bare OverflowError; the fit is scale-equivariant (rho = 0)
    X, y = data(800, seed=9)
    Q = np.random.default_rng(1).uniform(size=(20, 2))
    kw = dict(n_basis=30, random_state=0, discretize=discretize)
    big = ThinPlateSplineRegressor(0.0, **kw).fit(X * 1e200, y)
    ref = ThinPlateSplineRegressor(0.0, **kw).fit(X, y)
    assert_rel(big.predict(Q * 1e200), ref.predict(Q), 1e-8)
    assert np.all(np.isfinite(big.rbf_coef_)) and np.all(np.isfinite(big.poly_coef_))
    # a span whose coefficients overflow in the units of X: the exact path's clear error
    with pytest.raises(ValueError, match="span .* rescale X"):
        ThinPlateSplineRegressor(0.0, **kw).fit(X * 1e-160, y)


@pytest.mark.parametrize("n_basis", [None, 30])
@pytest.mark.parametrize("span", [1e200, 1e-200])
def test_cv_default_grid_not_representable_is_a_clear_error(n_basis, span):
    # rho scales as span**2: at such spans the default grid overflows (every
    # rho inf: the refit was the bare polynomial) or underflows to 0
    X, y = data(300, seed=2)
    with pytest.raises(ValueError, match="default rho grid .* rescale X, or pass rhos"):
        ThinPlateSplineCV(criterion="gcv", n_basis=n_basis).fit(X * span, y)


@pytest.mark.parametrize("discretize", [None, "auto"])
def test_cv_fit_and_predict_same_bits_for_every_thread_count(discretize):
    # 8,000 rows and 6,000 queries: several design chunks and query chunks,
    # fixed by the rows; one thread (BLAS limited to one) and the default
    # threads give the same bits
    from threadpoolctl import threadpool_limits

    X, y = make_franke(8000, noise=0.05, random_state=3)
    Q = np.random.default_rng(4).uniform(size=(6000, 2))

    def run():
        cv = ThinPlateSplineCV(
            n_basis=40, criterion="gcv", random_state=0, discretize=discretize
        ).fit(X, y)
        return cv.cv_results_["gcv"], cv.predict(Q)

    with threadpool_limits(limits=1):
        ref = run()
    for got, want in zip(run(), ref, strict=True):
        np.testing.assert_array_equal(got, want)
