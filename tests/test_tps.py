"""ThinPlateSplineRegressor: exactness against scipy, weights, errors, API."""

import pickle
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.interpolate import RBFInterpolator
from sklearn.base import clone
from sklearn.model_selection import GridSearchCV, KFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import FunctionTransformer

from skrbf import ThinPlateSplineRegressor
from skrbf._core._kernel import evaluate_tps, polynomial_matrix, tps_kernel
from skrbf.exceptions import ConditioningWarning


def _data(n, d, seed=0, n_targets=None, offset=5.0, spread=3.0):
    rng = np.random.default_rng(seed)
    X = offset + spread * rng.uniform(size=(n, d))
    y = np.sin(X.sum(axis=1)) + 0.1 * rng.normal(size=n)
    if n_targets is not None:
        y = np.column_stack([y + k * X[:, 0] ** 2 for k in range(n_targets)])
    Xq = offset + spread * rng.uniform(size=(300, d))
    return X, y, Xq


def _rel_err(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("rho", [0.0, 1e-4, 1e-2, 1.0, 100.0])
@pytest.mark.parametrize("n_targets", [None, 3])
def test_equals_scipy_rbfinterpolator(d, degree, rho, n_targets):
    X, y, Xq = _data(70, d, seed=d + 10 * degree, n_targets=n_targets)
    expected = RBFInterpolator(X, y, kernel="thin_plate_spline", degree=degree, smoothing=rho)(Xq)
    reg = ThinPlateSplineRegressor(rho=rho, degree=degree).fit(X, y)
    got = reg.predict(Xq)
    assert got.shape == expected.shape
    assert _rel_err(got, expected) < 1e-8
    # ... and on the training points themselves.
    expected_train = RBFInterpolator(
        X, y, kernel="thin_plate_spline", degree=degree, smoothing=rho
    )(X)
    assert _rel_err(reg.predict(X), expected_train) < 1e-8


def test_duplicates_with_smoothing_equal_scipy():
    # With rho > 0 scipy's system is regular even with repeated rows; merging
    # duplicates (weights summed, targets averaged) must give the same spline.
    X, y, Xq = _data(40, 2, seed=3)
    Xd = np.vstack([X, X[:10], X[:3]])
    yd = np.concatenate([y, y[:10] + 0.5, y[:3] - 1.0])
    expected = RBFInterpolator(Xd, yd, kernel="thin_plate_spline", smoothing=0.01)(Xq)
    reg = ThinPlateSplineRegressor(rho=0.01).fit(Xd, yd)
    assert reg.centers_.shape == (40, 2)
    assert _rel_err(reg.predict(Xq), expected) < 1e-8


def test_duplicates_at_rho_zero_interpolate_weighted_mean():
    X, y, _ = _data(30, 2, seed=4)
    Xd = np.vstack([X, X[:5]])
    yd = np.concatenate([y, y[:5] + 1.0])
    w = np.concatenate([np.ones(30), 3 * np.ones(5)])
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConditioningWarning)
        reg = ThinPlateSplineRegressor(rho=0.0).fit(Xd, yd, sample_weight=w)
    pred = reg.predict(X)
    # Points 0..4 carry weights 1 (y) and 3 (y + 1): the mean is y + 0.75.
    np.testing.assert_allclose(pred[:5], y[:5] + 0.75, atol=1e-9)
    np.testing.assert_allclose(pred[5:], y[5:], atol=1e-9)


@pytest.mark.parametrize("rho", [0.0, 0.05])
@pytest.mark.parametrize("degree", [1, 2])
def test_integer_weights_equal_repeated_rows(rho, degree):
    X, y, Xq = _data(40, 2, seed=5)
    sw = np.random.default_rng(0).integers(0, 4, size=40)
    weighted = ThinPlateSplineRegressor(rho=rho, degree=degree).fit(X, y, sample_weight=sw)
    repeated = ThinPlateSplineRegressor(rho=rho, degree=degree).fit(
        np.repeat(X, sw, axis=0), np.repeat(y, sw)
    )
    np.testing.assert_allclose(weighted.predict(Xq), repeated.predict(Xq), rtol=1e-9, atol=1e-9)


