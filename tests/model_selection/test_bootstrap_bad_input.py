"""Bad input: each a ValueError whose message names the offending parameter."""

import numpy as np
import pytest
from _bootstrap_reference import make_data, reference_draws
from sklearn.linear_model import Ridge
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf.model_selection import (
    BootstrapLOOSearchCV,
    BootstrapLOOSplitter,
    bootstrap_loo_error,
    training_error,
)

BAD_N_BOOTSTRAPS = [0, -1, 2.5, "10", 3.0, None]


@pytest.fixture(scope="module")
def data():
    return make_data(30, seed=31)


def _splits_with_an_empty_test_set():
    splits, _ = reference_draws(30, 5, 0)
    splits[2] = (list(range(30)), [])
    return splits


class _EmptyTestSplitter:
    """A splitter whose second split tests nothing."""

    def split(self, X, y=None, groups=None):
        n = len(X)
        yield np.arange(n // 2), np.arange(n // 2, n)
        yield np.arange(n), np.array([], dtype=int)

    def get_n_splits(self, X=None, y=None, groups=None):
        return 2


@pytest.mark.parametrize("bad", BAD_N_BOOTSTRAPS)
def test_splitter_bad_n_bootstraps(bad):
    with pytest.raises(ValueError, match="n_bootstraps"):
        BootstrapLOOSplitter(n_bootstraps=bad)


@pytest.mark.parametrize("bad", BAD_N_BOOTSTRAPS)
def test_search_bad_n_bootstraps(bad, data):
    X, y = data
    search = BootstrapLOOSearchCV(Ridge(), {"alpha": [1.0]}, n_bootstraps=bad)
    with pytest.raises(ValueError, match="n_bootstraps"):
        search.fit(X, y)
    assert not hasattr(search, "cv_results_")


@pytest.mark.parametrize("cv", [_splits_with_an_empty_test_set, _EmptyTestSplitter])
def test_bootstrap_loo_error_empty_test_set(cv, data):
    X, y = data
    with pytest.raises(ValueError, match=r"cv.*empty test set"):
        bootstrap_loo_error(Ridge(), X, y, cv=cv())


@pytest.mark.parametrize("cv", [_splits_with_an_empty_test_set, _EmptyTestSplitter])
def test_search_empty_test_set(cv, data):
    X, y = data
    with pytest.raises(ValueError, match=r"cv.*empty test set"):
        BootstrapLOOSearchCV(Ridge(), {"alpha": [1.0, 2.0]}, cv=cv()).fit(X, y)


def test_empty_training_set_and_bad_indices(data):
    X, y = data
    with pytest.raises(ValueError, match=r"cv.*empty training set"):
        bootstrap_loo_error(Ridge(), X, y, cv=[([], list(range(30)))])
    with pytest.raises(ValueError, match=r"cv.*indices"):
        bootstrap_loo_error(Ridge(), X, y, cv=[(list(range(29)), [29, 30])])
    with pytest.raises(ValueError, match=r"cv.*indices"):
        bootstrap_loo_error(Ridge(), X, y, cv=[([0.5, 1.5, 2.5], [3, 4])])
    with pytest.raises(ValueError, match="cv"):
        bootstrap_loo_error(Ridge(), X, y, cv=[])
    with pytest.raises(ValueError, match="cv"):
        bootstrap_loo_error(Ridge(), X, y, cv=[(1, 2, 3)])
    with pytest.raises(ValueError, match="cv"):
        BootstrapLOOSearchCV(Ridge(), {"alpha": [1.0]}, cv=[]).fit(X, y)


@pytest.mark.parametrize("cv", [5, "five", 1])
def test_cv_that_is_not_splits(cv, data):
    X, y = data
    with pytest.raises(ValueError, match="cv"):
        bootstrap_loo_error(Ridge(), X, y, cv=cv)
    with pytest.raises(ValueError, match="cv"):
        BootstrapLOOSearchCV(Ridge(), {"alpha": [1.0]}, cv=cv).fit(X, y)


def test_param_grid_unknown_parameter(data):
    X, y = data
    with pytest.raises(ValueError, match=r"param_grid.*'not_a_param'"):
        BootstrapLOOSearchCV(ThinPlateSplineRegressor(), {"not_a_param": [1]}).fit(X, y)
    # in a list of grids, the second naming the bad key
    with pytest.raises(ValueError, match=r"param_grid.*'smoothing'"):
        BootstrapLOOSearchCV(
            ThinPlateSplineRegressor(), [{"rho": [0.1]}, {"smoothing": [0.1]}]
        ).fit(X, y)
    pipe = Pipeline([("scale", StandardScaler()), ("tps", ThinPlateSplineRegressor())])
    with pytest.raises(ValueError, match=r"param_grid.*'tps__rhoo'"):
        BootstrapLOOSearchCV(pipe, {"tps__rhoo": [0.1]}).fit(X, y)


def test_bad_criterion(data):
    X, y = data
    for bad in ["oob", "bootstrap_loo_error", None, 632]:
        with pytest.raises(ValueError, match="criterion"):
            BootstrapLOOSearchCV(Ridge(), {"alpha": [1.0]}, criterion=bad).fit(X, y)


@pytest.mark.parametrize("bad", ["mae", "Absolute", 2, None])
def test_bad_loss(bad, data):
    X, y = data
    with pytest.raises(ValueError, match="loss"):
        bootstrap_loo_error(Ridge(), X, y, cv=BootstrapLOOSplitter(5, random_state=0), loss=bad)
    with pytest.raises(ValueError, match="loss"):
        BootstrapLOOSearchCV(Ridge(), {"alpha": [1.0]}, n_bootstraps=5, loss=bad).fit(X, y)
    with pytest.raises(ValueError, match="loss"):
        training_error(Ridge(), X, y, loss=bad)


def test_callable_loss_with_wrong_output_shape(data):
    X, y = data
    with pytest.raises(ValueError, match="loss"):
        bootstrap_loo_error(
            Ridge(), X, y, cv=BootstrapLOOSplitter(5, random_state=0), loss=lambda a, b: 1.0
        )


def test_y_none(data):
    X, _ = data
    with pytest.raises(ValueError, match=r"\by\b"):
        bootstrap_loo_error(Ridge(), X, None, cv=BootstrapLOOSplitter(5, random_state=0))
    with pytest.raises(ValueError, match=r"\by\b"):
        training_error(Ridge(), X, None)
    with pytest.raises(ValueError, match=r"\by\b"):
        BootstrapLOOSearchCV(Ridge(), {"alpha": [1.0]}, n_bootstraps=5).fit(X, None)


def test_inconsistent_lengths(data):
    X, y = data
    with pytest.raises(ValueError, match="inconsistent numbers of samples"):
        bootstrap_loo_error(Ridge(), X, y[:-1], cv=BootstrapLOOSplitter(5, random_state=0))


def test_one_sample(data):
    X, y = data
    with pytest.raises(ValueError, match="2 samples"):
        bootstrap_loo_error(Ridge(), X[:1], y[:1], cv=BootstrapLOOSplitter(5, random_state=0))
    with pytest.raises(ValueError, match="2 samples"):
        BootstrapLOOSearchCV(Ridge(), {"alpha": [1.0]}, n_bootstraps=5).fit(X[:1], y[:1])


def test_bad_estimator_and_n_jobs(data):
    X, y = data
    with pytest.raises(ValueError, match="estimator"):
        bootstrap_loo_error(object(), X, y)
    with pytest.raises(ValueError, match="n_jobs"):
        bootstrap_loo_error(Ridge(), X, y, n_jobs=1.5)
    with pytest.raises(ValueError, match="estimator"):
        BootstrapLOOSearchCV(object(), {"alpha": [1.0]}).fit(X, y)


BAD_SAMPLE_WEIGHTS = {
    "all zero": lambda n: np.zeros(n),
    "negative": lambda n: np.r_[-1.0, np.ones(n - 1)],
    "NaN": lambda n: np.r_[np.nan, np.ones(n - 1)],
    "infinite": lambda n: np.r_[np.inf, np.ones(n - 1)],
    "too short": lambda n: np.ones(n - 1),
    "2-D": lambda n: np.ones((n, 2)),
}

SEARCHES = {
    "fast path": lambda: BootstrapLOOSearchCV(
        ThinPlateSplineRegressor(), {"rho": [0.0, 0.1]}, n_bootstraps=4, random_state=0
    ),
    "general path": lambda: BootstrapLOOSearchCV(
        ThinPlateSplineRegressor(), {"rho": [0.1], "degree": [1]}, n_bootstraps=4, random_state=0
    ),
    "other estimator": lambda: BootstrapLOOSearchCV(
        Ridge(), {"alpha": [1.0]}, n_bootstraps=4, random_state=0
    ),
}


@pytest.mark.parametrize("search", SEARCHES.values(), ids=SEARCHES.keys())
@pytest.mark.parametrize("weight", BAD_SAMPLE_WEIGHTS.values(), ids=BAD_SAMPLE_WEIGHTS.keys())
def test_search_bad_sample_weight_message_as_tps_cv(weight, search, data):
    """The search rejects bad ``sample_weight`` with ThinPlateSplineCV's message."""
    X, y = data
    w = weight(len(y))
    with pytest.raises(ValueError) as cv_error:
        ThinPlateSplineCV(rhos=[0.0, 0.1], n_bootstraps=4, random_state=0).fit(
            X, y, sample_weight=w
        )
    est = search()
    with pytest.raises(ValueError) as search_error:
        est.fit(X, y, sample_weight=w)
    assert str(search_error.value) == str(cv_error.value)
    assert "sample_weight" in str(cv_error.value) or "Sample weights" in str(cv_error.value)
    assert not hasattr(est, "cv_results_")
