"""LocalTPSSmoother: smoothing quality, fitted attributes, reproducibility,
the pooled selection against an independent computation, and bad input."""

import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf.exceptions import ConditioningWarning
from skrbf.surface import LocalTPSSmoother

RHOS = np.array([0.0, 1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0])


def _sphere(n, *, radius=1.0, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p = radius * p / np.linalg.norm(p, axis=1, keepdims=True)
    return p, p + rng.normal(scale=noise, size=p.shape)


def _height_field(n, *, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, size=(n, 2))
    clean = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0])])
    return clean, clean + rng.normal(scale=noise, size=clean.shape)


def _hf_distance(p):
    """|z - 0.3 sin(2x)|: a (slight over-) estimate of the distance to the surface."""
    return np.abs(p[:, 2] - 0.3 * np.sin(2 * p[:, 0]))


def _sphere_distance(p, radius=1.0):
    return np.abs(np.linalg.norm(p, axis=1) - radius)


def _affine_from_pairs(local, world):
    """Least-squares affine map local -> world from corresponding points."""
    A = np.column_stack([local, np.ones(local.shape[0])])
    M, *_ = np.linalg.lstsq(A, world, rcond=None)
    return lambda q: np.column_stack([q, np.ones(q.shape[0])]) @ M


@pytest.fixture(scope="module")
def hf_noisy():
    return _height_field(800, noise=0.02, seed=0)


@pytest.fixture(scope="module")
def sphere_noisy():
    return _sphere(800, radius=1.5, noise=0.03, seed=1)


@pytest.fixture(scope="module")
def fitted_hf(hf_noisy):
    _, noisy = hf_noisy
    sm = LocalTPSSmoother(
        n_neighbors=25, n_bootstraps=8, n_select=150, n_passes=1, random_state=0, blend=False
    )
    return sm.fit(noisy), noisy


# ------------------------------------------------------------------ quality
def test_reduces_error_height_field(hf_noisy):
    _, noisy = hf_noisy
    out = LocalTPSSmoother(n_neighbors=30, n_bootstraps=8, n_select=150, random_state=0)
    smoothed = out.fit_transform(noisy)
    assert smoothed.shape == noisy.shape
    before, after = _hf_distance(noisy).mean(), _hf_distance(smoothed).mean()
    assert after < 0.6 * before


