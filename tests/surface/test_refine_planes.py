"""``refine="planes"``: the passes before the last smooth by blended PCA planes.

:func:`~skrbf.surface._local._plane_heights` against a point-by-point
computation of the blended projections, and the smoother's passes with it.
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from skrbf.surface import LocalTPSSmoother, _local
from skrbf.surface._frames import build_frames


def _sphere(n, *, radius=1.5, noise=0.03, seed=1):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p = radius * p / np.linalg.norm(p, axis=1, keepdims=True)
    return p + rng.normal(scale=noise, size=p.shape)


def _naive_planes(frames, data, k):
    """Each point: the weighted mean of its projections onto its neighborhoods' planes."""
    n = data.shape[0]
    num, den = np.zeros((n, 3)), np.zeros(n)
    for i in range(n):
        members = frames.neighborhoods.rows(np.array([i]))[0]
        o, (e1, e2, nrm), r = frames.origin[i], frames.basis[i], frames.radius[i]
        rel = data[members] - o
        uv = np.column_stack([rel @ e1, rel @ e2]) / r
        q2 = ((uv - uv[0]) ** 2).sum(axis=1)
        w = (1.0 - q2 / q2.max()) ** 2  # 1 at the point itself, 0 at the farthest
        proj = data[members] - np.outer(rel @ nrm, nrm)
        for j, m in enumerate(members):
            num[m] += w[j] * proj[j]
            den[m] += w[j]
    return num / den[:, None]


@pytest.fixture(scope="module")
def noisy():
    return _sphere(400)


@pytest.mark.parametrize("chunk_size", [37, 1000])
def test_plane_heights_match_pointwise_projections(noisy, chunk_size):
    frames = build_frames(noisy, noisy, 15)
    got = _local._plane_heights(frames, noisy, chunk_size)
    np.testing.assert_allclose(got.smoothed, _naive_planes(frames, noisy, 15), rtol=0, atol=1e-13)
    assert got.normals is None and got.loo is None and got.neighbor is None
    # the same bits on one thread and on three
    three = _local._plane_heights(frames, noisy, chunk_size, n_threads=3)
    np.testing.assert_array_equal(three.smoothed, got.smoothed)


def test_planes_on_the_frames_of_a_second_pass(noisy):
    # frame points apart from the data: the data are projected onto the frames' planes
    shifted = noisy * 1.001
    frames = build_frames(shifted, noisy, 15)
    got = _local._plane_heights(frames, noisy, 50)
    np.testing.assert_allclose(got.smoothed, _naive_planes(frames, noisy, 15), rtol=0, atol=1e-13)


KW = dict(n_neighbors=20, n_select=100, random_state=7)


def test_one_pass_is_unchanged(noisy):
    fit = LocalTPSSmoother(n_passes=1, **KW).fit(noisy)
    planes = LocalTPSSmoother(n_passes=1, refine="planes", **KW).fit(noisy)
    np.testing.assert_array_equal(planes.smoothed_points_, fit.smoothed_points_)
    np.testing.assert_array_equal(planes.normals_, fit.normals_)


def test_second_pass_uses_the_plane_smoothed_cloud(noisy):
    fit = LocalTPSSmoother(n_passes=2, blend=False, **KW).fit(noisy)
    sm = LocalTPSSmoother(n_passes=2, refine="planes", blend=False, **KW).fit(noisy)
    assert sm.n_passes_ == 2
    # the first pass is the same (frames, selection); only its smoothing differs
    assert sm.pass_scores_[0] == fit.pass_scores_[0]
    first = _naive_planes(build_frames(noisy, noisy, 20), noisy, 20)
    expect = cKDTree(first).query(first, k=20)[1]
    np.testing.assert_array_equal(np.sort(sm.neighbors_, 1), np.sort(expect, 1))
    # the original points are fitted in the new frames, and the result is smoother
    np.testing.assert_array_equal(sm.local_surface(10)["points"], noisy[sm.neighbors_[10]])
    assert not np.array_equal(sm.smoothed_points_, fit.smoothed_points_)
    dist = np.abs(np.linalg.norm(sm.smoothed_points_, axis=1) - 1.5).mean()
    assert dist < 0.7 * np.abs(np.linalg.norm(noisy, axis=1) - 1.5).mean()


def test_auto_passes_with_planes_equal_two_fixed_passes():
    noisy = _sphere(600, noise=0.15, seed=1)
    auto = LocalTPSSmoother(refine="planes", **KW).fit(noisy)
    assert auto.n_passes_ == 2
    fixed = LocalTPSSmoother(n_passes=2, refine="planes", **KW).fit(noisy)
    np.testing.assert_array_equal(auto.smoothed_points_, fixed.smoothed_points_)


