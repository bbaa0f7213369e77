"""ThinPlateSplineCV and BootstrapLOOSearchCV as one family (issues 10 and 11).

Same splits, same signatures and errors; n_jobs as in scikit-learn; feature
names kept; bootstrap sets too small for the polynomial redrawn; unclear
messages made clear.
"""

import warnings

import numpy as np
import pytest
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.linear_model import Ridge

import skrbf.model_selection._search as search_module
from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf._core._bootstrap import draw_bootstrap
from skrbf._core._multi import make_problem, many_path_errors
from skrbf._core._path import draw_determined_bootstrap
from skrbf.datasets import make_franke
from skrbf.model_selection import BootstrapLOOSearchCV, BootstrapLOOSplitter, bootstrap_loo_error

pytestmark = pytest.mark.filterwarnings("ignore:.*points were in every bootstrap set:UserWarning")

RHOS = [0.0, 1e-4, 1e-2, 1.0]


def data(n=40, seed=0):
    return make_franke(n, noise=0.1, random_state=seed)


# ------------------------------------------------------------ signatures
def test_search_sample_weight_equals_cv_and_general_path(monkeypatch):
    X, y = data(35, seed=1)
    w = np.random.default_rng(1).uniform(0.5, 2.0, size=35)
    w[3] = 0.0
    kw = {"n_bootstraps": 6, "random_state": 3}
    fast = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), {"rho": RHOS}, **kw)
    fast.fit(X, y, sample_weight=w)
    cv = ThinPlateSplineCV(RHOS, scale_rho_by_size=False, loss="absolute", **kw)
    cv.fit(X, y, sample_weight=w)
    monkeypatch.setattr(search_module, "_try_fast_path", lambda *a, **k: None)
    general = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), {"rho": RHOS}, **kw)
    general.fit(X, y, sample_weight=w)
    assert fast.fast_path_ and not general.fast_path_
    # (rho = 0 interpolates every kept point, the zero-weight one being removed:
    # its training error is rounding, 1e-14 of y's unit, hence the atol)
    for key in ("training_error", "bootstrap_loo_error", "error_632plus", "split_mean_error"):
        for other in (general, cv):
            np.testing.assert_allclose(
                fast.cv_results_[key], other.cv_results_[key], rtol=1e-9, atol=1e-12
            )
    unweighted = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), {"rho": RHOS}, **kw).fit(X, y)
    assert not np.allclose(
        unweighted.cv_results_["training_error"][1:], fast.cv_results_["training_error"][1:]
    )
    ref = ThinPlateSplineRegressor(rho=fast.best_params_["rho"]).fit(X, y, sample_weight=w)
    np.testing.assert_allclose(fast.predict(X), ref.predict(X), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(
    "params",
    [
        {"n_basis": 10, "random_state": 0},
        {"centers": "grid"},
        {"n_basis": 12, "discretize": 8, "random_state": 0},
    ],
    ids=["n_basis", "centers", "discretize"],
)
def test_rank_reduced_regressor_is_searched_as_itself(params, monkeypatch):
    # The exact rho path does not apply to a rank-reduced or binned model: its
    # errors are those of refitting the model itself (the general path).
    X, y = make_franke(120, noise=0.05, random_state=0)
    if params.get("centers") == "grid":
        g = np.linspace(0.05, 0.95, 4)
        params = {"centers": np.column_stack([a.ravel() for a in np.meshgrid(g, g)])}
    grid = {"rho": [1e-4, 1e-2, 1.0]}
    kw = {"n_bootstraps": 4, "random_state": 0}
    search = BootstrapLOOSearchCV(ThinPlateSplineRegressor(**params), grid, **kw).fit(X, y)
    monkeypatch.setattr(search_module, "_try_fast_path", lambda *a, **k: None)
    general = BootstrapLOOSearchCV(ThinPlateSplineRegressor(**params), grid, **kw).fit(X, y)
    assert not search.fast_path_
    for key in ("training_error", "bootstrap_loo_error", "error_632plus", "split_mean_error"):
        np.testing.assert_allclose(search.cv_results_[key], general.cv_results_[key], rtol=1e-12)
    exact = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, **kw).fit(X, y)
    assert not np.allclose(
        exact.cv_results_["training_error"], search.cv_results_["training_error"]
    )
    best = ThinPlateSplineRegressor(**params, rho=search.best_params_["rho"]).fit(X, y)
    np.testing.assert_array_equal(search.predict(X), best.predict(X))


