"""LocalTPSSmoother(blend="held_out"): blend or not, chosen by held-out points
(skrbf/surface/_blend_choice.py, issue 12)."""

import numpy as np
import pytest
from sklearn.base import clone

from skrbf._core._fit import normalize
from skrbf.datasets import add_noise, make_surface_cloud
from skrbf.surface import LocalTPSSmoother
from skrbf.surface._blend_choice import (
    blend_candidates,
    blend_held_out_lengths,
    clipped_rms,
)
from skrbf.surface._held_out import held_out_lengths, held_out_split, reference_directions


def _cloud(kind, level=0.25, n=600):
    shape = make_surface_cloud(kind, n, random_state=0)
    return shape, add_noise(shape.points, level, random_state=1)


@pytest.fixture(scope="module")
def torus():
    # 600 points on the torus: 50 neighbours reach around the tube, the
    # blended 30-neighbour fits do not
    return _cloud("torus")


@pytest.fixture(scope="module")
def cap():
    return _cloud("cap")


@pytest.fixture(scope="module")
def cap_1h():
    return _cloud("cap", level=1.0)


def _clipped(a, b):
    """The clipped rms of two paired arrays, spelled out: clip at 3 x 1.4826 x median."""
    bound = 3.0 * 1.4826 * np.median(np.concatenate([a, b]))
    return [float(np.sqrt(np.mean(np.minimum(v, bound) ** 2))) for v in (a, b)]


@pytest.mark.parametrize("which, blended", [("torus", True), ("cap_1h", False)])
def test_the_choice_flips_and_equals_the_explicit_setting(request, which, blended, same_fit):
    shape, X = request.getfixturevalue(which)
    chosen = LocalTPSSmoother(blend="held_out", n_select=200, random_state=0).fit(X)
    assert chosen.blend_ is blended
    assert chosen.n_neighbors_ == (30 if blended else 50)
    scores = chosen.blend_scores_
    assert set(scores) == {False, True}
    assert (scores[True] < scores[False]) is blended
    # the kept smoothing is that of the explicit setting
    explicit = LocalTPSSmoother(
        **{"n_select": 200, "random_state": 0, **blend_candidates(chosen)[blended]}
    ).fit(X)
    assert explicit.blend is blended
    same_fit(chosen, explicit)
    np.testing.assert_array_equal(chosen.transform(X[:30]), explicit.transform(X[:30]))
    # ... and the ground truth agrees with the held-out points here
    other = LocalTPSSmoother(
        **{"n_select": 200, "random_state": 0, **blend_candidates(chosen)[not blended]}
    ).fit(X)
    kept = shape.distance(chosen.smoothed_points_).mean()
    assert kept < shape.distance(other.smoothed_points_).mean()


def test_scores_are_the_held_out_rms_of_each_candidate(cap):
    # an independent assembly of the comparison from the held-out helpers
    _, X = cap
    smoother = LocalTPSSmoother(blend="held_out", n_select=200, random_state=0)
    held = held_out_split(X.shape[0], 0.1, 0)
    Xn = normalize(X).apply(X)
    direction = reference_directions(Xn[~held], Xn[held], 50)
    out, both = {}, np.ones(held.sum(), dtype=bool)
    for blend, k, extra in ((False, 45, {}), (True, 27, {"blend_power": "auto"})):
        sub = LocalTPSSmoother(k, blend=blend, n_select=200, random_state=0, **extra)
        out[blend], covered = held_out_lengths(sub.fit(X[~held]), X[held], direction)
        both &= covered
    lengths, both_b = blend_held_out_lengths(smoother, X)
    np.testing.assert_array_equal(both_b, both)
    for blend in (False, True):
        np.testing.assert_allclose(lengths[blend], out[blend], rtol=1e-12)
    fitted = clone(smoother).fit(X)
    expected = _clipped(out[False][both], out[True][both])
    for blend in (False, True):
        assert fitted.blend_scores_[blend] == pytest.approx(expected[blend], rel=1e-12)


