"""``blend_power``: the power of the blending weights ``(1 - q**2)**p`` of
``LocalTPSSmoother(blend=True)``, one candidate or several chosen by the
blended leave-one-out criterion from the same local fits (issue 12)."""

import numpy as np
import pytest

from skrbf.surface import LocalTPSSmoother
from skrbf.surface._blend_power import (
    blend_power_weights,
    check_blend_powers,
    with_blend_totals,
)
from skrbf.surface._frames import build_frames
from skrbf.surface._local import _blend_weights


def _height_field(n, *, noise, seed):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, size=(n, 2))
    clean = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0])])
    return clean + rng.normal(scale=noise, size=clean.shape)


@pytest.fixture(scope="module")
def noisy():
    return _height_field(300, noise=0.03, seed=3)


def test_weights_are_the_quartic_raised_to_half_the_power():
    q2 = np.array([0.0, 0.2, 0.5, 0.9, 1.0, 3.0])
    quartic = np.clip(1 - q2, 0, 1) ** 2
    for p in (0.5, 1.0, 3.0):
        np.testing.assert_allclose(blend_power_weights(quartic, p), np.clip(1 - q2, 0, 1) ** p)
    assert blend_power_weights(quartic, 2.0) is quartic


@pytest.mark.parametrize("power", [0.5, 1.0])
def test_blend_is_the_mean_of_independent_fits_with_the_power_weights(noisy, power, naive_blend):
    X = noisy[:150]
    rho, k = 0.3, 12
    sm = LocalTPSSmoother(
        n_neighbors=k,
        rhos=[rho],
        degree=1,
        blend=True,
        blend_power=power,
        n_passes=1,
        random_state=0,
    ).fit(X)
    assert sm.blend_power_ == power
    np.testing.assert_allclose(sm.smoothed_points_, naive_blend(sm, X, rho, power), atol=1e-9)


def test_several_powers_choose_the_smallest_blended_criterion(noisy):
    params = dict(n_neighbors=20, blend=True, n_select=150, random_state=0)
    powers = (0.5, 1.0, 2.0)
    single = [LocalTPSSmoother(blend_power=p, **params).fit(noisy) for p in powers]
    both = LocalTPSSmoother(blend_power=powers, **params).fit(noisy)
    # every candidate is scored on the same evaluation points from the same fits
    scores = [s.pass_scores_[-1] for s in single]
    best = int(np.argmin(scores))
    assert both.blend_power_ == powers[best]
    ref = single[best]
    np.testing.assert_allclose(both.pass_scores_, ref.pass_scores_, rtol=1e-12)
    np.testing.assert_array_equal(both.rho_, ref.rho_)
    np.testing.assert_array_equal(both.degree_, ref.degree_)
    np.testing.assert_allclose(both.smoothed_points_, ref.smoothed_points_, atol=1e-12)
    for d in ref.selection_curves_:
        np.testing.assert_allclose(both.selection_curves_[d], ref.selection_curves_[d], rtol=1e-12)


def test_totals_after_the_choice_are_those_of_build_frames(noisy):
    def weights(local):
        return _blend_weights(local, 0.7)

    frames = build_frames(noisy, noisy, 15, member_weights=_blend_weights)
    again = with_blend_totals(frames, noisy, weights)
    ref = build_frames(noisy, noisy, 15, member_weights=weights)
    np.testing.assert_array_equal(again.blend_total, ref.blend_total)
    assert not np.allclose(again.blend_total, frames.blend_total)
    # frames of other points (a later pass): the data in the frames
    moved = noisy + 0.01 * np.sin(noisy)
    frames = build_frames(moved, noisy, 15, member_weights=_blend_weights)
    again = with_blend_totals(frames, noisy, weights)
    ref = build_frames(moved, noisy, 15, member_weights=weights)
    np.testing.assert_array_equal(again.blend_total, ref.blend_total)