def test_zero_weight_removes_point():
    X, y, Xq = _data(40, 2, seed=6)
    w = np.ones(40)
    w[[3, 7, 11]] = 0.0
    keep = w > 0
    a = ThinPlateSplineRegressor(rho=0.02).fit(X, y, sample_weight=w)
    b = ThinPlateSplineRegressor(rho=0.02).fit(X[keep], y[keep])
    np.testing.assert_allclose(a.predict(Xq), b.predict(Xq), rtol=1e-10, atol=1e-12)
    assert a.centers_.shape[0] == 37


def test_weights_solve_weighted_system():
    # Direct check of Eq. 5 with W: [[0, P^T], [P, A + rho W^-1]] [a; lam] = [0; y].
    X, y, Xq = _data(25, 2, seed=7)
    w = np.random.default_rng(1).uniform(0.2, 3.0, size=25)
    rho = 0.3
    A = tps_kernel(X)
    P = np.column_stack([np.ones(25), X])
    M = np.block([[np.zeros((3, 3)), P.T], [P, A + rho * np.diag(1 / w)]])
    sol = np.linalg.solve(M, np.concatenate([np.zeros(3), y]))
    a, lam = sol[:3], sol[3:]
    expected = tps_kernel(Xq, X) @ lam + np.column_stack([np.ones(len(Xq)), Xq]) @ a
    reg = ThinPlateSplineRegressor(rho=rho).fit(X, y, sample_weight=w)
    assert _rel_err(reg.predict(Xq), expected) < 1e-8


@pytest.mark.parametrize("degree", [1, 2])
def test_fitted_coefficients_in_original_coordinates(degree):
    X, y, Xq = _data(50, 2, seed=8)
    reg = ThinPlateSplineRegressor(rho=0.01, degree=degree).fit(X, y)
    manual = tps_kernel(Xq, reg.centers_) @ reg.rbf_coef_
    manual += polynomial_matrix(Xq, reg.poly_powers_) @ reg.poly_coef_
    assert _rel_err(manual, reg.predict(Xq)) < 1e-7
    # Side conditions P^T lam = 0 hold in the original coordinates.
    P = polynomial_matrix(reg.centers_, reg.poly_powers_)
    assert np.abs(P.T @ reg.rbf_coef_).max() < 1e-8 * np.abs(reg.rbf_coef_).sum()
    assert reg.n_features_in_ == 2
    assert reg.poly_powers_.shape == ((3, 2) if degree == 1 else (6, 2))


def test_output_shapes_follow_y():
    X, y, Xq = _data(30, 2, seed=9)
    assert ThinPlateSplineRegressor().fit(X, y).predict(Xq).shape == (300,)
    assert ThinPlateSplineRegressor().fit(X, y[:, None]).predict(Xq).shape == (300, 1)
    reg = ThinPlateSplineRegressor().fit(X, np.column_stack([y, 2 * y]))
    assert reg.predict(Xq).shape == (300, 2)
    assert reg.rbf_coef_.shape == (30, 2)


def test_chunked_threaded_evaluation_matches_single_chunk():
    rng = np.random.default_rng(10)
    C = rng.uniform(size=(200, 2))
    coef = rng.normal(size=(200, 2))
    poly = rng.normal(size=(3, 2))
    powers = np.array([[0, 0], [1, 0], [0, 1]])
    Xq = rng.uniform(size=(5000, 2))
    ref = tps_kernel(Xq, C) @ coef + polynomial_matrix(Xq, powers) @ poly
    for chunk_bytes, threads in [(10**9, 1), (8 * 200 * 7, 1), (8 * 200 * 13, 2)]:
        got = evaluate_tps(Xq, C, coef, poly, powers, chunk_bytes=chunk_bytes, n_threads=threads)
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_feature_names_in():
    pd = pytest.importorskip("pandas")
    X, y, _ = _data(30, 2, seed=11)
    df = pd.DataFrame(X, columns=["u", "v"])
    reg = ThinPlateSplineRegressor().fit(df, y)
    assert list(reg.feature_names_in_) == ["u", "v"]


