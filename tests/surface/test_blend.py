"""LocalTPSSmoother(blend=True): every local fit evaluated at all of its
members, estimates combined with partition-of-unity weights, rho chosen by
the blended output's exact leave-one-out error (issue 12, first lever)."""

import warnings

import numpy as np
import pytest

from skrbf import ThinPlateSplineRegressor
from skrbf.exceptions import ConditioningWarning
from skrbf.surface import LocalTPSSmoother
from skrbf.surface._frames import local_rows


def _frames_data(sm):
    """The kept pass's neighborhoods' data in their frames ``(n, k, 3)`` and indices ``(n, k)``."""
    n = sm._row_of.size
    idx, local = local_rows(sm._pass.frames, sm._data_scaled, np.arange(n))
    return local, idx


def _height_field(n, *, noise, seed):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, size=(n, 2))
    clean = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0])])
    return clean, clean + rng.normal(scale=noise, size=clean.shape)


def _distance(p):
    return np.abs(p[:, 2] - 0.3 * np.sin(2 * p[:, 0]))


@pytest.fixture(scope="module")
def cloud():
    return _height_field(400, noise=0.03, seed=2)


def test_blend_reduces_error(cloud):
    _, noisy = cloud
    sm = LocalTPSSmoother(n_neighbors=20, blend=True, n_select=200, random_state=0).fit(noisy)
    assert _distance(sm.smoothed_points_).mean() < 0.6 * _distance(noisy).mean()
    assert sm.rho_.shape == (400,) and np.unique(sm.rho_).size == 1
    assert set(sm.selection_curves_) == set(sm.training_curves_) == {1, 2}
    for d in (1, 2):
        loo, train = sm.selection_curves_[d], sm.training_curves_[d]
        assert np.all(np.isfinite(loo)) and np.all(np.isfinite(train))
        # rho = 0 interpolates: the blended fit is the data
        assert train[0] < 1e-9
        assert np.all(np.diff(train) >= -1e-12)
    best = min((np.min(sm.selection_curves_[d]), d) for d in (1, 2))
    assert sm.pass_scores_[-1] == pytest.approx(best[0], rel=1e-12)
    assert sm.degree_[0] == best[1]


def test_blend_is_the_weighted_mean_of_independent_fits(cloud, naive_blend):
    _, noisy = cloud
    noisy = noisy[:150]
    rho, k = 0.3, 12
    sm = LocalTPSSmoother(
        n_neighbors=k, rhos=[rho], degree=1, blend=True, n_passes=1, random_state=0
    ).fit(noisy)
    np.testing.assert_allclose(sm.smoothed_points_, naive_blend(sm, noisy, rho), atol=1e-9)


def test_blend_with_duplicates(cloud):
    _, noisy = cloud
    X = np.vstack([noisy[:200], noisy[:20]])
    params = dict(n_neighbors=20, blend=True, n_select=100, n_passes=1, random_state=0)
    out = LocalTPSSmoother(**params).fit_transform(X)
    ref = LocalTPSSmoother(**params).fit_transform(noisy[:200])
    np.testing.assert_array_equal(out[:200], ref)
    np.testing.assert_array_equal(out[200:], out[:20])


@pytest.mark.parametrize(
    "params", [dict(selection="local"), dict(criterion="gcv"), dict(criterion="bootstrap_loo")]
)
def test_blend_needs_pooled_loo(cloud, params):
    with pytest.raises(ValueError, match="blend=True .* needs selection='pooled' and"):
        LocalTPSSmoother(n_neighbors=20, blend=True, **params).fit(cloud[1])


def test_blended_loo_criterion_against_refits(cloud):
    # the criterion: leave each evaluation point out of every fit it belongs
    # to, blend those fits' predictions of it, and measure the move
    _, noisy = cloud
    noisy = noisy[:80]
    rhos, k = np.array([0.1, 1.0]), 10
    sm = LocalTPSSmoother(
        n_neighbors=k, rhos=rhos, degree=1, blend=True, n_select=30, n_passes=1, random_state=0
    ).fit(noisy)
    frames = sm._pass.frames
    local, idx = _frames_data(sm)
    seeds = np.sort(np.random.RandomState(0).choice(80, size=3, replace=False))
    evaluated = np.unique(idx[seeds, :10])
    expected = []
    for rho in rhos:
        errors = []
        for j in evaluated:
            move, total = np.zeros(3), 0.0
            for i in np.flatnonzero((idx == j).any(axis=1)):
                L = local[i]
                m = int(np.flatnonzero(idx[i] == j)[0])
                keep = np.arange(k) != m
                reg = ThinPlateSplineRegressor(rho=rho, degree=1)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ConditioningWarning)
                    reg.fit(L[keep, :2], L[keep, 2])
                d2 = ((L[:, :2] - L[0, :2]) ** 2).sum(axis=1)
                w = (1 - d2[m] / d2.max()) ** 2
                pred = reg.predict(L[m : m + 1, :2])[0]
                move += w * (pred - L[m, 2]) * frames.radius[i] * frames.basis[i, 2]
                total += w
            errors.append(np.linalg.norm(move / total))
        expected.append(np.mean(errors))
    np.testing.assert_allclose(sm.selection_curves_[1], expected, rtol=1e-7)