@pytest.mark.parametrize(
    "make",
    [
        lambda: ThinPlateSplineCV(RHOS, n_bootstraps=3, refit=False, random_state=0),
        lambda: BootstrapLOOSearchCV(
            ThinPlateSplineRegressor(), {"rho": RHOS}, n_bootstraps=3, refit=False
        ),
    ],
)
def test_refit_false_predict_raises_the_same_error_on_both(make):
    X, y = data(30)
    est = make()
    for fitted in (False, True):
        if fitted:
            est.fit(X, y)
        with pytest.raises(AttributeError, match="has no attribute 'predict'") as info:
            est.predict(X)
        assert "initialized with `refit=False`" in str(info.value.__cause__)
        assert not hasattr(est, "predict")


def test_criterion_names_agree_and_the_search_documents_why_it_has_fewer():
    cv = ThinPlateSplineCV._parameter_constraints["criterion"][0].options
    search = BootstrapLOOSearchCV._parameter_constraints["criterion"][0].options
    from skrbf._core._rho_cv import CRITERIA

    assert search < cv
    closed_form = {n for n, c in CRITERIA.items() if c.role == "select" and c.source == "path"}
    assert cv - search == closed_form
    assert {"loo", "gcv"} <= closed_form
    doc = " ".join(BootstrapLOOSearchCV.__doc__.split())
    assert "hat matrix" in doc  # the reason, stated where a user looks
    for name in closed_form:
        assert f'``"{name}"``' in doc


def test_rho_scaling_difference_is_documented_and_recorded():
    for doc in (ThinPlateSplineCV.__doc__, BootstrapLOOSearchCV.__doc__):
        assert "scale_rho_by_size" in doc
    X, y = data(30)
    splits = list(BootstrapLOOSplitter(5, random_state=0, polynomial_degree=1).split(X))
    cv = ThinPlateSplineCV(RHOS, cv=splits).fit(X, y)
    # the search is the paper's Eq. 7: absolute loss, unscaled rho
    plain = ThinPlateSplineCV(RHOS, cv=splits, scale_rho_by_size=False, loss="absolute").fit(X, y)
    search = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), {"rho": RHOS}, cv=splits).fit(X, y)
    assert cv.cv_results_["rho_scaled_by_size"].all()
    assert not plain.cv_results_["rho_scaled_by_size"].any()
    np.testing.assert_allclose(
        search.cv_results_["bootstrap_loo_error"], plain.cv_results_["bootstrap_loo_error"]
    )


# ---------------------------------------------------------------- n_jobs
def _record_backend():
    from joblib import register_parallel_backend
    from joblib._parallel_backends import SequentialBackend

    calls = []

    class Recording(SequentialBackend):
        def configure(self, n_jobs=1, parallel=None, **kwargs):
            calls.append(n_jobs)
            return super().configure(n_jobs=n_jobs, parallel=parallel, **kwargs)

    register_parallel_backend("skrbf_recording", Recording)
    return calls


