"""The pooled choice's degree screening on the first quarter of its sample.

A degree worse than the best by more than ``_DEGREE_SCREEN_Z`` standard
errors of the paired differences (at every rho) on every fourth sampled
neighborhood is not scored on the rest: the choice must be the one of
scoring every degree on the whole sample.
"""

import numpy as np
import pytest

from skrbf.datasets import add_noise, make_surface_cloud
from skrbf.surface import LocalTPSSmoother, _local


@pytest.fixture(scope="module")
def cap():
    # degree 1 wins clearly at this noise (a large rho: nearly planes)
    return add_noise(make_surface_cloud("cap", 900, random_state=0).points, 1.0, random_state=1)


def _spy(monkeypatch):
    kept = []
    screened = _local._screened_degrees

    def spy(crit, rows, degrees):
        out = screened(crit, rows, degrees)
        kept.append((rows.size, degrees, out))
        return out

    monkeypatch.setattr(_local, "_screened_degrees", spy)
    return kept


def test_screened_choice_is_the_full_one(cap, monkeypatch):
    params = dict(n_neighbors=20, n_select=None, n_passes=1, random_state=0)
    kept = _spy(monkeypatch)
    screened = LocalTPSSmoother(blend=False, **params).fit(cap)
    # the branch is taken: degree 2 scored on a quarter of the 900 only
    assert kept == [(225, (1, 2), (1,))]
    kept.clear()
    monkeypatch.setattr(_local, "_DEGREE_SCREEN_Z", np.inf)  # never drops a degree
    full = LocalTPSSmoother(blend=False, **params).fit(cap)
    assert kept == [(225, (1, 2), (1, 2))]
    np.testing.assert_array_equal(screened.smoothed_points_, full.smoothed_points_)
    np.testing.assert_array_equal(screened.rho_, full.rho_)
    np.testing.assert_array_equal(screened.degree_, 1)
    np.testing.assert_array_equal(screened.pass_scores_, full.pass_scores_)
    np.testing.assert_array_equal(screened.selection_curves_[1], full.selection_curves_[1])
    # the dropped degree's curve is its mean over the first quarter, worse
    # everywhere than the chosen degree's best
    assert np.all(screened.selection_curves_[2] > full.selection_curves_[1].min())
    assert not np.array_equal(screened.selection_curves_[2], full.selection_curves_[2])


def test_screening_keeps_close_degrees():
    rng = np.random.default_rng(0)
    one = rng.normal(1.0, 0.1, size=(400, 5))
    # degree 2 worse by a little at every rho, with a large spread: kept
    two = one + 0.001 + rng.normal(0.0, 0.1, size=one.shape)
    rows = np.arange(0, 400, 4)
    assert _local._screened_degrees({1: one, 2: two}, rows, (1, 2)) == (1, 2)
    # worse by much more than the spread allows: dropped, whichever is listed first
    assert _local._screened_degrees({1: one, 2: one + 0.5}, rows, (1, 2)) == (1,)
    assert _local._screened_degrees({1: one + 0.5, 2: one}, rows, (1, 2)) == (2,)
    # an undefined entry (GCV at rho = 0): nothing is dropped
    nan = one + 0.5
    nan[0, 0] = np.nan
    assert _local._screened_degrees({1: one, 2: nan}, np.arange(400), (1, 2)) == (1, 2)


def test_no_screening_for_small_samples_or_the_bootstrap(cap, monkeypatch):
    kept = _spy(monkeypatch)
    LocalTPSSmoother(n_neighbors=20, n_select=700, n_passes=1, random_state=0).fit(cap)
    assert kept == []  # fewer than _EARLY_STEP * _EARLY_MIN sampled: one part
    LocalTPSSmoother(
        n_neighbors=20,
        criterion="bootstrap_loo",
        n_bootstraps=1,
        n_select=800,
        n_passes=1,
        random_state=0,
    ).fit(cap)
    assert kept == []  # the bootstrap draws follow the order: one part


def test_a_dropped_degree_is_never_chosen(monkeypatch):
    # A quarter (every fourth point, the first part) from a quiet cap and the
    # rest from a far, very noisy one: degree 2 is dropped on the first part,
    # where its curve is lower than degree 1's on the whole sample; that
    # first-part curve must not compete with the full-sample one
    quiet = add_noise(make_surface_cloud("cap", 300, random_state=0).points, 1.0, random_state=1)
    far = add_noise(make_surface_cloud("cap", 900, random_state=2).points, 8.0, random_state=3)
    pts = np.empty((1200, 3))
    pts[0::4] = quiet
    pts[np.arange(1200) % 4 != 0] = far + [1e3, 0, 0]
    params = dict(n_neighbors=20, n_select=None, n_passes=1, random_state=0, blend=False)
    kept = _spy(monkeypatch)
    screened = LocalTPSSmoother(**params).fit(pts)
    assert kept == [(300, (1, 2), (1,))]
    first_part = screened.selection_curves_[2]  # degree 2's, of the first part only
    assert np.nanmin(first_part) < np.nanmin(screened.selection_curves_[1])
    monkeypatch.setattr(_local, "_DEGREE_SCREEN_Z", np.inf)  # every degree on the whole sample
    full = LocalTPSSmoother(**params).fit(pts)
    assert np.all(full.degree_ == 1) and np.all(screened.degree_ == 1)
    np.testing.assert_array_equal(screened.rho_, full.rho_)
    np.testing.assert_array_equal(screened.smoothed_points_, full.smoothed_points_)
    assert screened.pass_scores_[-1] == full.pass_scores_[-1]
