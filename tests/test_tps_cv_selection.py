"""ThinPlateSplineCV(selection="1se"): the one-standard-error rule (issue 13)."""

import numpy as np
import pytest

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf.datasets import make_franke

RHOS = np.array([0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0])


def _naive_one_se(values, terms, rhos):
    """The rule written out: largest rho with value <= min + sd(terms at min) / sqrt(n)."""
    j = int(np.nanargmin(values))
    t = terms[:, j][np.isfinite(terms[:, j])]
    bound = values[j] + t.std(ddof=1) / np.sqrt(t.size)
    return max((r for r, v in zip(rhos, values, strict=True) if v <= bound), default=None)


def _naive_loo_losses(X, y, rhos, loss):
    """Per-point leave-one-out losses by refitting without each point."""
    out = np.empty((X.shape[0], rhos.size))
    for r, rho in enumerate(rhos):
        for i in range(X.shape[0]):
            keep = np.arange(X.shape[0]) != i
            est = ThinPlateSplineRegressor(rho=rho).fit(X[keep], y[keep])
            e = y[i] - est.predict(X[i : i + 1])[0]
            out[i, r] = e * e if loss == "squared" else abs(e)
    return out


@pytest.mark.parametrize("loss", ["absolute", "squared"])
def test_loo_one_se_equals_the_rule_on_naive_refits(loss):
    X, y = make_franke(30, noise=0.1, random_state=3)
    rhos = RHOS[1:]
    cv = ThinPlateSplineCV(rhos, criterion="loo", loss=loss, selection="1se").fit(X, y)
    terms = _naive_loo_losses(X, y, rhos, loss)
    np.testing.assert_allclose(terms.mean(axis=0), cv.cv_results_["loo_error"], rtol=1e-8)
    assert cv.rho_ == _naive_one_se(terms.mean(axis=0), terms, rhos)
    minimum = ThinPlateSplineCV(rhos, criterion="loo", loss=loss).fit(X, y)
    assert cv.rho_ > minimum.rho_  # on this data the rule moves off the minimum
    assert cv.best_index_ == int(np.flatnonzero(rhos == cv.rho_)[0])
    assert cv.best_estimator_.rho == cv.rho_


def test_bootstrap_one_se_uses_the_point_errors():
    X, y = make_franke(60, noise=0.1, random_state=0)
    kw = dict(n_bootstraps=20, random_state=1)
    rhos = np.r_[0.0, np.logspace(-5, 1, 13)]
    cv = ThinPlateSplineCV(rhos, selection="1se", **kw).fit(X, y)
    values = cv.cv_results_["bootstrap_loo_error"]
    assert cv.rho_ == _naive_one_se(values, cv.point_errors_, rhos)
    minimum = ThinPlateSplineCV(rhos, **kw).fit(X, y)
    assert minimum.rho_ < cv.rho_  # on this data the rule moves off the minimum
    # the same curve: only the reading of it differs
    np.testing.assert_array_equal(values, minimum.cv_results_["bootstrap_loo_error"])


def test_one_se_on_the_rank_reduced_path_with_bootstrap():
    X, y = make_franke(300, noise=0.05, random_state=0)
    kw = dict(n_basis=40, n_bootstraps=30, random_state=0)
    cv = ThinPlateSplineCV(selection="1se", **kw).fit(X, y)
    values = cv.cv_results_["bootstrap_loo_error"]
    assert cv.rho_ == _naive_one_se(values, cv.point_errors_, cv.rhos_)
    assert cv.rho_ > ThinPlateSplineCV(**kw).fit(X, y).rho_


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(criterion="gcv"), "per-point terms"),
        (dict(criterion="reml"), "per-point terms"),
        (dict(criterion="632plus"), "per-point terms"),
        (dict(criterion="loo", refine=True), "refine"),
        (dict(criterion="loo", n_basis=20), "rank-reduced"),
    ],
)
def test_one_se_bad_combinations_are_clear_errors(kwargs, match):
    X, y = make_franke(40, noise=0.1, random_state=0)
    with pytest.raises(ValueError, match=match):
        ThinPlateSplineCV(selection="1se", **kwargs).fit(X, y)


def test_selection_is_validated():
    X, y = make_franke(40, noise=0.1, random_state=0)
    with pytest.raises(ValueError, match="selection"):
        ThinPlateSplineCV(selection="largest").fit(X, y)
