"""LocalTPSSmoother(blend="auto"): the first pass's noise estimate decides
between the blended setting (``blend=True, blend_power="auto"``, 0.6 x
``n_neighbors``) and ``blend=False`` (issue 12)."""

from functools import partial

import numpy as np
import pytest
from sklearn.base import clone

from skrbf._core._spacing import mean_nn_distance
from skrbf.datasets import add_noise, make_surface_cloud
from skrbf.surface import LocalTPSSmoother, _blend_bands, _local


def _sphere(level, n=600):
    clean = make_surface_cloud("sphere", n, random_state=0).points
    return add_noise(clean, level, random_state=1)


@pytest.fixture(scope="module")
def low():
    return _sphere(0.25)


@pytest.fixture(scope="module")
def high():
    return _sphere(2.0)


def test_low_noise_blends_as_the_explicit_setting(low, same_fit):
    gated = LocalTPSSmoother(blend="auto", n_select=300, random_state=0).fit(low)
    assert gated.blend_ is True
    assert gated.n_neighbors_ == 30
    # the gate's estimate is that of blend=False's first pass, below the threshold
    plain = LocalTPSSmoother(blend=False, n_select=300, n_passes=1, random_state=0).fit(low)
    assert gated.gate_noise_estimate_ == plain.noise_estimate_
    assert gated.gate_noise_estimate_ <= _local._AUTO_NOISE_TO_SPACING * mean_nn_distance(low)
    explicit = LocalTPSSmoother(
        30, blend=True, blend_power="auto", n_select=300, random_state=0
    ).fit(low)
    same_fit(gated, explicit)
    np.testing.assert_array_equal(gated.transform(low[:40]), explicit.transform(low[:40]))


def test_high_noise_is_blend_false(high, same_fit):
    gated = LocalTPSSmoother(blend="auto", n_select=300, random_state=0).fit(high)
    assert gated.blend_ is False
    assert gated.n_neighbors_ == 50
    assert gated.gate_noise_estimate_ > _local._AUTO_NOISE_TO_SPACING * mean_nn_distance(high)
    assert gated.gate_noise_estimate_ == gated.noise_estimate_
    plain = LocalTPSSmoother(blend=False, n_select=300, random_state=0).fit(high)
    assert plain.blend_ is False and plain.gate_noise_estimate_ is None
    same_fit(gated, plain)
    np.testing.assert_array_equal(gated.transform(high[:40]), plain.transform(high[:40]))


def test_blended_branch_size_follows_n_neighbors(low, same_fit):
    gated = LocalTPSSmoother(40, blend="auto", n_select=300, random_state=0).fit(low)
    assert gated.blend_ and gated.n_neighbors_ == 24
    assert gated.neighbors_.shape == (low.shape[0], 24)
    explicit = LocalTPSSmoother(
        24, blend=True, blend_power="auto", n_select=300, random_state=0
    ).fit(low)
    same_fit(gated, explicit)


def test_the_threshold_decides(monkeypatch, high):
    # the same cloud on the other side of a moved threshold: the blended branch
    monkeypatch.setattr(_local, "_AUTO_NOISE_TO_SPACING", 1e6)
    gated = LocalTPSSmoother(blend="auto", n_select=300, random_state=0).fit(high)
    assert gated.blend_ is True


# The settings blend="auto" cannot serve: tests/surface/test_blend_held_out.py
# (test_unsupported_settings_are_named, for both modes that choose).


@pytest.mark.parametrize("value", ["yes", 1.5, None])
def test_bad_blend_values_are_named(low, value):
    with pytest.raises(ValueError, match="blend"):
        LocalTPSSmoother(blend=value).fit(low)


@pytest.mark.parametrize("which", ["low", "high"])
def test_same_results_on_one_and_three_threads(fit_on_threads, request, which, same_fit):
    points = request.getfixturevalue(which)
    sm = LocalTPSSmoother(blend="auto", n_select=120, chunk_size=70, random_state=0)
    one = fit_on_threads(clone(sm), points, 1)
    three = fit_on_threads(clone(sm), points, 3)
    assert one.blend_ is three.blend_ is (which == "low")
    same_fit(one, three)
    assert one.gate_noise_estimate_ == three.gate_noise_estimate_
    np.testing.assert_array_equal(three.transform(points[:50]), one.transform(points[:50]))


@pytest.mark.parametrize("level, blended", [(0.25, True), (2.0, False)])
def test_gate_on_a_quarter_of_the_sample(level, blended, same_fit):
    # 1,000 sampled neighborhoods: the gate's pooled choice may stop at a quarter
    points = _sphere(level, n=1000)
    gated = LocalTPSSmoother(blend="auto", n_select=None, random_state=0).fit(points)
    assert gated.blend_ is blended
    limit = _local._AUTO_NOISE_TO_SPACING * mean_nn_distance(points)
    if blended:
        assert gated.gate_noise_estimate_ <= limit / _local._EARLY_MARGIN
        explicit = LocalTPSSmoother(
            30, blend=True, blend_power="auto", n_select=None, random_state=0
        ).fit(points)
    else:
        assert gated.gate_noise_estimate_ > limit
        explicit = LocalTPSSmoother(blend=False, n_select=None, random_state=0).fit(points)
    same_fit(gated, explicit)


def test_a_branch_takes_the_gates_frames_of_the_same_points(low, monkeypatch, same_fit):
    # blend="bands"' low band fits round(0.6 k) and k neighbors: the k's first
    # pass takes the gate's frames (the same points and k) with its blend totals
    built = []
    build_frames = _local.build_frames

    def spy(frame_points, data_points, k, **kwargs):
        built.append(k)
        return build_frames(frame_points, data_points, k, **kwargs)

    monkeypatch.setattr(_local, "build_frames", spy)
    monkeypatch.setattr(_blend_bands, "grown_size", lambda k: 10**9)  # only 12 and 20
    params = dict(n_neighbors=20, n_select=150, n_passes=1, random_state=0)
    bands = LocalTPSSmoother(blend="bands", **params).fit(low)
    assert bands.blend_band_ == "low"
    assert built == [20, 12]  # the gate's, then only the 12 neighbors'
    built.clear()
    explicit = LocalTPSSmoother(
        blend=True, blend_power="auto", neighbor_sizes=(12, 20), **params
    ).fit(low)
    assert built == [12, 20]  # no gate: its own frames
    # the same fit, but for the outlier scores (bands': the gate's unblended fits)
    moved = clone(bands)
    moved.__dict__.update(vars(bands))
    moved.outlier_score_, moved.outlier_mask_ = explicit.outlier_score_, explicit.outlier_mask_
    same_fit(moved, explicit)
    assert bands.neighbor_scores_ == explicit.neighbor_scores_
    # the frames taken are those built, blend totals included
    X = explicit._data_scaled
    gate = build_frames(X, X, 20)
    weights = partial(_local._blend_weights, power=2.0)
    token = _local._GATE_FRAMES.set((X.copy(), gate))
    try:
        taken = _local._first_frames(X, 20, weights)
        assert _local._first_frames(X[:-1], 20, weights).neighborhoods is not gate.neighborhoods
    finally:
        _local._GATE_FRAMES.reset(token)
    fresh = build_frames(X, X, 20, member_weights=weights)
    assert taken.neighborhoods is gate.neighborhoods
    for name in ("origin", "basis", "radius", "nearest", "blend_total"):
        np.testing.assert_array_equal(getattr(taken, name), getattr(fresh, name))