def test_bad_refine_is_rejected(noisy):
    with pytest.raises(ValueError, match="refine"):
        LocalTPSSmoother(refine="planar").fit(noisy)


def test_planes_do_not_depend_on_blend_or_degree(noisy):
    # the first pass's plane smoothing uses only its frames: the second pass's
    # neighborhoods are the same for blended and single fits, and either degree
    base = LocalTPSSmoother(n_passes=2, refine="planes", blend=False, **KW).fit(noisy)
    for extra in ({"blend": True}, {"degree": 1, "blend": False}):
        other = LocalTPSSmoother(n_passes=2, refine="planes", **KW, **extra).fit(noisy)
        np.testing.assert_array_equal(other.neighbors_, base.neighbors_)
        np.testing.assert_array_equal(other.frame_normals_, base.frame_normals_)


def _spacing(points):
    return cKDTree(points).query(points, k=2)[0][:, 1].mean()


@pytest.mark.parametrize("noise, mode", [(0.01, "subset"), (0.15, "subset"), (0.3, "planes")])
def test_auto_refine_follows_the_noise_estimate(noise, mode):
    # the default: blended planes where the noise is large against the spacing
    kw = {**KW, "n_neighbors": 40}
    noisy = _sphere(600, noise=noise, seed=2)
    auto = LocalTPSSmoother(blend=False, n_passes=2, **kw).fit(noisy)
    high = auto.noise_estimate_ > _local._PLANES_NOISE_TO_SPACING * _spacing(noisy)
    assert auto.refine_ == ("planes" if high else "subset") == mode
    fixed = LocalTPSSmoother(blend=False, n_passes=2, refine=mode, **kw).fit(noisy)
    np.testing.assert_array_equal(auto.smoothed_points_, fixed.smoothed_points_)
    np.testing.assert_array_equal(auto.pass_scores_, fixed.pass_scores_)
    # blending keeps its blended fits below the threshold (its own noise estimate)
    blended = LocalTPSSmoother(n_passes=2, blend=True, **kw).fit(noisy)
    high = blended.noise_estimate_ > _local._PLANES_NOISE_TO_SPACING * _spacing(noisy)
    assert blended.refine_ == ("planes" if high else "fit")


@pytest.mark.parametrize("noise", [0.01, 0.3])
def test_given_refine_is_kept_whatever_the_noise(noise):
    # below and above the planes' threshold (the noises of the "auto" test)
    noisy = _sphere(600, noise=noise, seed=2)
    for given in ("fit", "planes", "plane", "subset"):
        sm = LocalTPSSmoother(blend=False, n_passes=2, refine=given, **KW).fit(noisy)
        assert sm.refine_ == given


@pytest.mark.parametrize("threshold, mode", [(0.0, "planes"), (np.inf, "subset")])
def test_auto_refine_takes_either_mode(noisy, monkeypatch, threshold, mode):
    monkeypatch.setattr(_local, "_PLANES_NOISE_TO_SPACING", threshold)
    auto = LocalTPSSmoother(blend=False, n_passes=2, **KW).fit(noisy)
    assert auto.refine_ == mode
    fixed = LocalTPSSmoother(blend=False, n_passes=2, refine=mode, **KW).fit(noisy)
    np.testing.assert_array_equal(auto.smoothed_points_, fixed.smoothed_points_)
    np.testing.assert_array_equal(auto.normals_, fixed.normals_)


def test_average_reports_each_smoothers_refine(noisy):
    sm = LocalTPSSmoother(n_passes=1, degree="average", **KW).fit(noisy)
    assert sm.refine_ == tuple(s.refine_ for s in sm.estimators_)


def _pooled(frames, data, seed, stop, criterion="loo", **params):
    params = dict(n_select=800, criterion=criterion, n_bootstraps=5) | params
    settings = LocalTPSSmoother(**params)._settings()
    rng = np.random.RandomState(seed)
    return _local._select_pooled(frames, data, _local.DEFAULT_RHOS, rng, settings, stop)


@pytest.fixture(scope="module")
def big_frames():
    data = _sphere(900, noise=0.1, seed=3)
    return build_frames(data, data, 15), data


def test_pooled_choice_that_does_not_stop_is_the_full_one(big_frames):
    frames, data = big_frames
    full = _pooled(frames, data, 0, None)
    calls = []
    went_on = _pooled(frames, data, 0, lambda score: calls.append(score) or False)
    assert len(calls) == 1  # asked once, after the subset
    assert went_on.score == full.score
    np.testing.assert_array_equal(went_on.rho, full.rho)
    np.testing.assert_array_equal(went_on.degree, full.degree)
    for d in (1, 2):
        np.testing.assert_array_equal(went_on.curves[d], full.curves[d])
        np.testing.assert_array_equal(went_on.training_curves[d], full.training_curves[d])


