"""LocalTPSSmoother(blend="bands"): the first pass's noise estimate picks one of
three smoothings, each equal to its explicit setting (issue 12)."""

import copy

import numpy as np
import pytest

from skrbf._core._spacing import mean_nn_distance
from skrbf.datasets import add_noise, make_surface_cloud
from skrbf.surface import LocalTPSSmoother, _blend_bands, _local
from skrbf.surface._blend_bands import band_sizes, fit_band, grown_size


@pytest.fixture(scope="module")
def low():
    clean = make_surface_cloud("sphere", 600, random_state=0).points
    return add_noise(clean, 0.25, random_state=1)


def _bands(**params):
    settings = {"n_neighbors": 30, "n_select": 200, "random_state": 0, **params}
    return LocalTPSSmoother(blend="bands", **settings)


@pytest.fixture(scope="module")
def low_fit(low):
    return _bands().fit(low)


def test_band_sizes():
    assert band_sizes(50) == (30, 50)
    assert band_sizes(30) == (18, 30)
    assert band_sizes(9) == (5, 9)
    assert band_sizes(5) == (5,)  # round(0.6 * k) is raised to the fewest neighbors, 5
    assert grown_size(50) == 100


def _first_pass(X, n_select=200):
    """The first pass of ``blend="bands"``: ``blend=False`` with one pass."""
    return LocalTPSSmoother(30, n_select=n_select, n_passes=1, random_state=0, blend=False).fit(X)


def _same_but_outliers(same_fit, sm, other, first_pass):
    """``sm`` made ``other``'s fit, but its outlier scores are ``first_pass``'s."""
    moved = copy.copy(sm)
    moved.outlier_score_, moved.outlier_mask_ = other.outlier_score_, other.outlier_mask_
    same_fit(moved, other)
    np.testing.assert_array_equal(sm.outlier_score_, first_pass.outlier_score_)
    np.testing.assert_array_equal(sm.outlier_mask_, first_pass.outlier_mask_)


def _explicit(sizes, X, same_fit, sm, n_select=200):
    """``sm`` is the fit of ``blend=True, blend_power="auto"`` with ``neighbor_sizes=sizes``."""
    explicit = LocalTPSSmoother(
        30, blend=True, blend_power="auto", neighbor_sizes=sizes, n_select=n_select, random_state=0
    ).fit(X)
    _same_but_outliers(same_fit, sm, explicit, _first_pass(X, n_select))
    assert sm.neighbor_scores_ == explicit.neighbor_scores_
    assert sm.n_neighbors_ == explicit.n_neighbors_
    # the size with the smallest blended criterion
    assert sm.n_neighbors_ == min(sm.neighbor_scores_, key=sm.neighbor_scores_.get)
    assert sm.blend_band_ == "low" and sm.blend_ is True
    assert not hasattr(sm, "blend_scores_")


def test_low_band_is_the_blended_size_choice(low, low_fit, same_fit):
    # 30 neighbors beat 18 on this sphere, so 60 were tried too, and kept
    sm = low_fit
    plain = _first_pass(low)
    assert sm.gate_noise_estimate_ == plain.noise_estimate_
    assert sm.gate_noise_estimate_ <= _local._AUTO_NOISE_TO_SPACING * mean_nn_distance(low)
    assert set(sm.neighbor_scores_) == {18, 30, 60} and sm.n_neighbors_ == 60
    _explicit((18, 30, 60), low, same_fit, sm)