@pytest.mark.parametrize(
    "run",
    [
        lambda X, y, **kw: ThinPlateSplineCV(RHOS, n_bootstraps=4, random_state=0, **kw).fit(X, y),
        lambda X, y, **kw: BootstrapLOOSearchCV(
            ThinPlateSplineRegressor(), {"rho": RHOS}, n_bootstraps=4, random_state=0, **kw
        ).fit(X, y),
        lambda X, y, **kw: bootstrap_loo_error(
            Ridge(), X, y, cv=BootstrapLOOSplitter(4, random_state=0), **kw
        ),
    ],
)
def test_n_jobs_none_follows_parallel_config(run):
    import joblib

    X, y = data(30)
    calls = _record_backend()
    with joblib.parallel_config(backend="skrbf_recording", n_jobs=3):
        inside = run(X, y)
    assert calls and all(c == 3 for c in calls)  # None took the context's value
    calls.clear()
    with joblib.parallel_config(backend="skrbf_recording", n_jobs=3):
        run(X, y, n_jobs=1)
    assert calls and all(c == 1 for c in calls)  # an explicit n_jobs wins
    outside = run(X, y)  # no context: one worker, the same result
    if isinstance(inside, float):
        assert inside == outside
    else:
        np.testing.assert_array_equal(
            inside.cv_results_["bootstrap_loo_error"], outside.cv_results_["bootstrap_loo_error"]
        )


class _ThreadsSeen(RegressorMixin, BaseEstimator):
    """Ridge that records the BLAS thread count it is fitted under."""

    seen = []

    def fit(self, X, y):
        from threadpoolctl import threadpool_info

        blas = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
        type(self).seen.append(max(blas) if blas else None)
        self.model_ = Ridge().fit(X, y)
        return self

    def predict(self, X):
        return self.model_.predict(X)


def test_user_estimators_fit_with_the_callers_blas_threads():
    threadpoolctl = pytest.importorskip("threadpoolctl")
    X, y = data(30)
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        expected = [
            i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"
        ]
        if not expected or max(expected) < 2:
            pytest.skip("BLAS has a single thread here")
        _ThreadsSeen.seen = []
        bootstrap_loo_error(
            _ThreadsSeen(), X, y, cv=BootstrapLOOSplitter(3, random_state=0), n_jobs=1
        )
    assert _ThreadsSeen.seen == [2, 2, 2]  # skrbf did not limit them to one


# --------------------------------------------------------- feature names
@pytest.mark.parametrize(
    "make",
    [
        lambda: ThinPlateSplineCV(RHOS, n_bootstraps=4, random_state=0),
        lambda: BootstrapLOOSearchCV(
            ThinPlateSplineRegressor(), {"rho": RHOS}, n_bootstraps=4, random_state=0
        ),
        lambda: BootstrapLOOSearchCV(
            ThinPlateSplineRegressor(), {"rho": RHOS, "degree": [1]}, n_bootstraps=4
        ),
    ],
)
def test_dataframe_feature_names_are_kept_and_checked(make):
    pd = pytest.importorskip("pandas")
    X, y = data(40)
    df = pd.DataFrame(X, columns=["east", "north"])
    est = make().fit(df, y)
    assert list(est.feature_names_in_) == ["east", "north"]
    assert list(est.best_estimator_.feature_names_in_) == ["east", "north"]
    assert est.n_features_in_ == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no wrong "feature names" warning
        pred = est.predict(df)
    plain = ThinPlateSplineRegressor(rho=est.best_estimator_.rho).fit(X, y).predict(X)
    np.testing.assert_allclose(pred, plain, rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="feature names"):
        est.predict(df[["north", "east"]])  # swapped columns
    with pytest.raises(ValueError, match="feature names"):
        est.predict(df.rename(columns={"east": "x"}))