def test_auto_power_fits_as_the_chosen_power(noisy):
    # the totals of the chosen power are those its own frames have
    params = dict(n_neighbors=15, n_select=100, n_passes=1, blend=True, random_state=1)
    auto = LocalTPSSmoother(blend_power="auto", **params).fit(noisy)
    assert auto.blend_power_ == 0.5  # not the frames' first power (2)
    chosen = LocalTPSSmoother(blend_power=auto.blend_power_, **params).fit(noisy)
    np.testing.assert_array_equal(auto.smoothed_points_, chosen.smoothed_points_)


def test_without_blend_the_power_is_unused(noisy):
    params = dict(n_neighbors=15, n_select=100, random_state=0)
    a = LocalTPSSmoother(blend=False, **params).fit(noisy)
    b = LocalTPSSmoother(blend=False, blend_power=(1.0, 3.0), **params).fit(noisy)
    np.testing.assert_array_equal(a.smoothed_points_, b.smoothed_points_)
    assert a.blend_power_ == 2.0 and b.blend_power_ == 1.0


@pytest.mark.parametrize(
    "value, error, match",
    [
        (0.0, ValueError, "blend_power"),
        (-1.0, ValueError, "blend_power"),
        ([], ValueError, "at least one power"),
        ([1.0, 0.0], ValueError, "positive finite"),
        ([1.0, np.inf], ValueError, "positive finite"),
        (["a"], TypeError, "numbers"),
        ([True], TypeError, "numbers"),
        ([[1.0, 2.0]], ValueError, "flat list"),
        ([[1.0], [2.0, 3.0]], TypeError, "numbers"),
    ],
)
def test_bad_powers_are_named(noisy, value, error, match):
    with pytest.raises(error, match=match):
        LocalTPSSmoother(n_neighbors=15, blend=True, blend_power=value).fit(noisy)


def test_check_keeps_order_and_drops_repeats():
    assert check_blend_powers(2) == (2.0,)
    assert check_blend_powers([1, 0.5, 1.0]) == (1.0, 0.5)


def test_auto_at_low_noise_is_the_choice_among_its_candidates(noisy):
    params = dict(n_neighbors=20, blend=True, n_select=150, random_state=0)
    auto = LocalTPSSmoother(blend_power="auto", **params).fit(noisy)
    assert auto.n_passes_ == 1  # low noise: one pass
    ref = LocalTPSSmoother(blend_power=(2.0, 1.0, 0.5), **params).fit(noisy)
    assert auto.blend_power_ == ref.blend_power_
    np.testing.assert_array_equal(auto.smoothed_points_, ref.smoothed_points_)
    np.testing.assert_array_equal(auto.pass_scores_, ref.pass_scores_)


def test_auto_at_high_noise_blends_with_power_two(monkeypatch):
    from skrbf.surface import _blend_power

    X = _height_field(300, noise=0.15, seed=4)  # noise above the point spacing
    params = dict(n_neighbors=20, blend=True, n_select=150, random_state=0)
    seen = []
    original = _blend_power.auto_blend_power

    def spy(selection, settings, data_points):
        out = original(selection, settings, data_points)
        seen.append((selection.blend_power, out[0].blend_power, out[1].blend_powers))
        return out

    monkeypatch.setattr("skrbf.surface._local.auto_blend_power", spy)
    auto = LocalTPSSmoother(blend_power="auto", **params).fit(X)
    ref = LocalTPSSmoother(blend_power=2.0, **params).fit(X)
    assert ref.n_passes_ == 2
    # the first pass restricted to power 2, whatever the criterion preferred
    assert len(seen) == 1 and seen[0][1:] == (2.0, (2.0,))
    assert auto.blend_power_ == 2.0
    np.testing.assert_array_equal(auto.pass_scores_, ref.pass_scores_)
    np.testing.assert_allclose(auto.smoothed_points_, ref.smoothed_points_, atol=1e-12)
    np.testing.assert_array_equal(auto.rho_, ref.rho_)