@pytest.mark.parametrize(
    ("kind", "tried", "kept"), [("torus", (18, 30, 60), 30), ("cap", (18, 30), 18)]
)
def test_the_grown_size_only_after_n_neighbors_won(kind, tried, kept, same_fit):
    # the torus: 30 beat 18, 60 tried and lost (the fit is that of the two
    # sizes); the cap: 18 won, 60 not tried
    X = add_noise(make_surface_cloud(kind, 600, random_state=0).points, 0.25, random_state=1)
    sm = _bands(n_select=100).fit(X)
    assert tuple(sm.neighbor_scores_) == tried and sm.n_neighbors_ == kept
    scores = dict(sm.neighbor_scores_)
    assert scores.pop(60, np.inf) > scores[30]
    sm.neighbor_scores_ = scores  # 60's set aside: the explicit fit compares 18 and 30
    _explicit((18, 30), X, same_fit, sm, n_select=100)


def test_no_grown_size_beyond_the_distinct_points(monkeypatch, low):
    # 30 beat 18 on the sphere (above), but a grown size above its 600
    # distinct points is not tried
    monkeypatch.setattr(_blend_bands, "grown_size", lambda k: 601)
    sm = _bands().fit(np.repeat(low, 2, axis=0))
    assert tuple(sm.neighbor_scores_) == (18, 30) and sm.n_neighbors_ == 30


def test_middle_band_is_blend_held_out(monkeypatch, low, same_fit):
    # the same cloud above a moved lower threshold (and below the upper one)
    monkeypatch.setattr(_local, "_AUTO_NOISE_TO_SPACING", 0.0)
    sm = _bands().fit(low)
    assert sm.blend_band_ == "middle"
    assert sm.gate_noise_estimate_ <= _local._PLANES_NOISE_TO_SPACING * mean_nn_distance(low)
    held = LocalTPSSmoother(blend="held_out", n_neighbors=30, n_select=200, random_state=0)
    held.fit(low)
    _same_but_outliers(same_fit, sm, held, _first_pass(low))
    assert sm.blend_scores_ == held.blend_scores_
    assert sm.blend_ == (held.blend_scores_[True] < held.blend_scores_[False])
    assert not hasattr(sm, "neighbor_scores_")


def test_high_band_is_blend_false(monkeypatch, low, same_fit):
    monkeypatch.setattr(_local, "_AUTO_NOISE_TO_SPACING", 0.0)
    monkeypatch.setattr(_local, "_PLANES_NOISE_TO_SPACING", 0.0)
    sm = _bands().fit(low)
    assert sm.blend_band_ == "high" and sm.blend_ is False
    plain = LocalTPSSmoother(30, n_select=200, random_state=0, blend=False).fit(low)
    same_fit(sm, plain)
    assert sm.gate_noise_estimate_ == plain.pass_scores_[0] * np.sqrt(np.pi / 2)
    np.testing.assert_array_equal(sm.transform(low[:20]), plain.transform(low[:20]))


def test_a_refit_in_another_mode_drops_the_band(low, low_fit):
    sm = copy.deepcopy(low_fit)
    assert hasattr(sm, "blend_band_")
    sm.set_params(blend=False).fit(low)
    assert not hasattr(sm, "blend_band_") and not hasattr(sm, "neighbor_scores_")


@pytest.mark.parametrize(
    "params",
    [
        {"selection": "local"},
        {"criterion": "gcv"},
        {"degree": "average"},
        {"neighbor_sizes": (20, 30)},
        {"degree": 2, "n_neighbors": 15},
    ],
)
def test_settings_no_blend_serves_smooth_as_blend_false(low, params, same_fit):
    # the default takes every setting: where blend="auto" and "held_out" refuse,
    # it is blend=False
    small = low[:300]
    extra = {"n_neighbors": 20, "n_select": 100, "random_state": 0, **params}
    sm = LocalTPSSmoother(**extra).fit(small)
    assert sm.get_params()["blend"] == "bands"
    plain = LocalTPSSmoother(blend=False, **extra).fit(small)
    same_fit(sm, plain)
    assert sm.blend_ is False and sm.gate_noise_estimate_ is None
    assert not hasattr(sm, "blend_band_")


def test_fit_band_names_a_bad_band(low):
    with pytest.raises(ValueError, match="band"):
        fit_band(_bands(), low, "high")
