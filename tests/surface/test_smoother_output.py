"""What a scikit-learn user expects of the smoother's output.

``set_output`` / ``get_feature_names_out`` (the output columns are the
input's) and ``refine_`` saying what the passes before the last used.
"""

import warnings

import numpy as np
import pytest

from skrbf.surface import LocalTPSSmoother

KW = {"n_neighbors": 20, "n_select": 100, "random_state": 0}


def _sphere(n, *, noise, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return p + rng.normal(scale=noise, size=p.shape)


@pytest.fixture(scope="module")
def noisy():
    return _sphere(400, noise=0.02)


def test_feature_names_out_of_an_array(noisy):
    sm = LocalTPSSmoother(**KW).fit(noisy)
    np.testing.assert_array_equal(sm.get_feature_names_out(), ["x0", "x1", "x2"])
    assert not hasattr(sm, "feature_names_in_")
    with pytest.raises(ValueError, match="input_features"):
        sm.get_feature_names_out(["a", "b"])


def test_feature_names_out_of_a_dataframe(noisy):
    pd = pytest.importorskip("pandas")
    df = pd.DataFrame(noisy, columns=["x", "y", "z"])
    sm = LocalTPSSmoother(**KW).fit(df)
    np.testing.assert_array_equal(sm.feature_names_in_, ["x", "y", "z"])
    np.testing.assert_array_equal(sm.get_feature_names_out(), ["x", "y", "z"])
    # refitted to an array: the names are gone
    sm.fit(noisy)
    assert not hasattr(sm, "feature_names_in_")


@pytest.mark.parametrize("degree", ["auto", "average"])
def test_set_output_pandas(noisy, degree):
    pd = pytest.importorskip("pandas")
    index = pd.RangeIndex(100, 100 + noisy.shape[0], name="point")
    df = pd.DataFrame(noisy, columns=["px", "py", "pz"], index=index)
    plain = LocalTPSSmoother(degree=degree, **KW).fit(noisy)
    sm = LocalTPSSmoother(degree=degree, **KW).set_output(transform="pandas")
    out = sm.fit_transform(df)
    assert isinstance(out, pd.DataFrame)
    assert list(out.columns) == ["px", "py", "pz"]
    pd.testing.assert_index_equal(out.index, index)
    # the same smoothing as for the array; the attribute stays an ndarray
    np.testing.assert_array_equal(out.to_numpy(), plain.smoothed_points_)
    assert isinstance(sm.smoothed_points_, np.ndarray)
    projected = sm.transform(df.iloc[:7])
    assert isinstance(projected, pd.DataFrame)
    assert list(projected.columns) == ["px", "py", "pz"]
    np.testing.assert_array_equal(projected.to_numpy(), plain.transform(noisy[:7]))
    # back to the default container
    sm.set_output(transform="default")
    assert isinstance(sm.transform(df.iloc[:3]), np.ndarray)


def test_transform_checks_the_columns(noisy):
    # scikit-learn's conventions: other names are an error, none a warning
    pd = pytest.importorskip("pandas")
    sm = LocalTPSSmoother(**KW).fit(pd.DataFrame(noisy, columns=["x", "y", "z"]))
    with pytest.raises(ValueError, match="feature names should match"):
        sm.transform(pd.DataFrame(noisy[:3], columns=["a", "b", "c"]))
    with pytest.warns(UserWarning, match="does not have valid feature names"):
        sm.transform(noisy[:3])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sm.transform(pd.DataFrame(noisy[:3], columns=["x", "y", "z"]))


@pytest.mark.parametrize("refine", ["auto", "fit", "subset", "planes", "plane"])
def test_refine_is_none_with_one_pass(noisy, refine):
    # no pass before the last: no refinement was used, whatever the parameter
    sm = LocalTPSSmoother(blend=False, n_passes=1, refine=refine, **KW).fit(noisy)
    assert sm.n_passes_ == 1 and sm.refine_ == "none"
    two = LocalTPSSmoother(blend=False, n_passes=2, refine=refine, **KW).fit(noisy)
    assert two.n_passes_ == 2
    assert two.refine_ == refine if refine != "auto" else two.refine_ in ("planes", "subset")


def test_refine_of_auto_passes(noisy):
    # n_passes="auto" at low noise makes one pass: refine_ says "none"; at high
    # noise it makes two and says which mode the first pass used
    low = LocalTPSSmoother(**KW).fit(noisy)
    assert low.n_passes_ == 1 and low.refine_ == "none"
    high = LocalTPSSmoother(**KW).fit(_sphere(400, noise=0.15))
    assert high.n_passes_ == 2 and high.refine_ in ("planes", "subset")
    avg = LocalTPSSmoother(degree="average", **KW).fit(noisy)
    assert avg.refine_ == ("none", "none")


def test_a_failed_fit_leaves_the_previous_fit_as_it_was(noisy):
    pd = pytest.importorskip("pandas")
    sm = LocalTPSSmoother(**KW).fit(pd.DataFrame(noisy, columns=["x", "y", "z"]))
    smoothed = sm.smoothed_points_.copy()
    with pytest.raises(ValueError, match="n_neighbors=20 needs at least"):
        sm.fit(pd.DataFrame(noisy[:10], columns=["a", "b", "c"]))
    # the names (and everything else) are still those of the fit that succeeded
    np.testing.assert_array_equal(sm.feature_names_in_, ["x", "y", "z"])
    np.testing.assert_array_equal(sm.smoothed_points_, smoothed)
    out = sm.transform(pd.DataFrame(noisy, columns=["x", "y", "z"]))
    assert out.shape == noisy.shape
    # a fresh smoother whose first fit fails is not fitted at all
    fresh = LocalTPSSmoother(**KW)
    with pytest.raises(ValueError, match="n_neighbors=20 needs at least"):
        fresh.fit(pd.DataFrame(noisy[:10], columns=["a", "b", "c"]))
    assert not [a for a in vars(fresh) if a.endswith("_") and not a.startswith("_")]


def test_attributes_of_one_kind_of_fit_go_with_a_refit_of_another(noisy):
    sm = LocalTPSSmoother(**KW, neighbor_sizes=[12, 20]).fit(noisy)
    assert hasattr(sm, "neighbor_scores_") and hasattr(sm, "neighbor_selection_")
    sm.set_params(neighbor_sizes=None, blend="held_out").fit(noisy)
    assert hasattr(sm, "blend_scores_")
    assert not hasattr(sm, "neighbor_scores_") and not hasattr(sm, "neighbor_selection_")
    sm.set_params(blend=True).fit(noisy)
    assert not hasattr(sm, "blend_scores_") and not hasattr(sm, "neighbor_scores_")
    # a refit that fails keeps the optional attributes of the last fit that succeeded
    sm.set_params(blend="held_out").fit(noisy)
    scores = sm.blend_scores_
    with pytest.raises(ValueError):
        sm.set_params(blend=True, selection="local").fit(noisy)
    assert sm.blend_scores_ == scores