@pytest.mark.parametrize("selection", ["pooled", "local"])
def test_reduces_error_sphere(selection):
    radius = 1.5
    _, noisy = _sphere(500 if selection == "local" else 800, radius=radius, noise=0.03, seed=1)
    sm = LocalTPSSmoother(
        n_neighbors=20,
        n_bootstraps=6,
        n_select=150,
        selection=selection,
        n_passes=1,
        random_state=0,
    )
    smoothed = sm.fit_transform(noisy)
    before = _sphere_distance(noisy, radius).mean()
    after = _sphere_distance(smoothed, radius).mean()
    assert after < 0.75 * before
    # normals are consistently oriented: outwards on the whole sphere
    assert np.all(np.einsum("ij,ij->i", sm.normals_, noisy) > 0)
    np.testing.assert_allclose(np.linalg.norm(sm.normals_, axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("criterion", ["bootstrap_loo", "loo"])
def test_clean_surface_stays(criterion):
    clean, _ = _sphere(500, seed=2)
    sm = LocalTPSSmoother(
        n_neighbors=20,
        rhos=RHOS,
        criterion=criterion,
        n_bootstraps=6,
        n_select=100,
        n_passes=1,
        random_state=0,
    )
    smoothed = sm.fit_transform(clean)
    assert np.max(np.linalg.norm(smoothed - clean, axis=1)) < 1e-6
    assert _sphere_distance(smoothed).max() < 1e-6


def test_rho_zero_only_interpolates(hf_noisy):
    _, noisy = hf_noisy
    sm = LocalTPSSmoother(n_neighbors=20, rhos=[0.0], n_bootstraps=5, n_select=50, n_passes=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditioningWarning)
        smoothed = sm.fit_transform(noisy[:300])
    np.testing.assert_allclose(smoothed, noisy[:300], atol=1e-10)


# --------------------------------------------------------------- attributes
def test_pooled_attributes(fitted_hf):
    sm, noisy = fitted_hf
    n = noisy.shape[0]
    # one type per attribute in every mode: per-point arrays, equal when pooled
    assert sm.rho_.shape == (n,) and sm.degree_.shape == (n,)
    assert sm.degree_.dtype.kind == "i"
    assert np.unique(sm.rho_).size == 1 and np.unique(sm.degree_).size == 1
    assert sm.rho_[0] in sm.rhos_
    assert sm.degree_[0] in (1, 2)
    assert sm.curves_ is None and sm.estimators_ == []
    assert isinstance(sm.pass_scores_, np.ndarray) and sm.pass_scores_.shape == (sm.n_passes_,)
    assert isinstance(sm.noise_estimate_, float)
    assert sm.neighbors_.shape == (n, 25)
    np.testing.assert_array_equal(sm.neighbors_[:, 0], np.arange(n))
    assert sm.normals_.shape == (n, 3)
    assert sm.n_features_in_ == 3
    # one mean-criterion curve per degree, and the choice is their minimum
    assert set(sm.selection_curves_) == set(sm.training_curves_) == {1, 2}
    for deg in (1, 2):
        assert sm.selection_curves_[deg].shape == sm.rhos_.shape
        assert sm.training_curves_[deg].shape == sm.rhos_.shape
    best = min(
        (np.nanmin(sm.selection_curves_[d]), d, sm.rhos_[np.nanargmin(sm.selection_curves_[d])])
        for d in (1, 2)
    )
    assert (sm.degree_[0], sm.rho_[0]) == (best[1], best[2])
    assert sm.pass_scores_[sm.n_passes_ - 1] == pytest.approx(best[0], rel=1e-12)
    # training error (world units) is non-decreasing along the grid from rho = 0
    for d in (1, 2):
        tr = sm.training_curves_[d]
        assert tr[0] < 1e-8
        assert np.all(np.diff(tr) >= -1e-12)


def test_local_selection_attributes():
    _, noisy = _height_field(300, noise=0.02, seed=3)
    sm = LocalTPSSmoother(
        n_neighbors=20,
        rhos=RHOS,
        selection="local",
        store_curves=True,
        n_bootstraps=5,
        n_passes=1,
        random_state=0,
    ).fit(noisy)
    n = noisy.shape[0]
    assert sm.rho_.shape == (n,) and sm.degree_.shape == (n,)
    assert np.all(np.isin(sm.rho_, RHOS))
    assert set(np.unique(sm.degree_)) <= {1, 2}
    assert sm.curves_.shape == (n, 2, RHOS.size)
    filled = np.where(np.isnan(sm.curves_), np.inf, sm.curves_).reshape(n, -1)
    d_idx, r_idx = np.divmod(filled.argmin(axis=1), RHOS.size)
    np.testing.assert_array_equal(sm.degree_, np.array([1, 2])[d_idx])
    np.testing.assert_array_equal(sm.rho_, RHOS[r_idx])
    assert sm.pass_scores_[0] == pytest.approx(filled.min(axis=1).mean(), rel=1e-12)
    # the mean curves exist in local mode too: the mean over every point
    assert set(sm.selection_curves_) == set(sm.training_curves_) == {1, 2}
    for j, d in enumerate((1, 2)):
        np.testing.assert_allclose(sm.selection_curves_[d], np.nanmean(sm.curves_[:, j], axis=0))
    # per-point fits: transform and local_surface use each point's own (degree, rho)
    np.testing.assert_allclose(sm.transform(noisy), sm.smoothed_points_, atol=1e-10)
    both = [np.flatnonzero(sm.degree_ == d)[0] for d in (1, 2) if np.any(sm.degree_ == d)]
    for i in both:
        surf = sm.local_surface(i, grid_size=7)
        L, lg = surf["local_points"], surf["local_grid"]
        reg = ThinPlateSplineRegressor(rho=sm.rho_[i], degree=int(sm.degree_[i]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditioningWarning)
            reg.fit(L[:, :2], L[:, 2])
        np.testing.assert_allclose(
            reg.predict(lg[..., :2].reshape(-1, 2)), lg[..., 2].ravel(), atol=1e-9
        )


def test_local_selection_without_store_curves():
    _, noisy = _height_field(200, noise=0.02, seed=3)
    sm = LocalTPSSmoother(
        n_neighbors=12, selection="local", n_bootstraps=5, n_passes=1, random_state=0
    ).fit(noisy)
    assert sm.curves_ is None
    # degree "auto" with fewer than 15 neighbors only tries the plane
    np.testing.assert_array_equal(sm.degree_, 1)


@pytest.mark.parametrize("criterion", ["loo", "gcv"])
@pytest.mark.parametrize("selection", ["pooled", "local"])
def test_loo_and_gcv_criteria(criterion, selection):
    _, noisy = _height_field(300, noise=0.02, seed=4)
    rhos = RHOS[1:] if criterion == "gcv" else RHOS  # GCV is undefined at rho = 0
    sm = LocalTPSSmoother(
        n_neighbors=20,
        rhos=rhos,
        criterion=criterion,
        selection=selection,
        n_passes=1,
        random_state=0,
    )
    smoothed = sm.fit_transform(noisy)
    assert np.all(np.isin(np.atleast_1d(sm.rho_), rhos))
    assert np.all(np.isin(np.atleast_1d(sm.degree_), (1, 2)))
    assert _hf_distance(smoothed).mean() < 0.8 * _hf_distance(noisy).mean()
    assert np.isfinite(sm.pass_scores_[0]) and sm.pass_scores_[0] > 0


def test_gcv_default_grid_no_runtime_warning():
    _, noisy = _height_field(200, noise=0.02, seed=4)
    sm = LocalTPSSmoother(n_neighbors=20, criterion="gcv", n_passes=1, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        sm.fit(noisy)
    assert np.all(sm.rho_ > 0)


def test_degree_fixed():
    _, noisy = _height_field(300, noise=0.02, seed=5)
    for degree in (1, 2):
        sm = LocalTPSSmoother(
            n_neighbors=20, degree=degree, n_bootstraps=5, n_select=80, n_passes=1, random_state=0
        ).fit(noisy)
        np.testing.assert_array_equal(sm.degree_, degree)
        assert set(sm.selection_curves_) == {degree}


# ----------------------------------------------------------------- passes
def _mean_spacing(points):
    return float(cKDTree(points).query(points, k=2)[0][:, 1].mean())


def test_passes_consistent(sphere_noisy):
    _, noisy = sphere_noisy
    kw = dict(n_neighbors=20, n_bootstraps=5, n_select=100, random_state=7, blend=False)
    one = LocalTPSSmoother(n_passes=1, **kw).fit(noisy)
    two = LocalTPSSmoother(n_passes=2, **kw).fit(noisy)
    three = LocalTPSSmoother(n_passes=3, **kw).fit(noisy)
    assert one.n_passes_ == 1 and len(one.pass_scores_) == 1
    assert two.n_passes_ == 2 and len(two.pass_scores_) == 2
    assert three.n_passes_ == 3 and len(three.pass_scores_) == 3
    # the passes are made the same way: the scores agree where they overlap
    assert two.pass_scores_[0] == one.pass_scores_[0]
    np.testing.assert_array_equal(three.pass_scores_[:2], two.pass_scores_)
    # each pass's score is the pooled criterion minimum of that pass
    assert three.pass_scores_[-1] == pytest.approx(
        min(np.nanmin(three.selection_curves_[d]) for d in (1, 2)), rel=1e-12
    )
    # a refined pass changes the result (frames from the smoothed cloud)
    assert not np.array_equal(two.smoothed_points_, one.smoothed_points_)


@pytest.mark.parametrize("noise, passes", [(0.01, 1), (0.15, 2)])
def test_auto_passes_follow_noise_estimate(noise, passes):
    _, noisy = _sphere(800, radius=1.5, noise=noise, seed=1)
    kw = dict(n_neighbors=20, n_bootstraps=5, n_select=100, random_state=7)
    auto = LocalTPSSmoother(n_passes="auto", **kw).fit(noisy)
    assert auto.n_passes_ == len(auto.pass_scores_) == passes
    # the estimate is the sd of Gaussian noise whose mean absolute error is the score
    assert auto.noise_estimate_ == pytest.approx(auto.pass_scores_[0] * np.sqrt(np.pi / 2))
    spacing = _mean_spacing(noisy)
    assert (auto.noise_estimate_ > 0.75 * spacing) == (passes == 2)
    # the estimate is of the order of the true noise along the normals
    assert 0.5 * noise < auto.noise_estimate_ < 2.0 * noise
    fixed = LocalTPSSmoother(n_passes=passes, **kw).fit(noisy)
    np.testing.assert_array_equal(auto.smoothed_points_, fixed.smoothed_points_)
    np.testing.assert_array_equal(auto.pass_scores_, fixed.pass_scores_)


def test_second_pass_fits_original_points(sphere_noisy):
    _, noisy = sphere_noisy
    kw = dict(n_neighbors=20, n_bootstraps=5, n_select=100, random_state=0)
    first = LocalTPSSmoother(blend=False, n_passes=1, **kw).fit(noisy)
    sm = LocalTPSSmoother(blend=False, n_passes=2, refine="fit", **kw).fit(noisy)
    # the kept neighborhoods are those of the first pass's smoothed cloud ...
    expect = cKDTree(first.smoothed_points_).query(first.smoothed_points_, k=20)[1]
    np.testing.assert_array_equal(np.sort(sm.neighbors_, 1), np.sort(expect, 1))
    # ... but the points fitted in them are the original ones
    surf = sm.local_surface(10)
    np.testing.assert_array_equal(surf["points"], noisy[sm.neighbors_[10]])
    assert _sphere_distance(sm.smoothed_points_, 1.5).mean() < _sphere_distance(noisy, 1.5).mean()


# --------------------------------------------------- transform / local_surface
def test_transform_of_cloud_equals_fit_transform(fitted_hf):
    sm, noisy = fitted_hf
    np.testing.assert_allclose(sm.transform(noisy), sm.smoothed_points_, atol=1e-10)


def test_transform_projects_along_normal(fitted_hf):
    sm, noisy = fitted_hf
    rng = np.random.default_rng(0)
    q = noisy[:50] + rng.normal(scale=0.005, size=(50, 3))
    out = sm.transform(q)
    _, nearest = cKDTree(noisy).query(q)
    # the move is along the normal of the nearest point's frame
    move = out - q
    n = sm.frame_normals_[nearest]
    tangential = move - np.einsum("ij,ij->i", move, n)[:, None] * n
    np.testing.assert_allclose(tangential, 0.0, atol=1e-12)


def test_local_surface_against_independent_fit(fitted_hf):
    sm, noisy = fitted_hf
    for i in (0, 17, 401):
        surf = sm.local_surface(i, grid_size=11)
        assert surf["grid"].shape == (11, 11, 3)
        assert surf["local_grid"].shape == (11, 11, 3)
        assert surf["points"].shape == (25, 3)
        assert surf["local_points"].shape == (25, 3)
        L = surf["local_points"]
        np.testing.assert_array_equal(surf["points"], noisy[sm.neighbors_[i]])
        # the grid spans the neighborhood's extent in the tangent plane
        lg = surf["local_grid"]
        assert lg[..., 0].min() == pytest.approx(L[:, 0].min())
        assert lg[..., 1].max() == pytest.approx(L[:, 1].max())
        # grid heights are those of the TPS fit of the local data at (rho_, degree_)
        reg = ThinPlateSplineRegressor(rho=sm.rho_[i], degree=int(sm.degree_[i]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditioningWarning)
            reg.fit(L[:, :2], L[:, 2])
        np.testing.assert_allclose(
            reg.predict(lg[..., :2].reshape(-1, 2)), lg[..., 2].ravel(), atol=1e-9
        )
        # the frame: an affine map local -> world, recovered from the data points
        to_world = _affine_from_pairs(L, surf["points"])
        np.testing.assert_allclose(
            to_world(lg.reshape(-1, 3)), surf["grid"].reshape(-1, 3), atol=1e-10
        )
        # the smoothed point is the center point moved onto that height field
        center = np.array([[L[0, 0], L[0, 1], reg.predict(L[:1, :2])[0]]])
        np.testing.assert_allclose(to_world(center)[0], sm.smoothed_points_[i], atol=1e-10)


def test_local_surface_default_grid(fitted_hf):
    sm, _ = fitted_hf
    surf = sm.local_surface(3)
    assert surf["grid"].shape == (25, 25, 3)


# ------------------------------------------------------------ reproducibility
def test_n_jobs_and_random_state(hf_noisy):
    _, noisy = hf_noisy
    noisy = noisy[:400]
    kw = dict(n_neighbors=20, n_bootstraps=6, n_select=100, n_passes=1, chunk_size=150)
    res = [LocalTPSSmoother(n_jobs=j, random_state=3, **kw).fit(noisy) for j in (None, 1, 2)]
    for other in res[1:]:
        np.testing.assert_array_equal(other.smoothed_points_, res[0].smoothed_points_)
        for key, curve in res[0].selection_curves_.items():
            np.testing.assert_array_equal(other.selection_curves_[key], curve)
    again = LocalTPSSmoother(random_state=3, **kw).fit(noisy)
    np.testing.assert_array_equal(again.smoothed_points_, res[0].smoothed_points_)
    diff = LocalTPSSmoother(random_state=4, **kw).fit(noisy)
    assert not np.array_equal(diff.selection_curves_[1], res[0].selection_curves_[1])


def test_local_selection_n_jobs():
    _, noisy = _height_field(200, noise=0.02, seed=8)
    kw = dict(
        n_neighbors=15,
        rhos=RHOS,
        selection="local",
        n_bootstraps=5,
        n_passes=1,
        random_state=0,
        chunk_size=70,
    )
    a = LocalTPSSmoother(n_jobs=1, **kw).fit(noisy)
    b = LocalTPSSmoother(n_jobs=2, **kw).fit(noisy)
    np.testing.assert_array_equal(a.rho_, b.rho_)
    np.testing.assert_array_equal(a.smoothed_points_, b.smoothed_points_)


def test_chunk_size_does_not_change_result():
    _, noisy = _height_field(250, noise=0.02, seed=9)
    kw = dict(n_neighbors=15, rhos=RHOS, criterion="loo", selection="local", n_passes=1)
    a = LocalTPSSmoother(chunk_size=2000, **kw).fit(noisy)
    b = LocalTPSSmoother(chunk_size=37, **kw).fit(noisy)
    np.testing.assert_array_equal(a.rho_, b.rho_)
    np.testing.assert_allclose(a.smoothed_points_, b.smoothed_points_, atol=1e-12)


# ------------------------------------------------ selection vs independent CV
def _independent_pooled_loo(points, k, rhos):
    """Pooled (degree, rho) by exact LOO, computed with ThinPlateSplineCV per neighborhood.

    Frames from an SVD of each centered neighborhood (the fit does not
    depend on the in-plane axes or the normal's sign), local coordinates
    divided by the neighborhood radius, the LOO error of each
    neighborhood multiplied back by its radius (world units) and averaged.
    """
    _, idx = cKDTree(points).query(points, k=k)
    curves = {1: [], 2: []}
    train = {1: [], 2: []}
    for row in idx:
        nb = points[row]
        c = nb.mean(axis=0)
        _, _, vt = np.linalg.svd(nb - c)
        r = np.linalg.norm(nb - c, axis=1).max()
        L = (nb - c) @ vt.T / r
        for deg in (1, 2):
            cv = ThinPlateSplineCV(
                rhos=rhos, degree=deg, criterion="loo", loss="absolute", refit=False
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConditioningWarning)
                cv.fit(L[:, :2], L[:, 2])
            curves[deg].append(cv.cv_results_["loo_error"] * r)
            train[deg].append(cv.cv_results_["training_error"] * r)
    mean = {d: np.mean(curves[d], axis=0) for d in (1, 2)}
    mean_train = {d: np.mean(train[d], axis=0) for d in (1, 2)}
    return mean, mean_train


def test_pooled_selection_matches_independent_loo():
    _, noisy = _height_field(160, noise=0.03, seed=11)
    k = 18
    rhos = np.array([0.0, 1e-3, 1e-2, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 100.0])
    mean, mean_train = _independent_pooled_loo(noisy, k, rhos)
    sm = LocalTPSSmoother(
        blend=False,
        n_neighbors=k,
        rhos=rhos,
        criterion="loo",
        n_select=None,
        n_passes=1,
        random_state=0,
    ).fit(noisy)
    for d in (1, 2):
        np.testing.assert_allclose(sm.selection_curves_[d], mean[d], rtol=1e-6)
        np.testing.assert_allclose(sm.training_curves_[d], mean_train[d], rtol=1e-6, atol=1e-12)
    d_best = min((1, 2), key=lambda d: mean[d].min())
    np.testing.assert_array_equal(sm.degree_, d_best)
    np.testing.assert_array_equal(sm.rho_, rhos[np.argmin(mean[d_best])])
    # the choice is not at an end of the grid: the comparison is meaningful
    assert 0 < np.argmin(mean[d_best]) < rhos.size - 1


# ----------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def small_cloud():
    return _height_field(40, noise=0.01, seed=0)[1]


def test_fewer_points_than_neighbors(small_cloud):
    with pytest.raises(ValueError, match="n_neighbors=50 needs at least that many points"):
        LocalTPSSmoother(n_neighbors=50).fit(small_cloud)


@pytest.mark.parametrize("k", [3, 0, -1, 3.5, 10.0])
def test_bad_n_neighbors(small_cloud, k):
    with pytest.raises(ValueError, match="n_neighbors"):
        LocalTPSSmoother(n_neighbors=k).fit(small_cloud)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_points(small_cloud, bad):
    pts = small_cloud.copy()
    pts[5, 1] = bad
    with pytest.raises(ValueError, match="(?i)nan|infinity"):
        LocalTPSSmoother(n_neighbors=10).fit(pts)


def test_wrong_shapes(small_cloud):
    with pytest.raises(ValueError, match=r"shape \(n_points, 3\).*\(40, 2\)"):
        LocalTPSSmoother(n_neighbors=10).fit(small_cloud[:, :2])
    with pytest.raises(ValueError, match="2D array"):
        LocalTPSSmoother(n_neighbors=10).fit(small_cloud[:, 0])
    sm = LocalTPSSmoother(n_neighbors=10, n_bootstraps=3, n_passes=1).fit(small_cloud)
    with pytest.raises(ValueError, match=r"shape \(n_points, 3\)"):
        sm.transform(small_cloud[:, :2])


@pytest.mark.parametrize("rhos", [[-1.0, 0.0, 1.0], [0.0, np.nan], [], [True], [[0.1, 1.0]], ["a"]])
def test_bad_rhos(small_cloud, rhos):
    # the one rhos check of skrbf/_input.py
    with pytest.raises(ValueError, match="rhos must be"):
        LocalTPSSmoother(n_neighbors=10, rhos=rhos).fit(small_cloud)


def test_degree_two_needs_ten_neighbors(small_cloud):
    with pytest.raises(ValueError, match="degree=2 needs n_neighbors >= 10"):
        LocalTPSSmoother(n_neighbors=8, degree=2).fit(small_cloud)


@pytest.mark.parametrize(
    "param, value",
    [("selection", "global"), ("criterion", "aic"), ("degree", 3), ("n_passes", 0)],
)
def test_unknown_options(small_cloud, param, value):
    with pytest.raises(ValueError, match=param):
        LocalTPSSmoother(n_neighbors=10, **{param: value}).fit(small_cloud)


def test_transform_before_fit(small_cloud):
    from sklearn.exceptions import NotFittedError

    with pytest.raises(NotFittedError):
        LocalTPSSmoother().transform(small_cloud)


def test_degree_average_is_the_mean_of_both_degrees():
    rng = np.random.default_rng(11)
    uv = rng.uniform(-1, 1, size=(300, 2))
    clean = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0])])
    noisy = clean + rng.normal(scale=0.02, size=clean.shape)
    params = dict(n_neighbors=20, n_select=80, random_state=0)
    avg = LocalTPSSmoother(blend=False, degree="average", **params).fit(noisy)
    one = LocalTPSSmoother(blend=False, degree=1, **params).fit(noisy)
    two = LocalTPSSmoother(blend=False, degree=2, **params).fit(noisy)
    np.testing.assert_array_equal(
        avg.smoothed_points_, 0.5 * (one.smoothed_points_ + two.smoothed_points_)
    )
    # per-point arrays, one column per smoother (degree 1, degree 2)
    np.testing.assert_array_equal(avg.rho_, np.column_stack([one.rho_, two.rho_]))
    np.testing.assert_array_equal(avg.degree_, np.column_stack([one.degree_, two.degree_]))
    np.testing.assert_array_equal(avg.degree_[0], [1, 2])
    assert set(avg.selection_curves_) == {1, 2}
    np.testing.assert_array_equal(avg.selection_curves_[1], one.selection_curves_[1])
    np.testing.assert_array_equal(avg.selection_curves_[2], two.selection_curves_[2])
    np.testing.assert_array_equal(avg.neighbors_, one.neighbors_)
    assert avg.n_passes_ == max(one.n_passes_, two.n_passes_)
    assert avg.pass_scores_.shape == (avg.n_passes_,)
    assert avg.pass_scores_[0] == pytest.approx(0.5 * (one.pass_scores_[0] + two.pass_scores_[0]))
    assert avg.noise_estimate_ == pytest.approx(0.5 * (one.noise_estimate_ + two.noise_estimate_))
    assert [e.degree for e in avg.estimators_] == [1, 2]
    assert avg.curves_ is None
    np.testing.assert_allclose(
        avg.transform(noisy[:50]), 0.5 * (one.transform(noisy[:50]) + two.transform(noisy[:50]))
    )
    surf = avg.local_surface(3, grid_size=7)
    expected = 0.5 * (one.local_surface(3, 7)["grid"] + two.local_surface(3, 7)["grid"])
    np.testing.assert_allclose(surf["grid"], expected)
    np.testing.assert_allclose(np.linalg.norm(avg.normals_, axis=1), 1.0)
    err = np.abs(avg.smoothed_points_ - clean)[:, 2].mean()
    assert err < np.abs(noisy - clean)[:, 2].mean()


def test_degree_average_needs_fifteen_neighbors():
    pts = np.random.default_rng(0).normal(size=(100, 3))
    with pytest.raises(ValueError, match="n_neighbors >= 15"):
        LocalTPSSmoother(n_neighbors=12, degree="average").fit(pts)


# ------------------------------------------------ one type per attribute (issue 11)
_ATTRIBUTES = (
    "smoothed_points_",
    "normals_",
    "rho_",
    "degree_",
    "rhos_",
    "selection_curves_",
    "training_curves_",
    "curves_",
    "neighbors_",
    "pass_scores_",
    "n_passes_",
    "noise_estimate_",
    "estimators_",
    "n_features_in_",
)


@pytest.mark.parametrize(
    "params",
    [
        dict(),
        dict(selection="local"),
        dict(selection="local", store_curves=True),
        dict(degree=1, n_passes=2),
        dict(degree="average"),
        dict(degree="average", selection="local", store_curves=True),
        dict(criterion="bootstrap_loo", n_bootstraps=4),
    ],
    ids=repr,
)
def test_every_attribute_in_every_mode(params):
    _, noisy = _height_field(200, noise=0.02, seed=12)
    sm = LocalTPSSmoother(n_neighbors=16, n_select=60, random_state=0, **params).fit(noisy)
    n = noisy.shape[0]
    width = () if sm.estimators_ == [] else (2,)
    # neighbors_ is computed on access (nothing of size n * k is held)
    assert set(_ATTRIBUTES) - {"neighbors_"} <= set(vars(sm))
    assert sm.neighbors_.dtype.kind == "i"
    assert sm.smoothed_points_.shape == sm.normals_.shape == (n, 3)
    assert sm.rho_.shape == sm.degree_.shape == (n, *width)
    assert sm.rho_.dtype == np.float64 and sm.degree_.dtype.kind == "i"
    assert all(isinstance(k, int) for k in sm.selection_curves_)
    candidates = {1} if params.get("degree") == 1 else {1, 2}
    assert set(sm.selection_curves_) == set(sm.training_curves_) == candidates
    assert set(np.unique(sm.degree_)) <= candidates
    for curves in (sm.selection_curves_, sm.training_curves_):
        assert all(c.shape == sm.rhos_.shape for c in curves.values())
    if params.get("store_curves"):
        assert sm.curves_.shape == (n, 2, sm.rhos_.size)
    else:
        assert sm.curves_ is None
    assert sm.neighbors_.shape == (n, sm.n_neighbors_)
    assert isinstance(sm.n_passes_, int) and sm.pass_scores_.shape == (sm.n_passes_,)
    assert isinstance(sm.noise_estimate_, float) and sm.noise_estimate_ > 0
    assert len(sm.estimators_) in (0, 2)


def test_refit_leaves_no_stale_state():
    _, noisy = _height_field(200, noise=0.02, seed=12)
    sm = LocalTPSSmoother(n_neighbors=16, selection="local", store_curves=True, random_state=0)
    sm.fit(noisy)
    assert sm.curves_ is not None
    sm.set_params(selection="pooled", degree="average").fit(noisy)
    assert sm.curves_ is None and len(sm.estimators_) == 2
    sm.set_params(degree="auto").fit(noisy)
    assert sm.estimators_ == [] and sm.rho_.shape == (200,)
    fresh = LocalTPSSmoother(n_neighbors=16, random_state=0).fit(noisy)
    for name in _ATTRIBUTES:
        a, b = getattr(sm, name), getattr(fresh, name)
        if isinstance(a, dict):
            assert a.keys() == b.keys()
            for k in a:
                np.testing.assert_array_equal(a[k], b[k])
        else:
            np.testing.assert_array_equal(a, b)


def test_n_jobs_follows_joblib_parallel_config(hf_noisy):
    from joblib import parallel_config

    _, noisy = hf_noisy
    kw = dict(n_neighbors=15, criterion="bootstrap_loo", n_bootstraps=4, n_select=60, n_passes=1)
    ref = LocalTPSSmoother(random_state=0, **kw).fit(noisy[:300])
    with parallel_config(backend="threading", n_jobs=2):
        inside = LocalTPSSmoother(random_state=0, **kw).fit(noisy[:300])
    np.testing.assert_array_equal(inside.smoothed_points_, ref.smoothed_points_)


def test_transform_of_cloud_equals_fit_transform_after_two_passes(sphere_noisy):
    # transform finds each point's frame by its nearest *fitted* point, not
    # by the previous pass's smoothed cloud (tests/test_common.py's
    # check_transformer_general found the difference)
    _, noisy = sphere_noisy
    sm = LocalTPSSmoother(blend=False, n_neighbors=20, n_select=100, n_passes=2, random_state=0)
    out = sm.fit_transform(noisy)
    np.testing.assert_allclose(sm.transform(noisy), out, atol=1e-10)


def test_four_neighbors_are_refused_five_give_a_criterion_that_varies():
    # with 4 neighbors, leaving one out leaves the 3 points a plane
    # interpolates: every criterion is flat in rho, so rho would be arbitrary
    rng = np.random.default_rng(0)
    v = rng.normal(size=(300, 3))
    cloud = v / np.linalg.norm(v, axis=1)[:, None] + 0.02 * rng.normal(size=(300, 3))
    with pytest.raises(ValueError, match=r"'n_neighbors' parameter .* range \[5, inf\)"):
        LocalTPSSmoother(4).fit(cloud)
    sm = LocalTPSSmoother(5, degree=1, n_passes=1, blend=False, random_state=0).fit(cloud)
    assert np.ptp(sm.selection_curves_[1]) > 1e-6 * np.abs(sm.selection_curves_[1]).max()
