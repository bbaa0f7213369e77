"""LocalTPSSmoother's gradient normals, outlier scores and mask, and clouds
with a boundary and with uneven density."""

import numpy as np
import pytest

from skrbf._core._derivatives import stacked_gradient
from skrbf._core._kernel import polynomial_powers
from skrbf._core._multi import stacked_fits
from skrbf.surface import LocalTPSSmoother, _local


def _sphere(n, noise, seed):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return p, p + rng.normal(scale=noise, size=p.shape)


def _angles(a, b):
    return np.degrees(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", a, b)), 0.0, 1.0)))


@pytest.fixture(scope="module")
def sphere_fit():
    clean, noisy = _sphere(1500, 0.01, 0)
    sm = LocalTPSSmoother(30, n_select=200, random_state=0, blend=False).fit(noisy)
    return clean, noisy, sm


def test_normals_unit_outward_and_accurate(sphere_fit):
    clean, _, sm = sphere_fit
    n = sm.normals_
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    # consistently oriented: all outwards (the frames' orientation is kept)
    assert np.all(np.einsum("ij,ij->i", n, clean) > 0)
    assert np.all(np.einsum("ij,ij->i", n, sm.frame_normals_) > 0)
    # the exact normal of the unit sphere is the point itself
    grad_err = _angles(n, clean)
    pca_err = _angles(sm.frame_normals_, clean)
    assert grad_err.mean() < 3.0
    assert grad_err.mean() < 1.2 * pca_err.mean()


def test_stacked_gradient_against_finite_differences():
    rng = np.random.default_rng(3)
    P, n = 4, 16
    X = rng.uniform(-1, 1, size=(P, n, 2))
    y = np.cos(2 * X[..., 0]) * X[..., 1] + rng.normal(scale=0.05, size=(P, n))
    for degree in (1, 2):
        powers = polynomial_powers(2, degree)
        _, coef, poly, grad = stacked_fits(
            X, y, np.array([0.0, 1e-3, 0.1, 10.0]), degree, return_gradient=True
        )
        q = rng.uniform(-0.9, 0.9, size=(P, 5, 2))
        g = stacked_gradient(q, X, coef, poly, powers)
        # at the members the engine's gradient equals the direct one
        np.testing.assert_allclose(
            grad, stacked_gradient(X, X, coef, poly, powers), rtol=1e-10, atol=1e-12
        )

        def s(z, coef=coef, poly=poly, powers=powers):
            d2 = ((z[:, :, None, :] - X[:, None, :, :]) ** 2).sum(-1)
            with np.errstate(divide="ignore", invalid="ignore"):
                phi = np.where(d2 > 0, 0.5 * d2 * np.log(d2), 0.0)
            mono = np.stack([np.prod(z**p, axis=-1) for p in powers], axis=-1)
            return np.einsum("pqk,pk->pq", phi, coef) + np.einsum("pqm,pm->pq", mono, poly)

        eps = 1e-6
        for j in range(2):
            step = np.zeros(2)
            step[j] = eps
            fd = (s(q + step) - s(q - step)) / (2 * eps)
            np.testing.assert_allclose(g[..., j], fd, atol=1e-7)


def test_loo_residual_equals_refit_without_the_point():
    from skrbf import ThinPlateSplineRegressor

    rng = np.random.default_rng(5)
    P, n = 3, 20
    X = rng.uniform(-1, 1, size=(P, n, 2))
    y = np.sin(3 * X[..., 0]) + rng.normal(scale=0.05, size=(P, n))
    rho = np.array([0.0, 1e-2, 3.0])
    _, _, _, loo = stacked_fits(X, y, rho, 2, return_loo=True)
    for p in range(P):
        reg = ThinPlateSplineRegressor(rho=rho[p], degree=2).fit(X[p, 1:], y[p, 1:])
        assert loo[p] == pytest.approx(y[p, 0] - reg.predict(X[p, :1])[0], abs=1e-9)


def _outlier_cloud(seed, noise=0.01, n=2000, n_out=40):
    clean, noisy = _sphere(n, noise, seed)
    rng = np.random.default_rng(seed + 100)
    out = rng.choice(n, n_out, replace=False)
    sign = rng.choice([-1.0, 1.0], n_out)
    noisy[out] += clean[out] * (sign * rng.uniform(8, 20, n_out) * noise)[:, None]
    truth = np.zeros(n, dtype=bool)
    truth[out] = True
    return noisy, truth


def test_outliers_detected_with_few_false_positives():
    noisy, truth = _outlier_cloud(1)
    sm = LocalTPSSmoother(30, n_select=300, random_state=0)
    out = sm.fit_transform(noisy)
    assert out.shape == noisy.shape  # every row is returned
    assert sm.outlier_mask_.dtype == bool and sm.outlier_mask_.shape == (noisy.shape[0],)
    np.testing.assert_array_equal(sm.outlier_mask_, sm.outlier_score_ > sm.outlier_threshold)
    detection = sm.outlier_mask_[truth].mean()
    false_positive = sm.outlier_mask_[~truth].mean()
    assert detection >= 0.9, detection
    assert false_positive <= 0.02, false_positive


def test_outlier_threshold_changes_only_the_mask():
    noisy, _ = _outlier_cloud(2, n=800, n_out=10)
    a = LocalTPSSmoother(25, n_select=150, random_state=0).fit(noisy)
    b = LocalTPSSmoother(25, n_select=150, outlier_threshold=10.0, random_state=0).fit(noisy)
    np.testing.assert_array_equal(a.smoothed_points_, b.smoothed_points_)
    np.testing.assert_array_equal(a.outlier_score_, b.outlier_score_)
    assert b.outlier_mask_.sum() <= a.outlier_mask_.sum()
    np.testing.assert_array_equal(b.outlier_mask_, b.outlier_score_ > 10.0)
    with pytest.raises(ValueError, match="outlier_threshold"):
        LocalTPSSmoother(outlier_threshold=-1.0).fit(noisy)


def test_no_outliers_few_flagged():
    _, noisy = _sphere(1500, 0.01, 4)
    sm = LocalTPSSmoother(30, n_select=200, random_state=0).fit(noisy)
    assert sm.outlier_mask_.mean() < 0.02
    assert np.all(np.isfinite(sm.outlier_score_)) and np.all(sm.outlier_score_ >= 0)


# ------------------------------------------------ boundary and uneven density
def _square_patch(n, noise, seed):
    """A noisy curved square patch: a surface with a boundary (4 edges, 4 corners)."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, size=(n, 2))
    clean = np.column_stack([uv, 0.25 * np.cos(1.5 * uv[:, 0]) * np.cos(uv[:, 1])])
    return clean, clean + rng.normal(scale=noise, size=clean.shape)


def _patch_distance(p):
    return np.abs(p[:, 2] - 0.25 * np.cos(1.5 * p[:, 0]) * np.cos(p[:, 1]))


@pytest.mark.parametrize("blend", [False, True])
def test_boundary_patch_smoothed_also_at_the_edges(blend):
    clean, noisy = _square_patch(1500, 0.02, 0)
    sm = LocalTPSSmoother(30, n_select=300, blend=blend, random_state=0).fit(noisy)
    out = sm.smoothed_points_
    edge = np.abs(clean[:, :2]).max(axis=1) > 0.9  # the outer 5% band
    assert edge.sum() > 100
    for part in (edge, ~edge):
        assert _patch_distance(out[part]).mean() < 0.75 * _patch_distance(noisy[part]).mean()
    # normals point up (+z) everywhere, edges included, and are accurate
    assert np.all(sm.normals_[:, 2] > 0) or np.all(sm.normals_[:, 2] < 0)
    x, y = clean[:, 0], clean[:, 1]
    exact = np.column_stack(
        [
            0.375 * np.sin(1.5 * x) * np.cos(y),
            0.25 * np.cos(1.5 * x) * np.sin(y),
            np.ones_like(x),
        ]
    )
    exact /= np.linalg.norm(exact, axis=1, keepdims=True)
    assert _angles(sm.normals_, exact)[edge].mean() < 10.0
    assert sm.outlier_mask_[edge].mean() < 0.05


def test_uneven_density_half_sphere():
    # a half sphere sampled 10x more densely near its pole than near its rim
    rng = np.random.default_rng(7)
    n = 2500
    z = rng.uniform(0, 1, size=n) ** 0.35  # dense near z = 1
    t = rng.uniform(0, 2 * np.pi, n)
    r = np.sqrt(1 - z**2)
    clean = np.column_stack([r * np.cos(t), r * np.sin(t), z])
    noisy = clean + rng.normal(scale=0.01, size=clean.shape)
    sm = LocalTPSSmoother(30, n_select=300, random_state=0).fit(noisy)
    dist = np.abs(np.linalg.norm(sm.smoothed_points_, axis=1) - 1.0)
    base = np.abs(np.linalg.norm(noisy, axis=1) - 1.0)
    for part in (clean[:, 2] > 0.8, clean[:, 2] < 0.5):  # dense and sparse parts
        assert part.sum() > 100
        assert dist[part].mean() < 0.75 * base[part].mean()
    assert _angles(sm.normals_, clean).mean() < 6.0
    assert sm.outlier_mask_.mean() < 0.03


# ------------------------------------------------------------------ chunking
@pytest.mark.parametrize(
    "params",
    [{}, {"blend": True}, {"selection": "local", "degree": 1, "n_passes": 2}],
)
def test_chunked_equals_unchunked(params):
    _, noisy = _sphere(600, 0.02, 9)
    big = LocalTPSSmoother(20, n_select=100, random_state=0, **params).fit(noisy)
    small = LocalTPSSmoother(20, n_select=100, chunk_size=7, random_state=0, **params).fit(noisy)
    for name in ("smoothed_points_", "normals_", "outlier_score_", "rho_"):
        np.testing.assert_allclose(getattr(small, name), getattr(big, name), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(small.outlier_mask_, big.outlier_mask_)


# ---------------------------------------------------- bounded memory (issue 12)
def _arrays(obj, seen=None):
    """Every numpy array reachable from ``obj`` (attributes, tuples, dicts, lists)."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        yield obj
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _arrays(v, seen)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            yield from _arrays(v, seen)
    elif hasattr(obj, "__dict__") and type(obj).__module__.startswith("skrbf"):
        for v in vars(obj).values():
            yield from _arrays(v, seen)


@pytest.mark.parametrize(
    "params",
    [{}, {"blend": True}, {"selection": "local", "degree": 1, "n_passes": 2}, {"n_passes": 2}],
)
def test_streamed_neighborhoods_equal_held(monkeypatch, params):
    # above HOLD_NEIGHBORS_BYTES the neighborhoods are queried again chunk by
    # chunk instead of held: the same results, and the fitted smoother then
    # holds no array of size n * k (only O(1) numbers per point)
    from skrbf.surface import _frames

    _, noisy = _sphere(600, 0.02, 9)
    kw = dict(n_select=100, chunk_size=90, random_state=0, **params)
    held = LocalTPSSmoother(20, **kw).fit(noisy)
    assert held._pass.frames.neighborhoods.held is not None
    monkeypatch.setattr(_frames, "HOLD_NEIGHBORS_BYTES", 0)
    streamed = LocalTPSSmoother(20, **kw).fit(noisy)
    assert streamed._pass.frames.neighborhoods.held is None
    for name in ("smoothed_points_", "normals_", "frame_normals_", "outlier_score_", "rho_"):
        np.testing.assert_array_equal(getattr(streamed, name), getattr(held, name))
    np.testing.assert_array_equal(streamed.neighbors_, held.neighbors_)
    np.testing.assert_array_equal(streamed.transform(noisy[:50]), held.transform(noisy[:50]))
    a, b = streamed.local_surface(7), held.local_surface(7)
    np.testing.assert_array_equal(a["grid"], b["grid"])
    np.testing.assert_array_equal(a["points"], b["points"])
    largest = max(v.size for v in _arrays(streamed))
    assert largest <= 9 * noisy.shape[0] < 20 * noisy.shape[0]  # the frames' bases


def test_transform_refits_the_fits_of_fit():
    # fit keeps no fits: transform refits the neighborhoods it needs (and
    # keeps them, _fits) and gets the fitted cloud's own projections back
    _, noisy = _sphere(400, 0.02, 3)
    sm = LocalTPSSmoother(20, n_select=100, random_state=0, blend=False).fit(noisy)
    assert sm._fit_memo.done is None
    np.testing.assert_allclose(sm.transform(noisy), sm.smoothed_points_, rtol=0, atol=1e-12)
    # again from the kept fits: the same values
    np.testing.assert_array_equal(sm.transform(noisy[::-1]), sm.transform(noisy)[::-1])


def test_fits_without_normals_give_the_same_residuals(sphere_fit):
    # what the outlier scores need, without the gradients: the same bits
    _, _, sm = sphere_fit
    frames, sel, X = sm._pass.frames, sm._pass.selection, sm._data_scaled
    full = _local._fit_heights(frames, sel, X, 500)
    lean = _local._fit_heights(frames, sel, X, 500, normals=False)
    assert lean.normals is None and full.normals is not None
    for name in ("smoothed", "loo", "neighbor"):
        np.testing.assert_array_equal(getattr(lean, name), getattr(full, name))
