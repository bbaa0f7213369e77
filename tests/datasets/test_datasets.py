"""Tests of skrbf.datasets: the bunny, Franke's function, h and noise."""

import ast
import math
import sys
from pathlib import Path

import numpy as np
import pytest

import skrbf.datasets
from skrbf.datasets import (
    add_noise,
    franke,
    load_bunny,
    make_franke,
    make_surface_cloud,
    mean_nn_distance,
)

N_VERTICES = 35947
N_FACES = 69451
ALLOWED_IMPORTS = {"numpy", "scipy", "sklearn"}
SECTIONS = ("Parameters", "Returns", "Raises", "Examples")


@pytest.fixture(scope="module")
def bunny():
    return load_bunny()


# --------------------------------------------------------------------------
# The package stands apart from the rest of skrbf
# --------------------------------------------------------------------------


def test_datasets_imports_nothing_from_rest_of_skrbf():
    pkg_dir = Path(skrbf.datasets.__file__).parent
    sources = sorted(pkg_dir.glob("*.py"))
    assert len(sources) >= 4
    for source in sources:
        tree = ast.parse(source.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    top = alias.name.split(".")[0]
                    assert top in ALLOWED_IMPORTS or top in sys.stdlib_module_names, (source, top)
            elif isinstance(node, ast.ImportFrom):
                # Relative imports inside skrbf.datasets (level 1), and the
                # numerical core (level 2, skrbf._core: plain numpy, below
                # every estimator), which holds the one definition of h.
                if node.level == 2:
                    module = node.module or ""
                    assert module == "_core" or module.startswith("_core."), (source, module)
                    continue
                assert node.level <= 1, (source, node.module)
                if node.level == 0:
                    module = node.module or ""
                    assert not (module == "skrbf" or module.startswith("skrbf.")), source
                    top = module.split(".")[0]
                    assert top in ALLOWED_IMPORTS or top in sys.stdlib_module_names, (source, top)


def test_public_api():
    assert sorted(skrbf.datasets.__all__) == [
        "add_noise",
        "classic_function",
        "franke",
        "load_bunny",
        "make_classic",
        "make_franke",
        "make_surface_cloud",
        "mean_nn_distance",
    ]
    for name in skrbf.datasets.__all__:
        doc = getattr(skrbf.datasets, name).__doc__
        sections = ("Returns", "Examples") if name == "load_bunny" else SECTIONS
        for section in sections:
            assert f"{section}\n    ----" in doc, (name, section)


# --------------------------------------------------------------------------
# load_bunny
# --------------------------------------------------------------------------


def test_bunny_shapes_and_dtypes(bunny):
    assert bunny.vertices.shape == (N_VERTICES, 3)
    assert bunny.vertices.dtype == np.float64
    assert bunny.faces.shape == (N_FACES, 3)
    assert bunny.faces.dtype == np.int32
    assert np.isfinite(bunny.vertices).all()


def test_bunny_faces_index_range(bunny):
    faces = bunny.faces
    assert faces.min() == 0
    assert faces.max() == N_VERTICES - 1
    # No degenerate triangles.
    assert not np.any(
        (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    )


def test_bunny_bounding_box(bunny):
    extent = bunny.vertices.max(axis=0) - bunny.vertices.min(axis=0)
    assert extent == pytest.approx([0.155, 0.154, 0.121], abs=1e-3)
    # The coordinates are six-decimal text, so the extents are known exactly.
    assert extent == pytest.approx([0.155699, 0.154334, 0.120674], rel=1e-9)


def test_bunny_coordinates_are_six_decimal_values(bunny):
    # Exactly float() of six-decimal text: rounding to 6 decimals changes nothing.
    v = bunny.vertices
    assert np.array_equal(np.rint(v * 1e6) / 1e6, v)
    assert v[0].tolist() == [-0.03783, 0.12794, 0.004475]


def test_bunny_mean_nn_distance(bunny):
    h = mean_nn_distance(bunny.vertices)
    assert h == pytest.approx(0.0010035, abs=5e-8)


def test_bunny_vertices_distinct_but_xy_duplicated(bunny):
    v = bunny.vertices
    assert len(np.unique(v, axis=0)) == N_VERTICES
    assert len(np.unique(v[:, :2], axis=0)) < N_VERTICES


def test_bunny_returns_fresh_arrays(bunny):
    first = load_bunny()
    first.vertices[:] = 0.0
    first.faces[:] = 0
    second = load_bunny()
    assert np.array_equal(second.vertices, bunny.vertices)
    assert np.array_equal(second.faces, bunny.faces)
    assert np.any(second.vertices != 0)
    assert np.any(second.faces != 0)


def test_bunny_descr_credits_stanford(bunny):
    assert "The Stanford 3D Scanning Repository" in bunny.DESCR
    assert "Stanford University" in bunny.DESCR
    assert "Computer Graphics" in bunny.DESCR
    assert "The Stanford 3D Scanning Repository" in load_bunny.__doc__
    # Dictionary-like access, as for scikit-learn's Bunch.
    assert bunny["vertices"] is bunny.vertices


def test_bunny_data_file_is_in_package():
    data_dir = Path(skrbf.datasets.__file__).parent / "data"
    assert (data_dir / "bunny.npz").is_file()
    readme = (data_dir / "README.md").read_text(encoding="utf-8")
    assert "The Stanford 3D Scanning Repository" in readme
    assert "Stanford University Computer" in readme


# --------------------------------------------------------------------------
# franke and make_franke
# --------------------------------------------------------------------------


def test_franke_known_values():
    # Each value written out from the formula with 9x and 9y substituted.
    # (0, 0): 9x = 9y = 0.
    f00 = (
        0.75 * math.exp(-(4 + 4) / 4)
        + 0.75 * math.exp(-1 / 49 - 1 / 10)
        + 0.5 * math.exp(-(49 + 9) / 4)
        - 0.2 * math.exp(-16 - 49)
    )
    # (1, 1): 9x = 9y = 9.
    f11 = (
        0.75 * math.exp(-(49 + 49) / 4)
        + 0.75 * math.exp(-100 / 49 - 10 / 10)
        + 0.5 * math.exp(-(4 + 36) / 4)
        - 0.2 * math.exp(-25 - 4)
    )
    # (2/9, 2/9): the center of the first bump, 9x = 9y = 2.
    f_bump = (
        0.75 * math.exp(0.0)
        + 0.75 * math.exp(-9 / 49 - 3 / 10)
        + 0.5 * math.exp(-(25 + 1) / 4)
        - 0.2 * math.exp(-4 - 25)
    )
    # (4/9, 7/9): the center of the dip, 9x = 4, 9y = 7.
    f_dip = (
        0.75 * math.exp(-(4 + 25) / 4)
        + 0.75 * math.exp(-25 / 49 - 8 / 10)
        + 0.5 * math.exp(-(9 + 16) / 4)
        - 0.2 * math.exp(0.0)
    )
    X = [[0.0, 0.0], [1.0, 1.0], [2 / 9, 2 / 9], [4 / 9, 7 / 9]]
    np.testing.assert_allclose(franke(X), [f00, f11, f_bump, f_dip], rtol=1e-13)
    # A rounded cross-check of the first two.
    assert f00 == pytest.approx(0.76642, abs=1e-5)
    assert f11 == pytest.approx(0.03587, abs=1e-5)


def test_franke_shape_and_dtype():
    y = franke(np.zeros((7, 2), dtype=np.float32))
    assert y.shape == (7,)
    assert y.dtype == np.float64
    assert franke(np.empty((0, 2))).shape == (0,)


@pytest.mark.parametrize(
    "X",
    [np.zeros(2), np.zeros((3, 3)), np.zeros((3, 1)), np.zeros((2, 2, 2)), [["a", "b"]]],
)
def test_franke_bad_input(X):
    with pytest.raises(ValueError, match="X must be"):
        franke(X)


def test_make_franke_shapes_and_domain():
    X, y = make_franke(500, random_state=0)
    assert X.shape == (500, 2)
    assert y.shape == (500,)
    assert X.dtype == np.float64 and y.dtype == np.float64
    assert X.min() >= 0.0 and X.max() < 1.0
    # Uniform on the square: each coordinate has mean ~ 1/2.
    assert X.mean(axis=0) == pytest.approx([0.5, 0.5], abs=0.05)
    # No noise: y is the function exactly.
    assert np.array_equal(y, franke(X))


def test_make_franke_return_truth():
    X, y, y_true = make_franke(50, noise=0.2, random_state=1, return_truth=True)
    assert np.array_equal(y_true, franke(X))
    assert not np.array_equal(y, y_true)


def test_make_franke_reproducible():
    a = make_franke(100, noise=0.1, random_state=42)
    b = make_franke(100, noise=0.1, random_state=42)
    c = make_franke(100, noise=0.1, random_state=np.random.RandomState(42))
    d = make_franke(100, noise=0.1, random_state=43)
    for u, v, w in zip(a, b, c, strict=True):
        assert np.array_equal(u, v)
        assert np.array_equal(u, w)
    assert not np.array_equal(a[0], d[0])
    # random_state=None draws fresh points.
    assert not np.array_equal(make_franke(10)[0], make_franke(10)[0])


def test_make_franke_noise_scales_one_draw():
    X1, y1, t1 = make_franke(100, noise=0.1, random_state=3, return_truth=True)
    X2, y2, t2 = make_franke(100, noise=0.3, random_state=3, return_truth=True)
    X0, y0 = make_franke(100, random_state=3)
    assert np.array_equal(X1, X2) and np.array_equal(X1, X0)
    assert np.array_equal(y0, t1)
    np.testing.assert_allclose(y2 - t2, 3 * (y1 - t1), rtol=1e-12, atol=1e-15)


def test_make_franke_noise_sd():
    sd = 0.3
    n = 40_000
    _, y, y_true = make_franke(n, noise=sd, random_state=0, return_truth=True)
    e = y - y_true
    # The sample sd has standard error sd / sqrt(2 n) ~ 0.35% of sd.
    assert e.std() == pytest.approx(sd, rel=0.02)
    assert abs(e.mean()) < 4 * sd / math.sqrt(n)


@pytest.mark.parametrize(
    "kwargs, param",
    [
        ({"n_samples": 0}, "n_samples"),
        ({"n_samples": -5}, "n_samples"),
        ({"n_samples": 2.5}, "n_samples"),
        ({"n_samples": "10"}, "n_samples"),
        ({"n_samples": True}, "n_samples"),
        ({"n_samples": 10, "noise": -0.1}, "noise"),
        ({"n_samples": 10, "noise": float("nan")}, "noise"),
        ({"n_samples": 10, "noise": float("inf")}, "noise"),
        ({"n_samples": 10, "noise": "big"}, "noise"),
        ({"n_samples": 10, "random_state": "seed"}, "random_state"),
        ({"n_samples": 10, "return_truth": "yes"}, "return_truth"),
    ],
)
def test_make_franke_bad_arguments(kwargs, param):
    n_samples = kwargs.pop("n_samples")
    with pytest.raises(ValueError, match=f"'{param}' parameter"):
        make_franke(n_samples, **kwargs)


def test_make_franke_keyword_only():
    with pytest.raises(TypeError):
        make_franke(10, 0.1)


# --------------------------------------------------------------------------
# mean_nn_distance
# --------------------------------------------------------------------------


def test_mean_nn_distance_small_cases():
    assert mean_nn_distance([[0.0], [1.0]]) == 1.0
    # Nearest distances 2, 1, 1, 3.
    assert mean_nn_distance([[0, 0], [2, 0], [3, 0], [6, 0]]) == pytest.approx(1.75)
    # 3-D, integers accepted.
    assert mean_nn_distance([[0, 0, 0], [0, 0, 2], [5, 5, 5], [5, 5, 8]]) == pytest.approx(2.5)


def test_mean_nn_distance_duplicates_count_as_zero():
    # Nearest distances 0, 0, 1, 1.
    assert mean_nn_distance([[0, 0], [0, 0], [3, 0], [4, 0]]) == pytest.approx(0.5)
    assert mean_nn_distance(np.ones((5, 3))) == 0.0


def test_mean_nn_distance_matches_brute_force():
    rng = np.random.RandomState(0)
    P = rng.uniform(size=(300, 3))
    P[10] = P[20]  # one duplicate pair
    D = np.sqrt(((P[:, None, :] - P[None, :, :]) ** 2).sum(-1))
    np.fill_diagonal(D, np.inf)
    assert mean_nn_distance(P) == pytest.approx(D.min(axis=1).mean(), rel=1e-12)


def test_mean_nn_distance_grid_and_type():
    grid = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0)), axis=-1).reshape(-1, 2)
    h = mean_nn_distance(0.25 * grid)
    assert isinstance(h, float)
    assert h == pytest.approx(0.25)