def test_pooled_choice_that_stops_is_that_of_every_fourth_neighborhood(big_frames):
    frames, data = big_frames
    got = _pooled(frames, data, 0, lambda score: True)
    sample = np.sort(np.random.RandomState(0).choice(len(data), size=800, replace=False))
    sub = sample[::4]
    settings = LocalTPSSmoother(n_select=800)._settings()
    source = _local._local_source(frames, data)
    best = np.inf
    for d in (1, 2):
        crit, _ = _local._criterion_curves(source, sub, d, _local.DEFAULT_RHOS, None, settings)
        mean = np.mean(crit * frames.radius[sub, None], axis=0)
        np.testing.assert_allclose(got.curves[d], mean, rtol=1e-12)
        best = min(best, np.nanmin(mean))
    assert got.score == pytest.approx(best, rel=1e-12)


def test_bootstrap_choice_does_not_stop(big_frames):
    # the bootstrap draws follow the order: the whole sample (800, enough for
    # a first part) in one part, stop never asked (one bootstrap set and
    # degree 1 only: the same branch, a fifth of the fits)
    frames, data = big_frames
    params = dict(n_bootstraps=1, degree=1)
    full = _pooled(frames, data, 0, None, "bootstrap_loo", **params)
    calls = []
    asked = _pooled(frames, data, 0, lambda s: calls.append(s) or True, "bootstrap_loo", **params)
    assert calls == []
    assert asked.score == full.score
    np.testing.assert_array_equal(asked.rho, full.rho)
    np.testing.assert_array_equal(asked.curves[1], full.curves[1])


@pytest.mark.parametrize("noise, k, expect", [(0.3, 30, False), (0.4, 40, True)])
def test_first_pass_stops_early_only_where_its_choice_is_unused(noise, k, expect, monkeypatch):
    # at high noise the first pass's choice is unused (blended planes follow):
    # scored on a quarter of its sample, with the same smoothing; a little
    # above the planes' threshold, on all of it
    kw = dict(n_neighbors=k, n_select=800, random_state=7)
    noisy = _sphere(900, noise=noise, seed=2)
    sm = LocalTPSSmoother(**kw).fit(noisy)
    monkeypatch.setattr(_local, "_EARLY_MARGIN", np.inf)  # never enough
    full = LocalTPSSmoother(**kw).fit(noisy)
    assert sm.refine_ == full.refine_ == "planes" and sm.n_passes_ == full.n_passes_ == 2
    np.testing.assert_array_equal(sm.smoothed_points_, full.smoothed_points_)
    np.testing.assert_array_equal(sm.normals_, full.normals_)
    assert sm.pass_scores_[1] == full.pass_scores_[1]
    limit = 1.15 * _local._PLANES_NOISE_TO_SPACING * _spacing(noisy)
    stopped = sm.pass_scores_[0] != full.pass_scores_[0]
    assert stopped == (sm.noise_estimate_ > limit) == expect
    if not stopped:
        assert sm.noise_estimate_ == full.noise_estimate_


def test_fit_refinement_never_stops_early(monkeypatch):
    calls = []
    select = _local._select_pooled

    def spy(*args, **kwargs):
        calls.append(args[5] if len(args) > 5 else kwargs.get("stop"))
        return select(*args, **kwargs)

    monkeypatch.setattr(_local, "_select_pooled", spy)
    noisy = _sphere(300, noise=0.3, seed=2)
    LocalTPSSmoother(blend=False, n_passes=2, refine="fit", **KW).fit(noisy)
    assert calls == [None, None]
    calls.clear()
    # subset: its choice is fitted
    LocalTPSSmoother(blend=False, n_passes=2, refine="subset", **KW).fit(noisy)
    assert calls == [None, None]
    calls.clear()
    LocalTPSSmoother(blend=False, n_passes=3, refine="planes", **KW).fit(noisy)
    assert calls[0] is not None and calls[1] is not None and calls[2] is None


def test_own_plane_projects_each_point_onto_its_neighborhoods_plane(noisy):
    frames = build_frames(noisy, noisy, 15)
    got = _local._own_plane(frames, noisy)
    for i in (0, 17, 399):
        members = noisy[frames.neighborhoods.rows(np.array([i]))[0]]
        centroid = members.mean(axis=0)
        normal = np.linalg.svd(members - centroid)[2][2]  # least-variance direction
        expect = noisy[i] - ((noisy[i] - centroid) @ normal) * normal
        np.testing.assert_allclose(got[i], expect, rtol=0, atol=1e-12)


