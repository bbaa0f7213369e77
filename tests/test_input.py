"""skrbf._input: the one input preparation and the rhos check."""

from numbers import Integral, Real

import numpy as np
import pytest

from skrbf import ThinPlateSplineRegressor
from skrbf._input import ZERO_WEIGHT_MESSAGE, NumberInterval, check_rhos, prepare_fit_input


def test_prepare_fit_input_drops_zero_weights_and_merges_duplicates():
    X = [[0, 0], [1, 0], [0, 0], [0, 1]]
    y = [1.0, 2.0, 5.0, 7.0]
    w = [1.0, 1.0, 3.0, 0.0]
    inp = prepare_fit_input(ThinPlateSplineRegressor(), X, y, w)
    assert inp.X.shape == (3, 2) and inp.y.shape == (3, 1) and inp.y_1d
    np.testing.assert_array_equal(inp.centers, [[0, 0], [1, 0]])
    np.testing.assert_allclose(inp.w_centers, [4.0, 1.0])
    np.testing.assert_allclose(inp.y_centers[:, 0], [(1 + 15) / 4, 2.0])
    np.testing.assert_array_equal(inp.centers[inp.group_of], inp.X)
    assert not inp.trivial


def test_prepare_fit_input_removes_zero_weights():
    X = [[0, 0], [1, 0], [0, 1], [2, 2]]
    inp = prepare_fit_input(ThinPlateSplineRegressor(), X, [1.0, 2, 3, 4], [1.0, 1, 1, 0])
    np.testing.assert_array_equal(inp.X, [[0, 0], [1, 0], [0, 1]])
    np.testing.assert_allclose(inp.w_centers, [1, 1, 1])
    np.testing.assert_allclose(inp.y_centers[:, 0], [1, 2, 3])


def test_prepare_fit_input_trivial_when_distinct_and_unit_weights():
    inp = prepare_fit_input(ThinPlateSplineRegressor(), [[0, 0], [1, 0], [0, 1]], [1, 2, 3], None)
    assert inp.trivial
    np.testing.assert_array_equal(inp.group_of, [0, 1, 2])


def test_all_zero_weights_one_message():
    with pytest.raises(ValueError, match=ZERO_WEIGHT_MESSAGE):
        prepare_fit_input(
            ThinPlateSplineRegressor(), [[0, 0], [1, 0], [0, 1]], [1, 2, 3], [0, 0, 0]
        )


def test_number_interval_rejects_bool():
    c = NumberInterval(Real, 0, None, closed="left")
    assert c.is_satisfied_by(0.0) and c.is_satisfied_by(3) and c.is_satisfied_by(np.float32(2))
    assert not c.is_satisfied_by(True) and not c.is_satisfied_by(np.bool_(False))
    d = NumberInterval(Integral, 1, 2, closed="both")
    assert d.is_satisfied_by(2) and d.is_satisfied_by(np.int64(1)) and not d.is_satisfied_by(True)


def test_check_rhos():
    np.testing.assert_array_equal(check_rhos([1.0, 0.0, 1.0]), [1.0, 0.0, 1.0])
    np.testing.assert_array_equal(check_rhos([1.0, 0.0, 1.0], sort=True), [0.0, 1.0])
    np.testing.assert_array_equal(check_rhos(0.5), [0.5])
    np.testing.assert_array_equal(check_rhos(np.array([1, 2])), [1.0, 2.0])


@pytest.mark.parametrize(
    "bad",
    [[], [np.nan], [np.inf], [-1.0, 1.0], [[0.1, 1.0]], ["a"], [True, False], np.array([True])],
)
def test_check_rhos_rejects(bad):
    with pytest.raises(ValueError, match="rhos"):
        check_rhos(bad)


