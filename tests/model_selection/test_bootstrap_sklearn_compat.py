"""BootstrapLOOSplitter plugged unchanged into scikit-learn's CV tools.

Every score is recomputed by hand over the very same splits.
"""

import numpy as np
import pytest
from _bootstrap_reference import make_data
from scipy.stats import loguniform
from sklearn.base import clone
from sklearn.metrics import mean_absolute_error
from sklearn.model_selection import (
    GridSearchCV,
    RandomizedSearchCV,
    cross_val_score,
    cross_validate,
    validation_curve,
)
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.utils.estimator_checks import parametrize_with_checks

from skrbf import ThinPlateSplineRegressor
from skrbf.model_selection import BootstrapLOOSearchCV, BootstrapLOOSplitter

B = 12
SCORING = "neg_mean_absolute_error"


@pytest.fixture(scope="module")
def data():
    return make_data(40, seed=3)


def _hand_scores(estimator, X, y, splits):
    """-MAE on each split's test set of a fresh fit on its training set."""
    out = []
    for train, test in splits:
        est = clone(estimator).fit(X[train], y[train])
        out.append(-mean_absolute_error(y[test], est.predict(X[test])))
    return np.array(out)


def test_cross_val_score(data):
    X, y = data
    cv = BootstrapLOOSplitter(B, random_state=0)
    est = ThinPlateSplineRegressor(rho=1e-2)
    scores = cross_val_score(est, X, y, cv=cv, scoring=SCORING)
    assert scores.shape == (B,)
    np.testing.assert_allclose(scores, _hand_scores(est, X, y, list(cv.split(X))), rtol=1e-10)


def test_cross_validate_uses_the_splitters_indices(data):
    X, y = data
    cv = BootstrapLOOSplitter(B, random_state=1)
    est = ThinPlateSplineRegressor(rho=1e-3)
    res = cross_validate(
        est, X, y, cv=cv, scoring=SCORING, return_train_score=True, return_indices=True
    )
    splits = list(cv.split(X))
    assert res["test_score"].shape == (B,)
    assert res["train_score"].shape == (B,)
    assert len(res["indices"]["train"]) == B
    for k, (train, test) in enumerate(splits):
        np.testing.assert_array_equal(res["indices"]["train"][k], train)
        np.testing.assert_array_equal(res["indices"]["test"][k], test)
    np.testing.assert_allclose(res["test_score"], _hand_scores(est, X, y, splits), rtol=1e-10)
    # training score on the unique drawn points: better than the OOB score
    assert np.mean(res["train_score"]) > np.mean(res["test_score"])


def test_grid_search_mean_test_score_is_minus_hand_split_mean(data):
    X, y = data
    cv = BootstrapLOOSplitter(B, random_state=2)
    grid = {"rho": [1e-4, 1e-2, 1.0]}
    gs = GridSearchCV(ThinPlateSplineRegressor(), grid, cv=cv, scoring=SCORING).fit(X, y)
    assert gs.n_splits_ == B
    splits = list(cv.split(X))
    for c, params in enumerate(gs.cv_results_["params"]):
        hand = _hand_scores(ThinPlateSplineRegressor(**params), X, y, splits)
        for k in range(B):
            np.testing.assert_allclose(gs.cv_results_[f"split{k}_test_score"][c], hand[k])
        np.testing.assert_allclose(gs.cv_results_["mean_test_score"][c], hand.mean(), rtol=1e-10)
    assert f"split{B}_test_score" not in gs.cv_results_
    best = int(np.argmax(gs.cv_results_["mean_test_score"]))
    assert gs.best_params_ == gs.cv_results_["params"][best]


def test_grid_search_with_pipeline(data):
    X, y = data
    cv = BootstrapLOOSplitter(B, random_state=4)
    pipe = make_pipeline(StandardScaler(), ThinPlateSplineRegressor())
    grid = {"thinplatesplineregressor__rho": [1e-3, 1e-1]}
    gs = GridSearchCV(pipe, grid, cv=cv, scoring=SCORING).fit(X, y)
    assert gs.n_splits_ == B
    splits = list(cv.split(X))
    for c, params in enumerate(gs.cv_results_["params"]):
        hand = _hand_scores(clone(pipe).set_params(**params), X, y, splits)
        np.testing.assert_allclose(gs.cv_results_["mean_test_score"][c], hand.mean(), rtol=1e-10)


def test_randomized_search(data):
    X, y = data
    cv = BootstrapLOOSplitter(B, random_state=5)
    rs = RandomizedSearchCV(
        ThinPlateSplineRegressor(),
        {"rho": loguniform(1e-4, 1.0)},
        n_iter=3,
        cv=cv,
        scoring=SCORING,
        random_state=0,
    ).fit(X, y)
    assert rs.n_splits_ == B
    assert len(rs.cv_results_["params"]) == 3
    splits = list(cv.split(X))
    for c, params in enumerate(rs.cv_results_["params"]):
        assert 1e-4 <= params["rho"] <= 1.0
        hand = _hand_scores(ThinPlateSplineRegressor(**params), X, y, splits)
        np.testing.assert_allclose(rs.cv_results_["mean_test_score"][c], hand.mean(), rtol=1e-10)


def test_validation_curve(data):
    X, y = data
    cv = BootstrapLOOSplitter(B, random_state=6)
    rhos = [1e-4, 1e-2, 1.0]
    train_scores, test_scores = validation_curve(
        ThinPlateSplineRegressor(),
        X,
        y,
        param_name="rho",
        param_range=rhos,
        cv=cv,
        scoring=SCORING,
    )
    assert train_scores.shape == (len(rhos), B)
    assert test_scores.shape == (len(rhos), B)
    splits = list(cv.split(X))
    for r, rho in enumerate(rhos):
        hand = _hand_scores(ThinPlateSplineRegressor(rho=rho), X, y, splits)
        np.testing.assert_allclose(test_scores[r], hand, rtol=1e-10)
    # more smoothing, worse fit to the training points
    assert train_scores[0].mean() > train_scores[-1].mean()


# scikit-learn's estimator checks for the search itself (as scikit-learn runs
# them on its own searches). The one expected failure is mathematical.
SEARCH_EXPECTED_FAILED = {
    "check_sample_weight_equivalence_on_dense_data": (
        "15 samples (fewer after zero weights) in 30 features: no thin plate spline "
        "exists on the full data, which needs 31 affinely independent points"
    ),
}


@parametrize_with_checks(
    [
        BootstrapLOOSearchCV(
            ThinPlateSplineRegressor(), {"rho": [0.0, 0.1]}, n_bootstraps=5, random_state=0
        ),
        BootstrapLOOSearchCV(
            ThinPlateSplineRegressor(),
            {"rho": [0.0, 0.1], "degree": [1]},
            n_bootstraps=5,
            random_state=0,
        ),
    ],
    expected_failed_checks=lambda est: SEARCH_EXPECTED_FAILED,
)
def test_search_passes_sklearn_checks(estimator, check):
    check(estimator)