@pytest.mark.parametrize(
    "points, match",
    [
        ([[1.0, 2.0]], "at least 2 points"),
        (np.empty((0, 3)), "at least 2 points"),
        (np.empty((4, 0)), "at least one coordinate"),
        ([1.0, 2.0, 3.0], "2-D"),
        (np.zeros((2, 2, 2)), "2-D"),
        ([[0.0, 0.0], [np.nan, 1.0]], "finite"),
        ([[0.0, 0.0], [np.inf, 1.0]], "finite"),
        ([["a", "b"], ["c", "d"]], "numeric"),
    ],
)
def test_mean_nn_distance_bad_input(points, match):
    with pytest.raises(ValueError, match=match):
        mean_nn_distance(points)


# --------------------------------------------------------------------------
# add_noise
# --------------------------------------------------------------------------


def _grid(n, spacing=1.0):
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n)), axis=-1).reshape(-1, 2)
    return spacing * g.astype(np.float64)


def test_add_noise_sd_is_level_times_h():
    points = _grid(200, spacing=0.01)  # 40,000 points, h = 0.01
    h = mean_nn_distance(points)
    assert h == pytest.approx(0.01)
    level = 2.0
    e = add_noise(points, level, random_state=0) - points
    # Each coordinate: sd level * h (standard error ~0.35%), mean 0.
    assert e.std(axis=0) == pytest.approx([level * h, level * h], rel=0.02)
    assert np.abs(e.mean(axis=0)).max() < 4 * level * h / math.sqrt(len(points))
    # Coordinates independent.
    assert abs(np.corrcoef(e.T)[0, 1]) < 0.03