# --------------------------------------------------------------- bad input
@pytest.mark.parametrize("rho", [-1.0, "big", None, np.nan])
def test_bad_rho(rho):
    X, y, _ = _data(20, 2)
    with pytest.raises((ValueError, TypeError), match="rho"):
        ThinPlateSplineRegressor(rho=rho).fit(X, y)


@pytest.mark.parametrize("degree", [0, 3, 1.5])
def test_bad_degree(degree):
    X, y, _ = _data(20, 2)
    with pytest.raises(ValueError, match="degree"):
        ThinPlateSplineRegressor(degree=degree).fit(X, y)


@pytest.mark.parametrize("where", ["X", "y", "sample_weight"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_input(where, value):
    X, y, _ = _data(20, 2)
    w = np.ones(20)
    {"X": X, "y": y, "sample_weight": w}[where].flat[3] = value
    with pytest.raises(ValueError, match="NaN|infinity|finite"):
        ThinPlateSplineRegressor().fit(X, y, sample_weight=w)


def test_non_finite_query():
    X, y, Xq = _data(20, 2)
    reg = ThinPlateSplineRegressor().fit(X, y)
    Xq[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        reg.predict(Xq)


def test_negative_weights():
    X, y, _ = _data(20, 2)
    w = np.ones(20)
    w[0] = -1
    with pytest.raises(ValueError, match="[Nn]egative"):
        ThinPlateSplineRegressor().fit(X, y, sample_weight=w)


def test_all_zero_weights():
    X, y, _ = _data(20, 2)
    with pytest.raises(ValueError, match="[Ss]ample.weight"):
        ThinPlateSplineRegressor().fit(X, y, sample_weight=np.zeros(20))


def test_empty_input():
    with pytest.raises(ValueError, match="0 sample"):
        ThinPlateSplineRegressor().fit(np.empty((0, 2)), np.empty(0))


def test_sparse_input_is_rejected():
    X, y, _ = _data(20, 2)
    with pytest.raises(TypeError, match="[Ss]parse"):
        ThinPlateSplineRegressor().fit(sp.csr_matrix(X), y)


def test_non_numeric_input():
    with pytest.raises(ValueError):
        ThinPlateSplineRegressor().fit([["a", "b"], ["c", "d"], ["e", "f"]], [1, 2, 3])


@pytest.mark.parametrize(("d", "degree", "n"), [(2, 1, 2), (3, 1, 3), (2, 2, 5), (1, 1, 1)])
def test_too_few_distinct_points(d, degree, n):
    rng = np.random.default_rng(0)
    X = rng.uniform(size=(n, d))
    X = np.vstack([X, X])  # duplicates do not count
    with pytest.raises(ValueError, match="at least"):
        ThinPlateSplineRegressor(degree=degree).fit(X, rng.normal(size=2 * n))


def test_collinear_points_in_2d():
    t = np.linspace(0, 1, 20)
    X = np.column_stack([t, 2 * t + 1])
    with pytest.raises(ValueError, match="collinear"):
        ThinPlateSplineRegressor().fit(X, np.sin(t))


def test_coplanar_points_in_3d():
    rng = np.random.default_rng(0)
    uv = rng.uniform(size=(30, 2))
    X = np.column_stack([uv, uv @ [1.0, -2.0] + 3.0])
    with pytest.raises(ValueError, match="coplanar"):
        ThinPlateSplineRegressor().fit(X, uv[:, 0])


def test_points_on_a_circle_do_not_determine_a_quadratic():
    t = np.linspace(0, 2 * np.pi, 25, endpoint=False)
    X = np.column_stack([np.cos(t), np.sin(t)])
    ThinPlateSplineRegressor(degree=1).fit(X, np.sin(t))  # fine for degree 1
    with pytest.raises(ValueError, match="degree 2"):
        ThinPlateSplineRegressor(degree=2).fit(X, np.sin(t))


def test_near_duplicates_warn_and_stay_finite():
    # Bunny-like: two sites 1e-9 apart (h ~ 0.03) with different heights.
    rng = np.random.default_rng(12)
    X = rng.uniform(size=(60, 2))
    X[1] = X[0] + 1e-9
    y = rng.normal(size=60)
    with pytest.warns(ConditioningWarning, match="rho > 0"):
        reg = ThinPlateSplineRegressor(rho=0.0).fit(X, y)
    pred = reg.predict(X)
    assert np.all(np.isfinite(pred))
    # The answer stays on the scale of the data, never astronomically large.
    assert np.abs(pred).max() < 100 * np.abs(y).max()
    # With rho > 0 the same data is well-conditioned: no warning.
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConditioningWarning)
        ThinPlateSplineRegressor(rho=1e-3).fit(X, y)


def test_predict_wrong_number_of_features():
    X, y, _ = _data(20, 2)
    reg = ThinPlateSplineRegressor().fit(X, y)
    with pytest.raises(ValueError, match="features"):
        reg.predict(np.ones((3, 3)))


# ------------------------------------------------------------- integration
def test_pipeline_clone_gridsearch_pickle():
    X, y, Xq = _data(80, 2, seed=13)
    pipe = make_pipeline(FunctionTransformer(lambda Z: Z - 5.0), ThinPlateSplineRegressor())
    search = GridSearchCV(
        pipe,
        {"thinplatesplineregressor__rho": [0.0, 1e-3, 1e-2, 1e-1]},
        cv=KFold(4, shuffle=True, random_state=0),
    ).fit(X, y)
    assert search.best_params_["thinplatesplineregressor__rho"] in [0.0, 1e-3, 1e-2, 1e-1]
    reg = ThinPlateSplineRegressor(rho=0.01, degree=2).fit(X, y)
    twin = clone(reg)
    assert twin.get_params() == {
        "rho": 0.01,
        "degree": 2,
        "n_basis": None,
        "centers": None,
        "random_state": None,
        "discretize": None,
    }
    assert not hasattr(twin, "rbf_coef_")
    again = pickle.loads(pickle.dumps(reg))
    np.testing.assert_array_equal(again.predict(Xq), reg.predict(Xq))
    assert reg.score(X, y) > 0.9


# ------------------------------------------- issue 10: obscure messages made clear
@pytest.mark.parametrize("param", ["rho", "degree"])
@pytest.mark.parametrize("value", [True, False, np.True_])
def test_bool_is_not_a_number_for_rho_or_degree(param, value):
    X, y, _ = _data(20, 2)
    with pytest.raises(ValueError, match=f"'{param}' parameter"):
        ThinPlateSplineRegressor(**{param: value}).fit(X, y)


def test_numeric_string_y_gets_a_clear_error():
    X, y, _ = _data(20, 2)
    y_str = np.array([f"{v}" for v in y])  # dtype '<U..', formerly UFuncTypeError
    reg = ThinPlateSplineRegressor(rho=0.1).fit(X, y_str)
    np.testing.assert_allclose(
        reg.predict(X), ThinPlateSplineRegressor(rho=0.1).fit(X, y).predict(X)
    )
    with pytest.raises(ValueError, match="y must be numeric"):
        ThinPlateSplineRegressor().fit(X, np.array(["a"] * 20))


def test_sparse_y_is_rejected_clearly():
    X, y, _ = _data(20, 2)
    with pytest.raises(TypeError, match="[Ss]parse y"):
        ThinPlateSplineRegressor().fit(X, sp.csr_matrix(y[:, None]))


def test_refit_replaces_every_fitted_attribute():
    X, y, _ = _data(30, 2, n_targets=2)
    reg = ThinPlateSplineRegressor(rho=0.1).fit(X, y)
    assert reg.rbf_coef_.shape == (30, 2)
    X2, y2, Xq = _data(25, 2, seed=3)
    reg.fit(X2, y2)
    fresh = ThinPlateSplineRegressor(rho=0.1).fit(X2, y2)
    for name in vars(fresh):
        if name.endswith("_") and not name.startswith("__"):
            np.testing.assert_array_equal(getattr(reg, name), getattr(fresh, name))
    np.testing.assert_array_equal(reg.predict(Xq), fresh.predict(Xq))


# ------------------------------ issue 10, items 3 and 5: limits of rho and of scale
def _ls_polynomial(X, y, degree=1, w=None):
    from skrbf._core._kernel import polynomial_powers

    P = polynomial_matrix(X, polynomial_powers(X.shape[1], degree))
    sw = np.ones(len(y)) if w is None else np.sqrt(w)
    coef, *_ = np.linalg.lstsq(P * sw[:, None], y * sw, rcond=None)
    return P @ coef


@pytest.mark.parametrize("rho", [1e200, 1e308, np.finfo(float).max])
@pytest.mark.parametrize("degree", [1, 2])
def test_huge_rho_is_the_least_squares_polynomial(rho, degree):
    X, y, _ = _data(40, 2)
    w = np.random.default_rng(1).uniform(0.5, 2.0, size=40)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "numerically singular" warning
        reg = ThinPlateSplineRegressor(rho=rho, degree=degree).fit(X, y, sample_weight=w)
    pred = reg.predict(X)
    assert np.all(np.isfinite(pred))
    np.testing.assert_allclose(pred, _ls_polynomial(X, y, degree, w), rtol=0, atol=1e-12)
    assert reg.condition_rcond_ == 1.0


def test_tiny_coordinates_with_rho_give_the_polynomial_limit():
    X, y, _ = _data(40, 2, offset=0.0, spread=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        reg = ThinPlateSplineRegressor(rho=1.0).fit(X * 1e-155, y)
    pred = reg.predict(X * 1e-155)
    np.testing.assert_allclose(pred, _ls_polynomial(X, y), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(reg.rbf_coef_, 0.0)


@pytest.mark.parametrize("c", [1e-100, 1e-150, 1e50, 1e100, 1e150])
def test_far_from_unit_scales_are_exactly_equivariant(c):
    X, y, Xq = _data(40, 2)
    ref = ThinPlateSplineRegressor(rho=1e-3).fit(X, y).predict(Xq)
    with np.errstate(under="ignore"):
        rho = 1e-3 * c * c
    pred = ThinPlateSplineRegressor(rho=rho).fit(X * c, y).predict(Xq * c)
    np.testing.assert_allclose(pred, ref, rtol=0, atol=1e-10)


def test_utm_coordinates():
    X, y, Xq = _data(60, 2, offset=0.0, spread=1.0)
    shift = np.array([4.5e6, 5.2e5])
    ref = ThinPlateSplineRegressor(rho=1e-3).fit(X, y).predict(Xq)
    reg = ThinPlateSplineRegressor(rho=1e-3 * 1e6).fit(shift + 1e3 * X, y)
    np.testing.assert_allclose(reg.predict(shift + 1e3 * Xq), ref, rtol=0, atol=1e-9)
    # the coefficients in metres reproduce the fit too
    phi = tps_kernel(shift + 1e3 * Xq, reg.centers_)
    from skrbf._core._kernel import polynomial_powers

    Pq = polynomial_matrix(shift + 1e3 * Xq, polynomial_powers(2, 1))
    np.testing.assert_allclose(phi @ reg.rbf_coef_ + Pq @ reg.poly_coef_, ref, atol=1e-6)


@pytest.mark.parametrize("c", [1e-170, 1e-200, 1e-300])
def test_unrepresentable_tiny_span_names_the_range(c):
    X, y, _ = _data(40, 2, offset=0.0, spread=1.0)
    with pytest.raises(ValueError, match="coordinates of X span") as info:
        ThinPlateSplineRegressor(rho=0.0).fit(X * c, y)
    assert "collinear" not in str(info.value)


def test_span_below_smallest_normal_double():
    X, y, _ = _data(40, 2, offset=0.0, spread=1.0)
    with pytest.raises(ValueError, match="smallest normal double"):
        ThinPlateSplineRegressor().fit(X * 1e-310, y)


def test_span_that_overflows():
    X = np.array([[1.7e308, 0.0], [1.7e308, 1e308], [1.6e308, 0.0], [-1.7e308, 0.0]])
    with pytest.raises(ValueError, match="largest double"):
        ThinPlateSplineRegressor().fit(X, [0.0, 1.0, 2.0, 3.0])


@pytest.mark.parametrize("q", [1e155, 1e160, 1e308])
def test_far_query_points_get_a_clear_error_not_nan(q):
    X, y, _ = _data(40, 2, offset=0.0, spread=1.0)
    reg = ThinPlateSplineRegressor(rho=1e-3).fit(X, y)
    with pytest.raises(ValueError, match="cannot be represented.*training spans"):
        reg.predict(np.array([[0.5, 0.5], [q, 0.0]]))
    assert np.all(np.isfinite(reg.predict(np.array([[1e140, 0.0]]))))


def test_huge_n_gets_a_memory_error_before_allocating(monkeypatch):
    monkeypatch.setenv("SKRBF_MEMORY_LIMIT", "10M")
    rng = np.random.default_rng(0)
    X = rng.uniform(size=(3000, 2))
    with pytest.raises(ValueError, match=r"3000 distinct points needs .* n_basis=k"):
        ThinPlateSplineRegressor().fit(X, X[:, 0])
    monkeypatch.setenv("SKRBF_MEMORY_LIMIT", "none")
    ThinPlateSplineRegressor(rho=1e-3).fit(X[:500], X[:500, 0])


# ------------------------------------------------ speed path (issue 11): exactness
@pytest.mark.parametrize("n", [1, 2, 7, 300, 1500])
@pytest.mark.parametrize("weighted", [False, True])
def test_upper_kernel_equals_the_full_kernel(n, weighted):
    from skrbf._core._kernel import tps_kernel_upper

    rng = np.random.default_rng(n)
    X = rng.uniform(-1, 1, size=(n, 2))
    d = rng.uniform(0.5, 2.0, size=n) if weighted else None
    full = tps_kernel(X)
    if weighted:
        full = full * d[:, None] * d[None, :]
    upper = tps_kernel_upper(X, weights=d)
    assert upper.flags.f_contiguous
    iu = np.triu_indices(n)
    np.testing.assert_allclose(upper[iu], full[iu], rtol=1e-15, atol=1e-300)


@pytest.mark.parametrize("rho", [0.0, 1e-9, 1e-3, 10.0])
def test_condition_estimate_is_a_lower_bound_or_lapack(rho):
    # rcond is LAPACK's estimate, or (when that is certain to exceed
    # RCOND_WARN) the lower bound rho / (||G|| + rho): never above the truth.
    X, y, _ = _data(120, 2)
    reg = ThinPlateSplineRegressor(rho=rho).fit(X, y)
    from skrbf._core._kernel import polynomial_powers

    Xn = (X - reg.shift_) / reg.scale_
    P = polynomial_matrix(Xn, polynomial_powers(2, 1))
    Q, _ = np.linalg.qr(P, mode="complete")
    G = Q[:, 3:].T @ tps_kernel(Xn) @ Q[:, 3:] + rho / reg.scale_**2 * np.eye(117)
    ev = np.linalg.eigvalsh(G)
    true_rcond_2 = ev.min() / ev.max()
    # 1-norm vs 2-norm condition numbers differ by at most a factor k = 117
    assert 0 < reg.condition_rcond_ <= 117 * true_rcond_2