@pytest.mark.parametrize(
    "X",
    [
        np.zeros((1, 2)),
        np.zeros((0, 2)),
        np.array([[0.0, 1.0], [-0.0, 1.0], [2.0, 3.0]]),  # -0.0 == 0.0: duplicates
        np.repeat(np.random.default_rng(0).uniform(size=(4, 3)), 3, axis=0),
        np.random.default_rng(1).uniform(size=(30, 2)),
    ],
)
def test_unique_rows_matches_numpy(X):
    from skrbf._core._fit import unique_rows

    Xu, inverse = unique_rows(X)
    ref = np.unique(X, axis=0)
    assert Xu.shape == ref.shape
    np.testing.assert_array_equal(Xu[inverse], X)
    if Xu.shape[0] == X.shape[0]:
        assert Xu is X  # distinct rows keep the caller's order


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"n_basis": 20}, {"n_basis": 20, "discretize": "auto"}],
    ids=["exact", "rank-reduced", "discretized"],
)
def test_rows_equal_after_offset_count_once(kwargs):
    # 300 rows whose spread (1e-200) is lost under the offset: one distinct point
    rng = np.random.default_rng(0)
    X = rng.random((300, 2)) * 1e-200 + 1e3
    assert np.unique(X, axis=0).shape[0] == 1
    with pytest.raises(
        ValueError,
        match=r"at least 3 distinct points .*; got one sample location\. Rows that are equal",
    ):
        ThinPlateSplineRegressor(1e-3, **kwargs).fit(X, rng.random(300))


_LIMIT_CASES = [1e-200, 1e-160, 1e160, 1e300]


def _wavy(n=400, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.random((n, 2))
    return X, np.sin(6 * X[:, 0]) + X[:, 1] + 0.05 * rng.standard_normal(n)


@pytest.mark.parametrize("factor", _LIMIT_CASES)
@pytest.mark.parametrize(
    "kwargs",
    [{"criterion": "gcv"}, {"criterion": "reml"}, {"n_basis": 40, "criterion": "loo"}],
    ids=["exact-gcv", "exact-reml", "rank-reduced-loo"],
)
def test_cv_rejects_targets_whose_squares_over_or_underflow(kwargs, factor):
    # such targets used to choose a wrong rho silently (the criteria were 0,
    # subnormal or inf along the whole grid)
    from skrbf import ThinPlateSplineCV

    X, y = _wavy()
    with pytest.raises(ValueError, match=r"The largest \|y\| is .*rescale y"):
        ThinPlateSplineCV(random_state=0, **kwargs).fit(X, y * factor)


def test_cv_target_limit_partial_fit_and_dask():
    from skrbf import ThinPlateSplineCV

    X, y = _wavy()
    cv = ThinPlateSplineCV(criterion="gcv", n_basis=40, random_state=0)
    cv.partial_fit(X[:200], y[:200])
    with pytest.raises(ValueError, match=r"The largest \|y\| is 2.05e\+160"):
        cv.partial_fit(X[200:], y[200:] * 1e160)
    da = pytest.importorskip("dask.array")
    with pytest.raises(ValueError, match=r"The largest \|y\| is 1e-160"):
        ThinPlateSplineCV(criterion="gcv", n_basis=40).fit(
            da.from_array(X, chunks=100), da.from_array(np.full(400, 1e-160), chunks=100)
        )


@pytest.mark.parametrize("factor", [1e-140, 1e140])
def test_cv_inside_target_limit_scales_with_y(factor):
    # inside the limit the choice is scale-free: the same rho, predictions scaled
    from skrbf import ThinPlateSplineCV

    X, y = _wavy()
    for kwargs in ({"criterion": "gcv"}, {"n_basis": 40, "criterion": "loo"}):
        a = ThinPlateSplineCV(random_state=0, **kwargs).fit(X, y)
        b = ThinPlateSplineCV(random_state=0, **kwargs).fit(X, y * factor)
        assert b.rho_ == pytest.approx(a.rho_, rel=1e-12)
        np.testing.assert_allclose(b.predict(X[:20]) / factor, a.predict(X[:20]), rtol=1e-9)


@pytest.mark.parametrize("factor", _LIMIT_CASES)
def test_fixed_rho_regressor_has_no_target_limit(factor):
    # a fit at a fixed rho solves a linear system: it scales with y at any size
    X, y = _wavy()
    a = ThinPlateSplineRegressor(1e-3).fit(X, y)
    b = ThinPlateSplineRegressor(1e-3).fit(X, y * factor)
    np.testing.assert_allclose(b.predict(X[:20]) / factor, a.predict(X[:20]), rtol=1e-9)