# ------------------------------------- bootstrap sets too small to fit
def test_bootstrap_sets_that_cannot_fit_the_polynomial_are_redrawn():
    X, y = data(9, seed=4)  # degree 2 in 2-D needs 6 distinct points
    rng_splits = list(BootstrapLOOSplitter(40, random_state=0).split(X))
    assert min(t.size for t, _ in rng_splits) < 6  # plain draws would fail
    cv = ThinPlateSplineCV(RHOS, degree=2, n_bootstraps=40, random_state=0).fit(X, y)
    assert np.all(np.isfinite(cv.cv_results_["bootstrap_loo_error"]))
    search = BootstrapLOOSearchCV(
        ThinPlateSplineRegressor(degree=2), {"rho": RHOS}, n_bootstraps=40, random_state=0
    ).fit(X, y)
    general = BootstrapLOOSearchCV(
        ThinPlateSplineRegressor(), {"rho": RHOS, "degree": [1, 2]}, n_bootstraps=40
    ).fit(X, y)
    assert search.fast_path_ and not general.fast_path_
    # the same deterministic redraws in the CV, the search and the splitter
    splits = list(BootstrapLOOSplitter(40, random_state=0, polynomial_degree=2).split(X))
    assert min(t.size for t, _ in splits) >= 6
    same = ThinPlateSplineCV(RHOS, degree=2, cv=splits, scale_rho_by_size=True).fit(X, y)
    np.testing.assert_array_equal(
        same.cv_results_["bootstrap_loo_error"], cv.cv_results_["bootstrap_loo_error"]
    )
    np.testing.assert_allclose(
        search.cv_results_["bootstrap_loo_error"],
        ThinPlateSplineCV(RHOS, degree=2, cv=splits, scale_rho_by_size=False, loss="absolute")
        .fit(X, y)
        .cv_results_["bootstrap_loo_error"],
        rtol=1e-10,
    )
    # sets that needed no redraw are the plain draws
    np.testing.assert_array_equal(splits[0][0], rng_splits[0][0])


def test_engine_draws_for_small_neighbourhoods_fit_degree_2():
    rng = np.random.default_rng(5)
    problems = []
    for _ in range(6):
        P = rng.uniform(size=(10, 2))
        problems.append(make_problem(P, np.sin(P.sum(axis=1)), 2)[0])
    state = np.random.RandomState(0)
    splits = [draw_determined_bootstrap(d, 30, state) for d in problems]
    res = many_path_errors(problems, np.array([0.0, 1e-3, 1e-1]), splits=splits)
    assert np.all(np.isfinite(res["bootstrap_loo_error"]))
    plain = [draw_bootstrap(10, 30, np.random.RandomState(0)) for _ in problems]
    with pytest.raises(ValueError, match="split"):
        many_path_errors(problems, np.array([0.0, 1e-3]), splits=plain)


def test_impossible_bootstrap_sets_get_a_clear_error():
    X, y = data(3)  # degree 1 in 2-D: 3 terms, no point could be left out
    with pytest.raises(ValueError, match="leaving a point out of the bag"):
        ThinPlateSplineCV(RHOS, n_bootstraps=3, random_state=0).fit(X, y)
    with pytest.raises(ValueError, match="leaving a point out of the bag"):
        BootstrapLOOSearchCV(ThinPlateSplineRegressor(), {"rho": RHOS}, n_bootstraps=3).fit(X, y)


def test_user_cv_that_cannot_fit_the_polynomial_names_the_split():
    X, y = data(4, seed=2)
    bad = [(np.array([0, 1, 2]), np.array([3])), (np.array([0, 1]), np.array([2, 3]))]
    with pytest.raises(ValueError, match="split 1 trains on 2 distinct points") as info:
        ThinPlateSplineCV(RHOS, cv=bad).fit(X, y)
    assert "degree=1" not in str(info.value)  # degree already is 1
    X2, y2 = data(12, seed=2)
    bad2 = [(np.arange(4), np.arange(4, 12))]
    with pytest.raises(ValueError, match="split 0 trains on 4 distinct points") as info:
        ThinPlateSplineCV(RHOS, degree=2, cv=bad2).fit(X2, y2)
    assert "degree=1" in str(info.value)


def test_four_points_degree_1_default_cv_works():
    X, y = data(4, seed=7)
    cv = ThinPlateSplineCV(RHOS, n_bootstraps=20, random_state=0).fit(X, y)
    assert np.isfinite(cv.best_error_)