def test_add_noise_bunny(bunny):
    v = bunny.vertices
    h = mean_nn_distance(v)
    e = add_noise(v, 0.5, random_state=1) - v
    assert e.std(axis=0) == pytest.approx([0.5 * h] * 3, rel=0.03)


def test_add_noise_returns_new_array():
    points = _grid(10)
    before = points.copy()
    out = add_noise(points, 1.0, random_state=0)
    assert out is not points
    assert np.array_equal(points, before)
    zero = add_noise(points, 0.0, random_state=0)
    assert zero is not points
    assert np.array_equal(zero, points)
    assert not np.shares_memory(zero, points)
    assert out.dtype == np.float64 and out.shape == points.shape


def test_add_noise_accepts_lists_and_int_level():
    out = add_noise([[0, 0], [1, 0], [0, 1]], 1, random_state=0)
    assert out.shape == (3, 2)
    assert out.dtype == np.float64


def test_add_noise_reproducible():
    points = _grid(10)
    a = add_noise(points, 1.0, random_state=7)
    b = add_noise(points, 1.0, random_state=7)
    c = add_noise(points, 1.0, random_state=np.random.RandomState(7))
    d = add_noise(points, 1.0, random_state=8)
    assert np.array_equal(a, b) and np.array_equal(a, c)
    assert not np.array_equal(a, d)
    # Same seed, other level: the same draw, scaled.
    np.testing.assert_allclose(add_noise(points, 3.0, random_state=7) - points, 3 * (a - points))


