"""LocalTPSSmoother on awkward but valid input (issue 10): repeated points,
clouds with no surface, bad indices, criteria undefined on the grid, small
neighborhoods under the bootstrap."""

import numpy as np
import pytest

from skrbf.surface import LocalTPSSmoother

PARAMS = dict(n_neighbors=20, n_select=100, n_passes=1, random_state=0, blend=False)


@pytest.fixture(scope="module")
def slab():
    """300 points of a thin, gently curved slab."""
    rng = np.random.default_rng(0)
    uv = rng.uniform(-1, 1, size=(300, 2))
    return np.column_stack([uv, 0.1 * uv[:, 0] ** 2 + 0.01 * rng.normal(size=300)])


@pytest.fixture(scope="module")
def slab_smoothed(slab):
    return LocalTPSSmoother(**PARAMS).fit(slab)


def test_point_repeated_more_than_a_neighborhood_holds(slab, slab_smoothed):
    # 17 copies of P[0] used to fill whole neighborhoods: IndexError deep in
    # the core. Duplicates are merged: the distinct points are smoothed and
    # every row gets its point's result.
    X = np.vstack([slab, np.repeat(slab[:1], 16, axis=0)])
    sm = LocalTPSSmoother(**PARAMS).fit(X)
    out = sm.smoothed_points_
    assert out.shape == X.shape
    np.testing.assert_array_equal(out[:300], slab_smoothed.smoothed_points_)
    np.testing.assert_array_equal(out[300:], np.repeat(out[:1], 16, axis=0))
    np.testing.assert_array_equal(sm.normals_[300:], np.repeat(sm.normals_[:1], 16, axis=0))
    # neighbors_ index input rows (a duplicate by its first occurrence)
    assert sm.neighbors_.shape == (316, 20)
    assert sm.neighbors_.max() < 300
    np.testing.assert_array_equal(sm.neighbors_[:300], slab_smoothed.neighbors_)
    np.testing.assert_array_equal(sm.neighbors_[305], sm.neighbors_[0])
    np.testing.assert_array_equal(sm.transform(X[:20]), slab_smoothed.transform(X[:20]))
    np.testing.assert_array_equal(
        sm.local_surface(310, 5)["grid"], slab_smoothed.local_surface(0, 5)["grid"]
    )


def test_every_point_repeated(slab, slab_smoothed):
    X = np.repeat(slab, 10, axis=0)
    out = LocalTPSSmoother(**PARAMS).fit_transform(X)
    np.testing.assert_array_equal(out, np.repeat(slab_smoothed.smoothed_points_, 10, axis=0))


@pytest.mark.parametrize("selection", ["pooled", "local"])
def test_duplicates_per_point_attributes(slab, selection):
    X = np.vstack([slab[:120], slab[:30]])
    params = dict(PARAMS, selection=selection, store_curves=True)
    sm = LocalTPSSmoother(**params).fit(X)
    ref = LocalTPSSmoother(**params).fit(slab[:120])
    np.testing.assert_array_equal(sm.smoothed_points_[120:], sm.smoothed_points_[:30])
    np.testing.assert_array_equal(sm.smoothed_points_[:120], ref.smoothed_points_)
    if selection == "local":
        assert sm.rho_.shape == (150,)
        np.testing.assert_array_equal(sm.rho_[120:], sm.rho_[:30])
        np.testing.assert_array_equal(sm.curves_[120:], sm.curves_[:30])


def test_all_points_identical():
    with pytest.raises(ValueError, match="1 distinct among 50.*identical"):
        LocalTPSSmoother(n_neighbors=20).fit(np.ones((50, 3)))


def test_too_few_distinct_points(slab):
    X = np.repeat(slab[:10], 5, axis=0)
    with pytest.raises(ValueError, match="n_neighbors=20 needs at least that many distinct"):
        LocalTPSSmoother(n_neighbors=20).fit(X)


