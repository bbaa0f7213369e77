"""Neighborhoods, PCA frames, local coordinates and normal orientation."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from skrbf.surface._frames import (
    local_frames,
    neighborhoods,
    orient_normals,
    self_first,
    to_local,
    to_world,
)


def _sphere(n, seed=0, radius=1.0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    return radius * p / np.linalg.norm(p, axis=1, keepdims=True)


def _height_field(n, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, size=(n, 2))
    clean = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0])])
    return clean + rng.normal(scale=noise, size=clean.shape)


@pytest.fixture(scope="module")
def cloud():
    return _height_field(400, noise=0.01, seed=1)


def test_neighborhoods_match_brute_force(cloud):
    k = 12
    idx, dist = neighborhoods(cloud, k)
    assert idx.shape == dist.shape == (cloud.shape[0], k)
    d_all = np.linalg.norm(cloud[:, None, :] - cloud[None, :, :], axis=2)
    expect = np.sort(d_all, axis=1)[:, :k]
    np.testing.assert_allclose(dist, expect, atol=1e-12)
    np.testing.assert_array_equal(idx[:, 0], np.arange(cloud.shape[0]))
    np.testing.assert_allclose(np.take_along_axis(d_all, idx, axis=1), dist, atol=1e-12)


def test_pca_normal_is_least_variance_direction(cloud):
    k = 15
    idx, _ = neighborhoods(cloud, k)
    origin, basis, radius = local_frames(cloud, idx)
    for i in range(0, cloud.shape[0], 7):
        nb = cloud[idx[i]]
        centroid = nb.mean(axis=0)
        np.testing.assert_allclose(origin[i], centroid, atol=1e-14)
        _, s, vt = np.linalg.svd(nb - centroid)
        # principal directions by decreasing variance, up to sign
        for row in range(3):
            assert abs(np.dot(basis[i, row], vt[row])) == pytest.approx(1.0, abs=1e-8)
        # the normal minimises the variance of the projections
        var = ((nb - centroid) @ basis[i].T).var(axis=0)
        assert var[2] == pytest.approx((s[2] ** 2) / k, rel=1e-8)
        assert var[0] >= var[1] >= var[2]
        assert radius[i] == pytest.approx(np.linalg.norm(nb - centroid, axis=1).max(), rel=1e-14)


def test_basis_orthonormal_and_right_handed(cloud):
    idx, _ = neighborhoods(cloud, 10)
    _, basis, _ = local_frames(cloud, idx)
    eye = np.einsum("nij,nkj->nik", basis, basis)
    np.testing.assert_allclose(eye, np.broadcast_to(np.eye(3), eye.shape), atol=1e-12)
    np.testing.assert_allclose(np.cross(basis[:, 0], basis[:, 1]), basis[:, 2], atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(basis), 1.0, atol=1e-12)


def test_local_world_round_trip(cloud):
    idx, _ = neighborhoods(cloud, 20)
    origin, basis, radius = local_frames(cloud, idx)
    local = to_local(cloud, idx, origin, basis, radius)
    assert local.shape == (cloud.shape[0], 20, 3)
    # local coordinates are scaled by the radius: the farthest member at distance 1
    np.testing.assert_allclose(np.linalg.norm(local, axis=2).max(axis=1), 1.0, rtol=1e-12)
    # and centered: the centroid is the origin
    np.testing.assert_allclose(local.mean(axis=1), 0.0, atol=1e-13)
    back = to_world(local, origin, basis, radius)
    np.testing.assert_allclose(back, cloud[idx], atol=1e-13)
    # an independent local coordinate for one point
    i = 5
    expect = (cloud[idx[i]] - origin[i]) @ basis[i].T / radius[i]
    np.testing.assert_allclose(local[i], expect, atol=1e-13)


def test_to_world_accepts_grid_shapes(cloud):
    idx, _ = neighborhoods(cloud, 8)
    origin, basis, radius = local_frames(cloud, idx)
    grid = np.random.default_rng(0).normal(size=(cloud.shape[0], 4, 5, 3))
    out = to_world(grid, origin, basis, radius)
    assert out.shape == grid.shape
    i, a, b = 3, 2, 4
    expect = origin[i] + radius[i] * grid[i, a, b] @ basis[i]
    np.testing.assert_allclose(out[i, a, b], expect, atol=1e-13)


def test_radius_of_coincident_points_is_one():
    pts = np.vstack([np.zeros((5, 3)), np.eye(3) + 10.0])
    idx = np.arange(5)[None, :].repeat(5, axis=0)
    _, basis, radius = local_frames(pts, idx)
    np.testing.assert_array_equal(radius, 1.0)
    assert np.all(np.isfinite(basis))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_orient_normals_sphere_outward(seed):
    pts = _sphere(800, seed=seed, radius=2.0)
    idx, _ = neighborhoods(pts, 12)
    _, basis, _ = local_frames(pts, idx)
    rng = np.random.default_rng(seed + 10)
    normals = basis[:, 2] * rng.choice([-1.0, 1.0], size=(pts.shape[0], 1))
    # the random signs really disagree before orientation
    assert 0 < np.sum(np.einsum("ij,ij->i", normals, pts) > 0) < pts.shape[0]
    flip = orient_normals(pts, normals, idx)
    assert flip.dtype == bool and flip.shape == (pts.shape[0],)
    oriented = np.where(flip[:, None], -normals, normals)
    assert np.all(np.einsum("ij,ij->i", oriented, pts) > 0)


def test_orient_normals_plane():
    rng = np.random.default_rng(3)
    # a tilted plane: normal (a, b, c) with c > 0
    n_true = np.array([0.3, -0.2, 1.0])
    n_true /= np.linalg.norm(n_true)
    e1 = np.cross(n_true, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n_true, e1)
    uv = rng.uniform(-1, 1, size=(500, 2))
    pts = uv[:, :1] * e1 + uv[:, 1:] * e2 + 0.5
    idx, _ = neighborhoods(pts, 10)
    _, basis, _ = local_frames(pts, idx)
    np.testing.assert_allclose(np.abs(basis[:, 2] @ n_true), 1.0, atol=1e-10)
    normals = basis[:, 2] * rng.choice([-1.0, 1.0], size=(500, 1))
    flip = orient_normals(pts, normals, idx)
    oriented = np.where(flip[:, None], -normals, normals)
    # consistent, and upwards (the highest point's normal points up)
    np.testing.assert_allclose(oriented @ n_true, 1.0, atol=1e-10)


def test_orient_normals_each_component_seeded():
    # two separate sphere patches far apart: both oriented outward
    a = _sphere(400, seed=4)
    b = _sphere(400, seed=5) + np.array([50.0, 0, 0])
    pts = np.vstack([a, b])
    centers = np.vstack([np.zeros((400, 3)), np.tile([50.0, 0, 0], (400, 1))])
    idx, _ = neighborhoods(pts, 10)
    _, basis, _ = local_frames(pts, idx)
    normals = basis[:, 2] * np.random.default_rng(6).choice([-1.0, 1.0], size=(800, 1))
    flip = orient_normals(pts, normals, idx)
    oriented = np.where(flip[:, None], -normals, normals)
    assert np.all(np.einsum("ij,ij->i", oriented, pts - centers) > 0)


def test_orient_normals_a_stray_highest_point_does_not_overturn_the_cloud():
    # one stray point above the sphere is the highest; its normal (as a PCA
    # normal from surface points below it would be) about horizontal and
    # against its tree neighbor's: seeding on it alone turned every normal inward
    sphere = _sphere(800, seed=7)
    pts = np.vstack([sphere, [[1.5, 0.0, 1.2]]])
    idx, _ = neighborhoods(pts, 12)
    _, basis, _ = local_frames(pts, idx)
    normals = basis[:, 2] * np.random.default_rng(8).choice([-1.0, 1.0], size=(801, 1))
    normals[-1] = np.array([-1.0, 0.0, 0.05]) / np.hypot(1.0, 0.05)
    flip = orient_normals(pts, normals, idx)
    oriented = np.where(flip[:, None], -normals, normals)
    assert np.all(np.einsum("ij,ij->i", oriented[:800], sphere) > 0)


def test_self_first_with_exact_duplicates():
    rng = np.random.default_rng(0)
    base = rng.uniform(size=(60, 3))
    # every point of the first ten appears three times; point 10 six times
    pts = np.vstack([base, base[:10], base[:10], np.repeat(base[10:11], 5, axis=0)])
    k = 4
    _, raw = cKDTree(pts).query(pts, k=k)
    idx = self_first(raw.copy())
    n = pts.shape[0]
    np.testing.assert_array_equal(idx[:, 0], np.arange(n))
    # rows stay duplicate-free and keep the same distances to the point
    for i in range(n):
        assert len(set(idx[i])) == k
        d_new = np.sort(np.linalg.norm(pts[idx[i]] - pts[i], axis=1))
        d_old = np.sort(np.linalg.norm(pts[raw[i]] - pts[i], axis=1))
        np.testing.assert_allclose(d_new, d_old, atol=0)
    # the test really exercised twin-first rows and rows without the point itself
    assert np.any(raw[:, 0] != np.arange(n))
    assert any(i not in raw[i] for i in range(n))


def test_self_first_noop_without_duplicates(cloud):
    idx, _ = neighborhoods(cloud, 9)
    out = self_first(idx.copy())
    np.testing.assert_array_equal(out, idx)


def _pill(n, radius, half_thickness, rng):
    """Points and outward normals on a thin disc with a half-torus rim (an "ear")."""
    g = half_thickness
    flat, rim = 2 * np.pi * radius**2, 2 * np.pi * radius * np.pi * g
    on_flat = rng.uniform(size=n) < flat / (flat + rim)
    pts, nrm = np.empty((n, 3)), np.empty((n, 3))
    m = int(on_flat.sum())
    r, t = radius * np.sqrt(rng.uniform(size=m)), rng.uniform(0, 2 * np.pi, m)
    side = np.where(rng.uniform(size=m) < 0.5, 1.0, -1.0)
    pts[on_flat] = np.column_stack([r * np.cos(t), r * np.sin(t), side * g])
    nrm[on_flat] = np.column_stack([0 * r, 0 * r, side])
    phi, t = rng.uniform(-np.pi / 2, np.pi / 2, n - m), rng.uniform(0, 2 * np.pi, n - m)
    rr = radius + g * np.cos(phi)
    pts[~on_flat] = np.column_stack([rr * np.cos(t), rr * np.sin(t), g * np.sin(phi)])
    nrm[~on_flat] = np.column_stack([np.cos(phi) * np.cos(t), np.cos(phi) * np.sin(t), np.sin(phi)])
    return pts, nrm


def test_orientation_does_not_jump_across_a_thin_part():
    # the two faces of a thin disc are 9 point spacings apart: inside the
    # 50-neighbor neighborhoods, but not linked by the orientation graph
    # (ORIENT_NEIGHBORS), so each face keeps its outward normal
    from skrbf.surface._frames import ORIENT_NEIGHBORS, build_frames

    pts, outward = _pill(6000, 1.0, 0.08, np.random.default_rng(0))
    frames = build_frames(pts, pts, 50)
    wrong = np.einsum("ij,ij->i", frames.basis[:, 2], outward) < 0
    assert wrong.mean() < 0.005
    # the full neighborhood graph would link the faces and orient one inwards
    idx = frames.neighborhoods.rows(np.arange(len(pts)))
    assert ORIENT_NEIGHBORS < idx.shape[1] - 1
    normals = frames.basis[:, 2]
    flip = orient_normals(pts, normals, idx)
    oriented = np.where(flip[:, None], -normals, normals)
    assert (np.einsum("ij,ij->i", oriented, outward) < 0).mean() > 0.3


def test_build_frames_takes_its_threads_outside_the_blas_limit(monkeypatch):
    # the thread count follows the BLAS limit in force when build_frames is
    # called, not the one-thread limit it sets around its own chunks
    from skrbf._core._kernel import default_n_threads
    from skrbf.surface import _frames

    used = []
    run = _frames.ordered_map
    monkeypatch.setattr(
        _frames, "ordered_map", lambda work, starts, n: used.append(n) or run(work, starts, n)
    )
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(size=(300, 2)), rng.normal(scale=0.01, size=300)])
    _frames.build_frames(pts, pts, 10)
    assert used == [default_n_threads()]
    _frames.build_frames(pts, pts, 10, n_threads=3)
    assert used[-1] == 3


def test_build_frames_does_not_depend_on_its_tasks(monkeypatch):
    # the frames go in tasks of FRAME_TASK rows, the blend weight sums by
    # chunks of FRAME_CHUNK: other task sizes give the same bits
    from skrbf.surface import _frames, _local

    rng = np.random.default_rng(1)
    p = rng.normal(size=(2500, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    weights = _local._blend_weights
    monkeypatch.setattr(_frames, "FRAME_CHUNK", 1024)
    monkeypatch.setattr(_frames, "FRAME_TASK", 1024)
    ref = _frames.build_frames(p, p, 12, member_weights=weights, n_threads=1)
    for task in (512, 256, 64):
        monkeypatch.setattr(_frames, "FRAME_TASK", task)
        for threads in (1, 2):
            got = _frames.build_frames(p, p, 12, member_weights=weights, n_threads=threads)
            for a, b in zip(ref[1:], got[1:], strict=True):
                np.testing.assert_array_equal(a, b)