@pytest.mark.parametrize(
    "level, random_state, param",
    [
        (-1.0, None, "level"),
        (float("nan"), None, "level"),
        (float("inf"), None, "level"),
        ("high", None, "level"),
        (1.0, "seed", "random_state"),
    ],
)
def test_add_noise_bad_arguments(level, random_state, param):
    with pytest.raises(ValueError, match=f"'{param}' parameter"):
        add_noise(_grid(3), level, random_state=random_state)


@pytest.mark.parametrize(
    "points, match",
    [
        ([[1.0, 2.0]], "at least 2 points"),
        ([1.0, 2.0, 3.0], "2-D"),
        ([[0.0, 0.0], [np.nan, 1.0]], "finite"),
        (3.0, "points"),
    ],
)
def test_add_noise_bad_points(points, match):
    with pytest.raises(ValueError, match=match):
        add_noise(points, 1.0)


# --------------------------------------------------------------------------
# make_surface_cloud
# --------------------------------------------------------------------------
SHAPES = ("sphere", "torus", "cap")


def _brute_force_distance(shape, queries, n=400_000):
    """Distance to a dense sample of the surface: an upper bound within its spacing."""
    from scipy.spatial import cKDTree

    dense = make_surface_cloud(shape, n, random_state=99).points
    return cKDTree(dense).query(queries)[0]


@pytest.mark.parametrize("shape", SHAPES)
def test_surface_cloud_points_normals_distance(shape):
    cloud = make_surface_cloud(shape, 3000, random_state=0)
    P, N = cloud.points, cloud.normals
    assert P.shape == N.shape == (3000, 3) and P.dtype == N.dtype == np.float64
    assert cloud.shape == shape and "3000 points" in cloud.DESCR
    assert cloud.distance(P).max() < 1e-12  # on the surface
    np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0, atol=1e-12)
    # moving along the normal moves away from the surface by as much (small steps)
    for t in (0.01, -0.01):
        np.testing.assert_allclose(cloud.distance(P + t * N), abs(t), atol=1e-12)
    # outward: the normal points away from the centre of the sphere / the tube
    if shape == "torus":
        rho = np.hypot(P[:, 0], P[:, 1])
        centre = np.column_stack([P[:, 0] / rho, P[:, 1] / rho, np.zeros(3000)])
        assert np.all(np.einsum("ij,ij->i", P - centre, N) > 0)
    else:
        assert np.all(np.einsum("ij,ij->i", P, N) > 0)