def test_second_pass_uses_the_own_plane_cloud(noisy):
    sm = LocalTPSSmoother(n_passes=2, refine="plane", blend=False, **KW).fit(noisy)
    assert sm.n_passes_ == 2 and sm.refine_ == "plane"
    first = _local._own_plane(build_frames(noisy, noisy, 20), noisy)
    expect = cKDTree(first).query(first, k=20)[1]
    np.testing.assert_array_equal(np.sort(sm.neighbors_, 1), np.sort(expect, 1))
    np.testing.assert_array_equal(sm.local_surface(10)["points"], noisy[sm.neighbors_[10]])


def test_own_plane_first_pass_stops_early_above_the_pass_threshold(monkeypatch):
    # refine="plane" leaves the first pass's choice unused as soon as a
    # second pass is made: the smoothing is that of the full first choice
    kw = dict(n_neighbors=30, n_select=800, random_state=7, refine="plane")
    noisy = _sphere(900, noise=0.3, seed=2)
    sm = LocalTPSSmoother(**kw).fit(noisy)
    monkeypatch.setattr(_local, "_EARLY_MARGIN", np.inf)
    full = LocalTPSSmoother(**kw).fit(noisy)
    assert sm.n_passes_ == full.n_passes_ == 2
    np.testing.assert_array_equal(sm.smoothed_points_, full.smoothed_points_)
    limit = 1.15 * _local._AUTO_NOISE_TO_SPACING * _spacing(noisy)
    assert sm.noise_estimate_ > limit  # so the subset was enough
    assert sm.pass_scores_[0] != full.pass_scores_[0]


def test_covering_subset_covers_every_point(noisy):
    frames = build_frames(noisy, noisy, 15)
    m = _local._cover_members(15)
    assert m == 10  # the nearest 64% of the members
    fitted, cover = _local._covering_subset(frames.neighborhoods, m)
    near = frames.neighborhoods.rows(np.arange(len(noisy)))[:, :m]
    assert np.all(np.diff(fitted) > 0) and np.all(cover[fitted] == -1)
    others = np.flatnonzero(cover >= 0)
    assert others.size + fitted.size == len(noisy)
    assert np.isin(cover[others], fitted).all()
    assert all(j in near[cover[j]] for j in others)
    # greedy in index order: a fitted point is not among the nearest of an earlier fitted one
    for k, i in enumerate(fitted):
        assert not np.isin(i, near[fitted[:k]]).any()
    assert fitted.size < 0.3 * len(noisy)
    # fewer covered members: more fits
    assert _local._covering_subset(frames.neighborhoods, 4)[0].size > fitted.size


def test_subset_heights_project_onto_the_covering_fits(noisy):
    frames = build_frames(noisy, noisy, 15)
    n = len(noisy)
    sel = _local._Selection(np.full(n, 0.1), np.full(n, 1), 0.0, {}, {}, None)
    got = _local._subset_heights(frames, sel, noisy, 37)
    fitted, cover = _local._covering_subset(frames.neighborhoods, _local._cover_members(15))
    full = _local._fit_heights(frames, sel, noisy, 37, full=False)
    np.testing.assert_allclose(got.smoothed[fitted], full.smoothed[fitted], rtol=0, atol=1e-14)
    for j in np.flatnonzero(cover >= 0)[:25]:
        c = cover[j]
        local, coef, poly = _local._refit(frames, sel, noisy, np.array([c]))
        o, b, r = frames.origin[c], frames.basis[c], frames.radius[c]
        u, v, _ = (noisy[j] - o) @ b.T / r
        w = _local._heights_at(local, coef, poly, np.array([1]), np.array([[[u, v]]]))[0, 0]
        expect = o + r * (u * b[0] + v * b[1] + w * b[2])
        np.testing.assert_allclose(got.smoothed[j], expect, rtol=0, atol=1e-12)
    assert got.normals is None and got.loo is None
    three = _local._subset_heights(frames, sel, noisy, 37, n_threads=3)
    np.testing.assert_array_equal(three.smoothed, got.smoothed)


def test_subset_refinement_in_the_smoother(noisy):
    sm = LocalTPSSmoother(blend=False, n_passes=2, refine="subset", **KW).fit(noisy)
    assert sm.refine_ == "subset" and sm.n_passes_ == 2
    frames = build_frames(noisy, noisy, 20)
    one = LocalTPSSmoother(blend=False, n_passes=1, **KW).fit(noisy)
    sel = _local._Selection(one.rho_, one.degree_, 0.0, {}, {}, None)
    first = _local._subset_heights(frames, sel, noisy, 2000).smoothed
    expect = cKDTree(first).query(first, k=20)[1]
    np.testing.assert_array_equal(np.sort(sm.neighbors_, 1), np.sort(expect, 1))
