"""Point-to-triangle-mesh distances."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from skrbf.datasets import load_bunny, mean_nn_distance
from skrbf.surface import distance_to_mesh

TRI = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
FACE = np.array([[0, 1, 2]])


@pytest.mark.parametrize(
    "point, expect",
    [
        ((0.2, 0.3, 0.7), 0.7),  # above the interior
        ((0.2, 0.3, -0.4), 0.4),  # below it
        ((0.25, 0.25, 0.0), 0.0),  # on the face
        ((0.5, -0.3, 0.4), 0.5),  # beside edge AB: foot (0.5, 0, 0)
        ((-0.6, 0.3, 0.8), 1.0),  # beside edge AC: foot (0, 0.3, 0)
        ((1.0, 1.0, 0.2), np.sqrt(0.5 + 0.04)),  # beside edge BC: foot (0.5, 0.5, 0)
        ((-0.3, -0.4, 0.0), 0.5),  # near vertex A
        ((1.3, -0.2, 0.1), np.sqrt(0.09 + 0.04 + 0.01)),  # near vertex B
        ((-0.2, 1.5, -0.3), np.sqrt(0.04 + 0.25 + 0.09)),  # near vertex C
        ((2.0, 0.0, 0.0), 1.0),  # on the line of AB, beyond B
    ],
)
def test_single_triangle_hand_computed(point, expect):
    d = distance_to_mesh([point], TRI, FACE, n_candidates=3)
    assert d.shape == (1,)
    assert d[0] == pytest.approx(expect, abs=1e-14)


def test_orientation_and_vertex_order_do_not_matter():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(200, 3))
    d0 = distance_to_mesh(q, TRI, FACE, n_candidates=3)
    for face in ([0, 2, 1], [1, 2, 0], [2, 1, 0]):
        np.testing.assert_allclose(distance_to_mesh(q, TRI, [face], n_candidates=3), d0, atol=1e-14)
    # a rigid motion of points and mesh together leaves distances unchanged
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    t = rng.normal(size=3)
    moved = distance_to_mesh(q @ R.T + t, TRI @ R.T + t, FACE, n_candidates=3)
    np.testing.assert_allclose(moved, d0, atol=1e-12)


def test_two_triangles_square():
    # the unit square as two triangles; the nearer triangle wins
    V = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2], [0, 2, 3]])
    q = np.array(
        [[0.9, 0.1, 0.3], [0.1, 0.9, -0.2], [0.5, 0.5, 1.0], [1.5, 1.5, 0.0], [0.5, 2.0, 0.0]]
    )
    expect = [0.3, 0.2, 1.0, np.sqrt(0.5), 1.0]
    np.testing.assert_allclose(distance_to_mesh(q, V, F, n_candidates=4), expect, atol=1e-14)


def test_fallback_to_nearest_vertex_without_incident_triangles():
    V = np.vstack([TRI, [[10.0, 10.0, 10.0]]])  # vertex 3 belongs to no triangle
    d = distance_to_mesh([[10.0, 10.0, 11.0]], V, FACE, n_candidates=1)
    assert d[0] == pytest.approx(1.0)


def test_bad_shapes():
    with pytest.raises(ValueError, match="points and vertices"):
        distance_to_mesh(np.zeros((3, 2)), TRI, FACE)
    with pytest.raises(ValueError, match="points and vertices"):
        distance_to_mesh(np.zeros((3, 3)), TRI[:, :2], FACE)
    with pytest.raises(ValueError, match="faces"):
        distance_to_mesh(np.zeros((3, 3)), TRI, [0, 1, 2])


def _brute_force(p, V, F):
    """Exact distance from one point to every triangle (independent formulae)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]

    def seg(a, b):
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum((ab**2).sum(1), 1e-300), 0, 1)
        return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)

    best = np.minimum(np.minimum(seg(a, b), seg(b, c)), seg(c, a))
    n = np.cross(b - a, c - a)
    area2 = np.linalg.norm(n, axis=1)
    ok = area2 > 1e-30
    n = n[ok] / area2[ok, None]
    h = np.einsum("ij,ij->i", p - a[ok], n)
    foot = p - h[:, None] * n
    # inside test: the foot is on the inner side of all three edges
    inside = np.ones(ok.sum(), dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(v[ok] - u[ok], foot - u[ok]), n) >= 0
    face_d = np.where(inside, np.abs(h), np.inf)
    best[ok] = np.minimum(best[ok], face_d)
    return best.min()


@pytest.fixture(scope="module")
def bunny():
    b = load_bunny()
    used = np.unique(b.faces)
    rng = np.random.default_rng(0)
    sample = rng.choice(used, 2000, replace=False)
    return b.vertices, b.faces, used, sample


def test_bunny_clean_vertices_on_surface(bunny):
    V, F, _, sample = bunny
    d = distance_to_mesh(V[sample], V, F)
    assert d.max() < 1e-12


def test_bunny_noisy_distances(bunny):
    V, F, used, sample = bunny
    h = mean_nn_distance(V)
    sigma = 0.5 * h
    rng = np.random.default_rng(1)
    noisy = V[sample] + rng.normal(scale=sigma, size=(sample.size, 3))
    d = distance_to_mesh(noisy, V, F)
    # distance to the surface ~ |normal component of the noise|: mean sigma sqrt(2/pi)
    assert 0.6 * sigma < d.mean() < 1.0 * sigma
    assert d.max() < 5 * sigma
    # never farther than the nearest vertex on the mesh (any point of a triangle)
    d_vertex = cKDTree(V[used]).query(noisy)[0]
    assert np.all(d <= d_vertex + 1e-15)
    assert np.mean(d < d_vertex - 1e-12) > 0.5
    # and equal to an exhaustive search over all triangles on a few points
    for i in range(0, sample.size, 200):
        assert d[i] == pytest.approx(_brute_force(noisy[i], V, F), rel=1e-9, abs=1e-15)


@pytest.mark.parametrize(
    "faces, match",
    [
        ([[0, 1, 5]], r"integer vertex indices in \[0, 3\)"),
        ([[0, 1, -1]], r"integer vertex indices in \[0, 3\)"),
        ([[0, 1, 1.5]], r"integer vertex indices in \[0, 3\)"),
        (np.empty((0, 3), dtype=int), "at least one triangle"),
    ],
)
def test_bad_faces(faces, match):
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(ValueError, match=match):
        distance_to_mesh([[0.2, 0.2, 0.5]], V, np.array(faces))


def test_bad_points_and_candidates():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])
    with pytest.raises(ValueError, match="finite"):
        distance_to_mesh([[np.nan, 0, 0]], V, F)
    with pytest.raises(ValueError, match="n_candidates must be an integer >= 1"):
        distance_to_mesh([[0, 0, 1.0]], V, F, n_candidates=0)
    with pytest.raises(TypeError, match="n_candidates must be an integer >= 1"):
        distance_to_mesh([[0, 0, 1.0]], V, F, n_candidates=2.5)
    with pytest.raises(ValueError, match="at least one vertex"):
        distance_to_mesh([[0, 0, 1.0]], np.empty((0, 3)), np.empty((0, 3), dtype=int))