@pytest.mark.parametrize("shape", SHAPES)
def test_surface_cloud_distance_matches_a_dense_sample(shape):
    rng = np.random.default_rng(1)
    queries = rng.uniform(-1.6, 1.6, size=(300, 3))
    exact = make_surface_cloud(shape, 10, random_state=0).distance(queries)
    dense = _brute_force_distance(shape, queries)
    assert np.all(exact <= dense + 1e-12)  # the exact distance is the smallest
    np.testing.assert_allclose(exact, dense, atol=0.01)  # and the dense sample gets close


def test_cap_has_a_boundary():
    cap = make_surface_cloud("cap", 20000, random_state=0)
    z = cap.points[:, 2]
    assert z.min() >= 0.5 and z.max() <= 1.0
    assert z.min() < 0.5005  # points reach the boundary circle z = 0.5
    # uniform by area: z is uniform on [0.5, 1] for a spherical cap
    hist, _ = np.histogram(z, bins=5, range=(0.5, 1.0))
    np.testing.assert_allclose(hist / 20000, 0.2, atol=0.015)
    # beyond the boundary the nearest point of the cap is on the circle
    np.testing.assert_allclose(cap.distance([[0.0, 0.0, -1.0]]), np.sqrt(3.0))
    np.testing.assert_allclose(cap.distance([[0.0, 0.0, 0.0]]), 1.0)


def test_torus_is_uniform_by_area():
    torus = make_surface_cloud("torus", 40000, random_state=0)
    P = torus.points
    v = np.arctan2(P[:, 2], np.hypot(P[:, 0], P[:, 1]) - 1.0)  # angle around the tube
    outer = np.mean(np.abs(v) < np.pi / 2)
    # area of the outer half over the whole: (pi R + 2 r) / (2 pi R) with R = 1, r = 0.3
    assert outer == pytest.approx((np.pi + 0.6) / (2 * np.pi), abs=0.01)


@pytest.mark.parametrize("shape", SHAPES)
def test_surface_cloud_uneven_density(shape):
    even = make_surface_cloud(shape, 20000, random_state=0)
    uneven = make_surface_cloud(shape, 20000, density_ratio=9.0, random_state=0)
    assert uneven.distance(uneven.points).max() < 1e-12
    assert "density ratio 9" in uneven.DESCR
    # count the points in thin slabs at either side: their ratio grows by ~9 over the even one
    half = np.abs(even.points[:, 0]).max()

    def side_ratio(P):
        return np.sum(P[:, 0] > 0.6 * half) / np.sum(P[:, 0] < -0.6 * half)

    assert side_ratio(even.points) == pytest.approx(1.0, rel=0.15)
    # density 1 + 8 t; in the slabs t is 0.8-1 and 0-0.2: mean density ratio ~ 8.2/1.8
    assert 3.5 < side_ratio(uneven.points) / side_ratio(even.points) < 6.0


def test_surface_cloud_reproducible():
    a = make_surface_cloud("torus", 100, random_state=3)
    b = make_surface_cloud("torus", 100, random_state=3)
    c = make_surface_cloud("torus", 100, random_state=4)
    assert np.array_equal(a.points, b.points) and not np.array_equal(a.points, c.points)
    rs = np.random.RandomState(0)
    assert make_surface_cloud("sphere", 5, random_state=rs).points.shape == (5, 3)


@pytest.mark.parametrize(
    ("kwargs", "param"),
    [
        ({"shape": "cube"}, "shape"),
        ({"shape": "sphere", "n_points": 1}, "n_points"),
        ({"shape": "sphere", "n_points": 2.5}, "n_points"),
        ({"shape": "sphere", "density_ratio": 0.5}, "density_ratio"),
        ({"shape": "sphere", "random_state": "seed"}, "random_state"),
    ],
)
def test_surface_cloud_bad_arguments(kwargs, param):
    with pytest.raises(ValueError, match=f"'{param}' parameter of make_surface_cloud"):
        make_surface_cloud(**kwargs)


def test_surface_cloud_distance_checks_its_input():
    cloud = make_surface_cloud("sphere", 10, random_state=0)
    with pytest.raises(ValueError, match=r"points must have shape \(n_points, 3\)"):
        cloud.distance(np.zeros((4, 2)))