def test_the_candidates_fits_are_kept_from_their_fits(cap, monkeypatch):
    # the held-out points are measured on the fits the candidates' last
    # passes made (kept, _keep_fits), not on fits made again (_refit); the
    # same fits to rounding (the LOO column and gradients solved with them)
    _, X = cap
    from skrbf.surface import _local

    held = held_out_split(X.shape[0], 0.1, 0)
    for blend, k in ((False, 45), (True, 27)):
        sub = LocalTPSSmoother(k, blend=blend, n_select=200, random_state=0)
        sub._keep_fits = True
        sub.fit(X[~held])
        memo, kept = sub._fit_memo, sub._pass
        assert memo.done.all()
        rows = np.arange(memo.done.size)
        _, coef, poly = _local._refit(kept.frames, kept.selection, sub._data_scaled, rows)
        np.testing.assert_allclose(memo.coef, coef, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(memo.poly, poly, rtol=1e-12, atol=1e-13)
        unkept = LocalTPSSmoother(k, blend=blend, n_select=200, random_state=0).fit(X[~held])
        np.testing.assert_array_equal(unkept.smoothed_points_, sub.smoothed_points_)
        assert unkept._fit_memo.done is None

    def refit(*args):
        raise AssertionError("a candidate's fits were made again")

    monkeypatch.setattr(_local, "_refit", refit)
    smoother = LocalTPSSmoother(blend="held_out", n_select=200, random_state=0)
    lengths, both = blend_held_out_lengths(smoother, X)
    assert both.any() and set(lengths) == {False, True}


def test_the_candidates_side_by_side_measure_what_one_thread_does(cap):
    # the two candidates are fitted on threads of their own (ordered_map):
    # the same held-out distances, bit for bit, as one after the other
    from threadpoolctl import threadpool_limits

    _, X = cap
    smoother = LocalTPSSmoother(blend="held_out", n_select=200, random_state=0)
    lengths, both = blend_held_out_lengths(smoother, X)
    with threadpool_limits(1):  # one thread: the candidates in turn
        alone, both_alone = blend_held_out_lengths(smoother, X)
    np.testing.assert_array_equal(both, both_alone)
    for blend in (False, True):
        np.testing.assert_array_equal(lengths[blend], alone[blend])


def test_clipping_keeps_gross_outliers_from_deciding():
    # b is nearer at 99 of 100 points; one gross outlier, farther from b's surface,
    # decides the plain rms the other way, not the clipped one
    rng = np.random.default_rng(0)
    a = np.abs(rng.normal(1.0, 0.3, 100)) + 0.2
    b = a - 0.1
    a[0], b[0] = 30.0, 40.0
    assert np.sqrt(np.mean(b**2)) > np.sqrt(np.mean(a**2))
    scores = clipped_rms({False: a, True: b})
    assert scores[True] < scores[False]
    assert [scores[False], scores[True]] == pytest.approx(_clipped(a, b), rel=1e-12)
    # without the outlier the clipped score is the rms (nothing reaches the bound)
    plain = clipped_rms({False: a[1:], True: b[1:]})
    assert plain[False] == pytest.approx(np.sqrt(np.mean(a[1:] ** 2)), rel=1e-12)


@pytest.mark.parametrize("scale", [1e-200, 1e200])
def test_clipped_rms_at_extreme_scales(scale):
    a, b = np.array([1.0, 2.0, 3.0, 50.0]), np.array([1.5, 2.0, 2.5, 40.0])
    ref = clipped_rms({0: a, 1: b})
    out = clipped_rms({0: a * scale, 1: b * scale})
    for key in (0, 1):
        assert np.isfinite(out[key]) and out[key] == pytest.approx(ref[key] * scale, rel=1e-12)


def test_candidates_follow_n_neighbors():
    cands = blend_candidates(LocalTPSSmoother(40))
    assert cands[False] == {"blend": False}
    assert cands[True] == {"blend": True, "blend_power": "auto", "n_neighbors": 24}


@pytest.mark.parametrize("which", ["torus", "cap"])
def test_normals_and_outliers_on_both_branches(request, which):
    _, X = request.getfixturevalue(which)
    chosen = LocalTPSSmoother(blend="held_out", n_select=200, random_state=0).fit(X)
    # gradient normals: unit, on the side of the consistently oriented frames
    np.testing.assert_allclose(np.linalg.norm(chosen.normals_, axis=1), 1.0)
    assert (np.einsum("ij,ij->i", chosen.normals_, chosen.frame_normals_) > 0).all()
    # points pushed along their normal by ~15 noise deviations are flagged
    rng = np.random.default_rng(3)
    far = rng.choice(X.shape[0], 6, replace=False)
    pushed = X.copy()
    pushed[far] += chosen.normals_[far] * rng.choice([-1, 1], 6)[:, None] * 0.2
    again = LocalTPSSmoother(blend="held_out", n_select=200, random_state=0).fit(pushed)
    assert again.blend_ is chosen.blend_
    assert again.outlier_mask_[far].all()
    assert again.outlier_mask_.sum() <= 3 * far.size


@pytest.mark.parametrize(
    "params, match",
    [
        ({"selection": "local"}, "needs selection='pooled'"),
        ({"criterion": "gcv"}, "needs selection='pooled'"),
        ({"degree": "average"}, "does not support"),
        ({"neighbor_sizes": (20, 30)}, "does not support"),
        ({"degree": 2, "n_neighbors": 15}, "n_neighbors >= 16"),
    ],
)
@pytest.mark.parametrize("blend", ["held_out", "auto"])
def test_unsupported_settings_are_named(cap, params, match, blend):
    # the modes that choose between blend=False and True refuse alike (the
    # default, blend="bands", smooths as blend=False instead: test_blend_bands)
    with pytest.raises(ValueError, match=match):
        LocalTPSSmoother(blend=blend, **params).fit(cap[1])


@pytest.mark.parametrize("k", [16, 17])
def test_held_out_degree_2_at_the_fewest_neighbors_it_accepts(k):
    # round(0.6 k) = 10 neighbors for the blended candidate, whose held-out
    # fit at 0.9 of that would be 9 < 10: clipped to what degree 2 takes
    _, noisy = _cloud("torus", level=0.5, n=400)
    sm = LocalTPSSmoother(blend="held_out", n_neighbors=k, degree=2, n_passes=1, random_state=0)
    sm.fit(noisy)
    assert set(sm.blend_scores_) == {False, True}
    explicit = clone(sm).set_params(**blend_candidates(sm)[sm.blend_]).fit(noisy)
    np.testing.assert_array_equal(sm.smoothed_points_, explicit.smoothed_points_)


def test_held_out_with_as_many_neighbors_as_points():
    # blend=False and True accept n_neighbors equal to the number of points;
    # the held-out fits take at most the kept points
    shape = make_surface_cloud("cap", 15, random_state=0)
    noisy = add_noise(shape.points, 0.25, random_state=1)
    for blend in (False, True):
        LocalTPSSmoother(blend=blend, n_neighbors=15, degree=1, n_passes=1).fit(noisy)
    sm = LocalTPSSmoother(blend="held_out", n_neighbors=15, degree=1, n_passes=1, random_state=0)
    assert sm.fit(noisy).smoothed_points_.shape == (15, 3)
    # too few kept points for any fit: said in the user's terms
    tiny = noisy[:5]
    with pytest.raises(ValueError, match="blend='held_out' holds out 1 of the 5 distinct points"):
        LocalTPSSmoother(blend="held_out", n_neighbors=5, degree=1, n_passes=1).fit(tiny)
