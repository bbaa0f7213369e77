"""LocalTPSSmoother(neighbor_selection="auto") (skrbf/surface/_size_choice.py)."""

import numpy as np
import pytest

from skrbf._core._spacing import mean_nn_distance
from skrbf.surface import LocalTPSSmoother, _local
from skrbf.surface._held_out import HELD_OUT_FRACTION, held_out_scores
from skrbf.surface._local import _AUTO_NOISE_TO_SPACING
from skrbf.surface._size_choice import fit_neighbor_sizes_auto

SIZES = (15, 30)


def _paraboloid(n=400, noise=0.03, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, size=(n, 2))
    clean = np.column_stack([uv, 0.4 * uv[:, 0] ** 2 - 0.2 * uv[:, 1] ** 2])
    return clean, clean + rng.normal(scale=noise, size=clean.shape)


def _common(**extra):
    return {"blend": True, "n_select": 150, "random_state": 0, **extra}


def _direct(noisy):
    """Each size fitted on its own, the same parameters."""
    return {k: LocalTPSSmoother(n_neighbors=k, **_common()).fit(noisy) for k in SIZES}


def _assert_same_fit(a, b):
    np.testing.assert_array_equal(a.smoothed_points_, b.smoothed_points_)
    np.testing.assert_array_equal(a.rho_, b.rho_)
    np.testing.assert_array_equal(a.neighbors_, b.neighbors_)
    q = a.smoothed_points_[:10] + 0.01
    np.testing.assert_array_equal(a.transform(q), b.transform(q))


def test_low_noise_keeps_the_criterion_choice():
    _, noisy = _paraboloid(noise=0.005, seed=1)
    direct = _direct(noisy)
    crit = {k: float(s.pass_scores_[-1]) for k, s in direct.items()}
    best = min(SIZES, key=crit.get)
    assert direct[best].noise_estimate_ <= _AUTO_NOISE_TO_SPACING * mean_nn_distance(noisy)
    sm = LocalTPSSmoother(neighbor_sizes=SIZES, neighbor_selection="auto", **_common())
    sm.fit(noisy)
    assert sm.neighbor_selection_ == "criterion"
    assert sm.neighbor_scores_ == pytest.approx(crit, rel=1e-12)
    assert sm.n_neighbors_ == best
    _assert_same_fit(sm, direct[best])
    # the same as neighbor_selection="criterion" here
    ref = LocalTPSSmoother(neighbor_sizes=SIZES, **_common()).fit(noisy)
    assert ref.neighbor_selection_ == "criterion"
    assert ref.n_neighbors_ == sm.n_neighbors_
    np.testing.assert_array_equal(ref.smoothed_points_, sm.smoothed_points_)


def test_high_noise_compares_by_held_out_points(monkeypatch):
    # a small cloud's noisy spacing grows with the noise: the threshold (the
    # one n_passes="auto" uses too) is lowered so that this one is "noisy"
    monkeypatch.setattr(_local, "_AUTO_NOISE_TO_SPACING", 0.3)
    _, noisy = _paraboloid(noise=0.06, seed=2)
    direct = _direct(noisy)
    crit = {k: float(s.pass_scores_[-1]) for k, s in direct.items()}
    best_crit = min(SIZES, key=crit.get)
    assert direct[best_crit].noise_estimate_ > 0.3 * mean_nn_distance(noisy)
    assert all(s.n_passes_ == 2 for s in direct.values())
    held = held_out_scores(LocalTPSSmoother(**_common()), noisy, SIZES, HELD_OUT_FRACTION)
    best = SIZES[int(np.argmin(held))]
    sm = LocalTPSSmoother(neighbor_sizes=SIZES, neighbor_selection="auto", **_common())
    sm.fit(noisy)
    assert sm.neighbor_selection_ == "held_out"
    expected = dict(zip(SIZES, held.tolist(), strict=True))
    assert sm.neighbor_scores_ == pytest.approx(expected, rel=1e-12)
    assert sm.n_neighbors_ == best
    _assert_same_fit(sm, direct[best])
    # the same size and fit as neighbor_selection="held_out"
    ho = LocalTPSSmoother(neighbor_sizes=SIZES, neighbor_selection="held_out", **_common())
    ho.fit(noisy)
    assert ho.neighbor_selection_ == "held_out"
    assert ho.n_neighbors_ == sm.n_neighbors_
    np.testing.assert_array_equal(ho.smoothed_points_, sm.smoothed_points_)


def test_function_returns_the_fitted_choice_and_how():
    _, noisy = _paraboloid(noise=0.005, seed=1)
    best, scores, how = fit_neighbor_sizes_auto(
        LocalTPSSmoother(**_common()), noisy, SIZES, HELD_OUT_FRACTION
    )
    assert how == "criterion"
    assert scores.shape == (len(SIZES),)
    assert best.n_neighbors == SIZES[int(np.argmin(scores))]


def test_auto_refuses_degree_average():
    _, noisy = _paraboloid(200)
    sm = LocalTPSSmoother(degree="average", neighbor_sizes=(20, 30), neighbor_selection="auto")
    with pytest.raises(ValueError, match="neighbor_selection='auto'.*degree='average'"):
        sm.fit(noisy)


def test_bad_neighbor_selection_is_named():
    _, noisy = _paraboloid(100)
    with pytest.raises(ValueError, match="neighbor_selection"):
        LocalTPSSmoother(neighbor_sizes=(10, 20), neighbor_selection="heldout").fit(noisy)