def test_collinear_cloud_has_no_surface():
    line = np.column_stack([np.linspace(0, 1, 60), 2 * np.linspace(0, 1, 60), np.zeros(60)])
    with pytest.raises(ValueError, match="collinear"):
        LocalTPSSmoother(n_neighbors=20).fit(line)


@pytest.mark.parametrize(
    "index, error, match",
    [
        (-1, ValueError, r"index must be in \[0, 300\)"),
        (300, ValueError, r"index must be in \[0, 300\)"),
        (2.5, TypeError, "index must be an integer"),
        ("3", TypeError, "index must be an integer"),
        (True, TypeError, "index must be an integer"),
    ],
)
def test_local_surface_bad_index(slab_smoothed, index, error, match):
    with pytest.raises(error, match=match):
        slab_smoothed.local_surface(index)


@pytest.mark.parametrize("grid_size", [1, 0, 2.0])
def test_local_surface_bad_grid_size(slab_smoothed, grid_size):
    with pytest.raises((ValueError, TypeError), match="grid_size must be an integer >= 2"):
        slab_smoothed.local_surface(0, grid_size)


def test_local_surface_numpy_index(slab_smoothed):
    np.testing.assert_array_equal(
        slab_smoothed.local_surface(np.int64(4), 5)["grid"],
        slab_smoothed.local_surface(4, 5)["grid"],
    )


@pytest.mark.parametrize("selection", ["pooled", "local"])
def test_gcv_needs_a_positive_rho(slab, selection):
    # used to end in numpy's "All-NaN slice encountered"
    with pytest.raises(ValueError, match="criterion='gcv' is undefined at rho = 0"):
        LocalTPSSmoother(rhos=[0.0], criterion="gcv", selection=selection, **PARAMS).fit(slab)


@pytest.mark.parametrize("n_neighbors, degree", [(10, 2), (12, 2)])
def test_bootstrap_sets_of_small_neighborhoods(slab, n_neighbors, degree):
    # issue 10 item 7: used to fail with "cv: split .. trains on 5 distinct
    # points"; such sets are now redrawn, deterministically
    sm = LocalTPSSmoother(
        n_neighbors,
        degree=degree,
        criterion="bootstrap_loo",
        n_bootstraps=20,
        n_select=60,
        n_passes=1,
        random_state=0,
    )
    out = sm.fit_transform(slab[:150])
    assert np.isfinite(out).all()
    again = sm.fit_transform(slab[:150])
    np.testing.assert_array_equal(out, again)


@pytest.mark.parametrize("factor", [2.0**-600, 1e-170, 1e200])
def test_extreme_coordinate_scales(slab, slab_smoothed, factor):
    # squared coordinates used to underflow at 1e-170 ("collinear") and
    # overflow at 1e200: the smoother works on a power-of-two rescaled cloud
    sm = LocalTPSSmoother(**PARAMS).fit(slab * factor)
    np.testing.assert_allclose(
        sm.smoothed_points_ / factor, slab_smoothed.smoothed_points_, rtol=1e-9, atol=1e-12
    )
    np.testing.assert_array_equal(sm.rho_, slab_smoothed.rho_)
    np.testing.assert_allclose(sm.normals_, slab_smoothed.normals_, atol=1e-9)
    assert sm.noise_estimate_ / factor == pytest.approx(slab_smoothed.noise_estimate_, rel=1e-9)
    np.testing.assert_allclose(sm.pass_scores_ / factor, slab_smoothed.pass_scores_, rtol=1e-9)
    np.testing.assert_allclose(
        sm.transform(slab[:10] * factor) / factor, slab_smoothed.transform(slab[:10]), rtol=1e-9
    )
    np.testing.assert_allclose(
        sm.local_surface(3, 5)["grid"] / factor,
        slab_smoothed.local_surface(3, 5)["grid"],
        rtol=1e-9,
    )