# ---------------------------------------------------------- messages
@pytest.mark.parametrize(
    "run",
    [
        lambda X, y, cv: ThinPlateSplineCV(RHOS, cv=cv).fit(X, y),
        lambda X, y, cv: BootstrapLOOSearchCV(ThinPlateSplineRegressor(), {"rho": RHOS}, cv=cv).fit(
            X, y
        ),
        lambda X, y, cv: bootstrap_loo_error(Ridge(), X, y, cv=cv),
    ],
)
def test_overlapping_train_and_test_indices_are_rejected(run):
    X, y = data(20)
    cv = [(np.arange(15), np.arange(10, 20))]
    with pytest.raises(ValueError, match="split 0 has 5 indices in both its training and"):
        run(X, y, cv)


def test_empty_param_grid_is_a_clear_error():
    X, y = data(20)
    with pytest.raises(ValueError, match="param_grid has no candidates"):
        BootstrapLOOSearchCV(ThinPlateSplineRegressor(), []).fit(X, y)


def _zero_weight_data():
    rng = np.random.default_rng(0)
    X = rng.uniform(size=(60, 2))
    y = np.sin(3 * X[:, 0]) + X[:, 1] + 0.05 * rng.normal(size=60)
    w = rng.uniform(0.5, 2.0, size=60)
    keep = np.ones(60, dtype=bool)
    keep[[0, 7, 30]] = False
    yb = y.copy()
    yb[~keep] = 100.0  # a zero weight removes the sample: its value must not matter
    w[~keep] = 0.0
    return X, yb, w, keep


@pytest.mark.parametrize("grid", [{"rho": RHOS}, {"rho": RHOS[1:3], "degree": [1, 2]}])
@pytest.mark.filterwarnings("ignore:.*in every bootstrap set:UserWarning")
def test_search_zero_weight_removes_the_sample(grid):
    X, y, w, keep = _zero_weight_data()
    kw = {"n_bootstraps": 6, "random_state": 3}
    a = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, **kw).fit(X, y, sample_weight=w)
    b = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, **kw)
    b.fit(X[keep], y[keep], sample_weight=w[keep])
    assert a.fast_path_ == b.fast_path_ == ("degree" not in grid)
    for key in ("training_error", "bootstrap_loo_error", "error_632plus", "split_mean_error"):
        np.testing.assert_array_equal(a.cv_results_[key], b.cv_results_[key])
    assert a.best_params_ == b.best_params_
    np.testing.assert_array_equal(a.predict(X), b.predict(X))
    np.testing.assert_array_equal(a.point_counts_[keep], b.point_counts_)
    np.testing.assert_array_equal(a.point_errors_[keep], b.point_errors_)
    assert (a.point_counts_[~keep] == 0).all() and np.isnan(a.point_errors_[~keep]).all()


def test_search_zero_weight_restricts_given_splits():
    X, y, w, keep = _zero_weight_data()
    rng = np.random.default_rng(1)
    splits = []
    for _ in range(4):
        train = np.unique(rng.integers(0, 60, size=60))
        splits.append((train, np.setdiff1d(np.arange(60), train)))
    renumber = np.cumsum(keep) - 1
    kept_splits = [(renumber[tr[keep[tr]]], renumber[te[keep[te]]]) for tr, te in splits]
    grid = {"rho": RHOS}
    a = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, cv=splits).fit(X, y, sample_weight=w)
    b = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, cv=kept_splits)
    b.fit(X[keep], y[keep], sample_weight=w[keep])
    for key in ("bootstrap_loo_error", "split_mean_error"):
        np.testing.assert_array_equal(a.cv_results_[key], b.cv_results_[key])
    # a split whose test samples all have zero weight is refused, named
    test = np.flatnonzero(~keep)
    bad = [*splits, (np.setdiff1d(np.arange(60), test), test)]
    search = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, cv=bad)
    with pytest.raises(ValueError, match="cv: split 4 has no test sample with positive weight"):
        search.fit(X, y, sample_weight=w)
