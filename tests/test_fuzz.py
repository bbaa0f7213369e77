"""Property-based fuzz test of the public API (issue 10).

Strategy: hypothesis draws adversarial training data — 1 to 12 samples in 1
to 3 dimensions, built from a base layout (random, exact duplicates, a
constant column, collinear points, all points equal) mapped through extreme
scales and offsets (1e-310 ... 1e300, UTM-like offsets), with occasional NaN
or infinity injected; targets that are finite, NaN, 2-D, of the wrong length,
numeric strings, words, booleans or sparse; weights that are None, zero,
negative, NaN or mixed; input containers (ndarray of float/float32/int/bool/
str/object dtype, nested lists, pandas DataFrames, sparse matrices, 1-D or
3-D arrays); and hyper-parameters including invalid ones (bool, negative,
NaN, strings, 1e308).

Property: every public entry point either returns a clean result (finite
numbers wherever the input was finite, the right shapes) or raises a
``ValueError``/``TypeError`` whose message is meaningful: never an
``IndexError``, ``LinAlgError``, ``ZeroDivisionError``, ``MemoryError``,
numpy-internal messages, or a ``RuntimeWarning`` (turned into errors here).

Bounded for CI: modest ``max_examples``, ``deadline=None`` (timings on a
loaded machine are no property); CI loads the derandomized profile from
tests/conftest.py.
"""

import os
import tempfile
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf.model_selection import (
    BootstrapLOOSearchCV,
    BootstrapLOOSplitter,
    bootstrap_loo_error,
    training_error,
)
from skrbf.surface import LocalTPSSmoother, read_point_cloud, write_point_cloud

# SKRBF_FUZZ_EXAMPLES=1000 explores further locally; CI runs the default.
FUZZ = settings(
    max_examples=int(os.environ.get("SKRBF_FUZZ_EXAMPLES", "40")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# Messages that betray an error from deep inside numpy/scipy rather than a
# check of skrbf or scikit-learn.
INTERNAL = (
    "ufunc",
    "matmul",
    "signature",
    "broadcast",
    "index ",
    "out of bounds",
    "zero-size array",
    "need at least one array",
    "All-NaN",
    "dimension mismatch",
    "singular matrix",
    "NoneType",
    "has no attribute",
    "unsupported operand",
    "not subscriptable",
    "object of type",
    "division by zero",
    "cannot reshape",
    "operands could not",
)


def check_error(exc):
    """An exception is acceptable if it is a clear ValueError/TypeError."""
    assert isinstance(exc, (ValueError, TypeError)), f"{type(exc).__name__}: {exc}"
    msg = str(exc)
    assert len(msg) > 10, f"uninformative message {msg!r}"
    low = msg.lower()
    bad = [p for p in INTERNAL if p.lower() in low]
    assert not bad, f"internal error message ({bad}): {msg}"


def run(fn):
    """``fn()`` with skrbf's RuntimeWarnings as errors; returns (result, exception).

    As in pyproject's filterwarnings: a RuntimeWarning raised in skrbf's code
    (a NaN or overflow computed by skrbf) fails; one that scikit-learn's own
    validation emits on the way to its ValueError does not.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("error", category=RuntimeWarning, module=r"skrbf(\.|$)")
        warnings.simplefilter("ignore", UserWarning)  # ConditioningWarning etc. are fine
        try:
            return fn(), None
        except Exception as exc:
            return None, exc


# ------------------------------------------------------------- strategies
SCALES = [1.0, 1e-310, 1e-300, 1e-170, 1e-155, 1e-8, 1e8, 1e100, 1e155, 1e300]
OFFSETS = [0.0, 4.5e6, -1e100]


@st.composite
def coordinates(draw, min_n=1, max_n=12, d=None):
    n = draw(st.integers(min_n, max_n))
    d = draw(st.integers(1, 3)) if d is None else d
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    layout = draw(st.sampled_from(["random", "duplicates", "constant", "collinear", "equal"]))
    X = rng.uniform(-1.0, 1.0, size=(n, d))
    if n == 0:
        return X
    if layout == "duplicates":
        X = X[rng.integers(0, max(1, n // 2), size=n)]
    elif layout == "constant":
        X[:, rng.integers(0, d)] = 0.25
    elif layout == "collinear":
        X = rng.uniform(size=(n, 1)) * rng.normal(size=(1, d))
    elif layout == "equal":
        X[:] = X[0]
    with np.errstate(over="ignore", under="ignore"):
        X = X * draw(st.sampled_from(SCALES)) + draw(st.sampled_from(OFFSETS))
    if X.size and draw(st.integers(0, 9)) == 0:
        X.flat[rng.integers(0, X.size)] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    return X


def as_container(draw, X):
    kind = draw(
        st.sampled_from(
            ["float"] * 6
            + ["float32", "int", "bool", "str", "object", "list", "frame"]
            + ["sparse", "1d", "3d"]
        )
    )
    with np.errstate(over="ignore", invalid="ignore"):
        if kind == "float32":
            return X.astype(np.float32)
        if kind == "int":
            return np.nan_to_num(X * 10).astype(np.int64)
        if kind == "bool":
            return X > 0
        if kind == "str":
            return X.astype(str)
        if kind == "object":
            return X.astype(object)
        if kind == "list":
            return X.tolist()
    if kind == "frame":
        pd = pytest.importorskip("pandas")
        return pd.DataFrame(X, columns=[f"c{j}" for j in range(X.shape[1])])
    if kind == "sparse":
        return sp.csr_matrix(np.nan_to_num(X))
    if kind == "1d":
        return X[:, 0]
    if kind == "3d":
        return X[:, :, None]
    return X


@st.composite
def targets(draw, n):
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    kind = draw(
        st.sampled_from(
            ["finite"] * 6 + ["2d", "nan", "short", "numeric_str", "words", "bool", "sparse"]
        )
    )
    y = rng.normal(size=n)
    if kind == "2d":
        return rng.normal(size=(n, 2))
    if kind == "nan":
        y[0] = np.nan
    elif kind == "short":
        return y[: max(0, n - 1)]
    elif kind == "numeric_str":
        return y.astype(str)
    elif kind == "words":
        return np.array(["a"] * n)
    elif kind == "bool":
        return y > 0
    elif kind == "sparse":
        return sp.csr_matrix(y[:, None])
    return y


@st.composite
def weights(draw, n):
    kind = draw(st.sampled_from(["none"] * 4 + ["ones", "zeros", "negative", "nan", "mixed"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    if kind == "none":
        return None
    w = rng.uniform(0.1, 3.0, size=n)
    if kind == "ones":
        return np.ones(n)
    if kind == "zeros":
        return np.zeros(n)
    if kind == "negative":
        w[0] = -1.0
    elif kind == "nan":
        w[0] = np.nan
    elif kind == "mixed" and n > 1:
        w[rng.integers(0, n, size=max(1, n // 2))] = 0.0
    return w


@st.composite
def regression_problem(draw):
    X = draw(coordinates())
    n = X.shape[0]
    return X, as_container(draw, X), draw(targets(n)), draw(weights(n))


RHOS = st.sampled_from([0.0, 1e-3, 1.0, 1e308, True, -1.0, np.nan, "big"])
DEGREES = st.sampled_from([1, 1, 2, True, 3])


def finite_input(X, y, w):
    ok = isinstance(X, np.ndarray) and X.dtype == float and np.all(np.isfinite(X))
    y = np.asarray(y.toarray() if sp.issparse(y) else y)
    ok = ok and y.dtype.kind == "f" and np.all(np.isfinite(y))
    return ok and (w is None or np.all(np.isfinite(w)))


def check_prediction(pred, n_q, y):
    y = np.asarray(y.toarray() if sp.issparse(y) else y)
    expected = (n_q,) if y.ndim == 1 else (n_q, y.shape[1])
    assert pred.shape == expected
    assert np.all(np.isfinite(pred)), pred


def check_outcome(result, exc, X, y, w, n_q):
    if exc is not None:
        check_error(exc)
        return
    if finite_input(X, y, w):
        check_prediction(result, n_q, y)


# ------------------------------------------------- bugs found in others' code
# Cases the fuzz test found in code the regressor's owner does not own. Each
# gets a strict xfail regression test and the fuzz tests skip exactly that
# class of input (``assume``) until its owner fixes it; then it becomes a
# plain test (K1-K5 below were fixed that way).
# Found by this fuzz test in other owners' code and fixed there; kept as
# regression tests. K1: ThinPlateSplineCV did not validate y (numeric strings
# gave UFuncTypeError, sparse y "matmul: dimension mismatch" or IndexError).
# K2: rhos / scale**2 overflowed for huge rho or extreme coordinate spans
# (RuntimeWarning, ZeroDivisionError, OverflowError). K3: LocalTPSSmoother on
# coordinates of ~1e154 (neighbour distances overflowed -> IndexError).
# K4: the search's general path on sparse y (IndexError). K5: LocalTPSSmoother
# with criterion="gcv" on coordinates of ~1e154 (OverflowError).
def test_k4_search_general_path_sparse_y():
    # K4: sparse y with a grid over degree gave IndexError on the general path.
    X = np.random.default_rng(0).uniform(size=(12, 1))
    y = sp.csr_matrix(X)
    search = BootstrapLOOSearchCV(
        ThinPlateSplineRegressor(), {"rho": [0.1], "degree": [1, 2]}, n_bootstraps=5
    )
    with pytest.raises(TypeError, match="y must be a dense") as info:
        search.fit(X, y)
    check_error(info.value)


def test_k5_local_smoother_gcv_huge_coordinates():
    # K5: criterion="gcv" on coordinates of ~1e154 raised OverflowError.
    X = np.random.default_rng(0).uniform(-1, 1, size=(12, 3)) * 1e154
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            out = LocalTPSSmoother(n_neighbors=6, degree=1, criterion="gcv").fit_transform(X)
        except (ValueError, TypeError) as exc:
            check_error(exc)
        else:
            assert np.all(np.isfinite(out))


@pytest.mark.parametrize("kind", ["str", "sparse"])
def test_found_cv_y_validation(kind):
    X = np.random.default_rng(0).uniform(size=(12, 2))
    y = X[:, 0].astype(str) if kind == "str" else sp.csr_matrix(X[:, :1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            cv = ThinPlateSplineCV(rhos=[0.0, 0.1], n_bootstraps=5, random_state=0).fit(X, y)
        except (ValueError, TypeError) as exc:
            check_error(exc)
        else:
            assert np.all(np.isfinite(cv.predict(X)))


@pytest.mark.parametrize(("c", "rho"), [(1.0, 1e308), (1e-300, 1.0), (1e160, 0.0)])
def test_found_cv_rho_overflow(c, rho):
    X = np.random.default_rng(0).uniform(size=(12, 2))
    y = X[:, 0] + X[:, 1]
    with warnings.catch_warnings():
        warnings.filterwarnings("error", category=RuntimeWarning)
        warnings.filterwarnings("ignore", category=UserWarning)
        cv = ThinPlateSplineCV(rhos=[rho], n_bootstraps=5, random_state=0).fit(X * c, y)
    np.testing.assert_allclose(cv.predict(X * c), y, atol=1e-9)


def test_found_local_smoother_huge_coordinates():
    X = np.random.default_rng(0).uniform(-1, 1, size=(12, 3)) * 1e154
    with warnings.catch_warnings():
        warnings.filterwarnings("error", category=RuntimeWarning, module=r"skrbf(\.|$)")
        try:
            out = LocalTPSSmoother(n_neighbors=6, degree=1, criterion="loo").fit_transform(X)
        except (ValueError, TypeError) as exc:
            check_error(exc)
        else:
            assert out.shape == X.shape and np.all(np.isfinite(out))


# ------------------------------------------------------------------ tests
@FUZZ
@given(problem=regression_problem(), rho=RHOS, degree=DEGREES)
def test_fuzz_regressor(problem, rho, degree):
    X, Xc, y, w = problem

    def fit_predict():
        reg = ThinPlateSplineRegressor(rho=rho, degree=degree).fit(Xc, y, sample_weight=w)
        return reg.predict(Xc)

    result, exc = run(fit_predict)
    check_outcome(result, exc, X, y, w, X.shape[0])


@FUZZ
@given(
    problem=regression_problem(),
    degree=st.sampled_from([1, 2]),
    criterion=st.sampled_from(["bootstrap_loo", "632plus", "loo", "gcv"]),
)
def test_fuzz_tps_cv(problem, degree, criterion):
    X, Xc, y, w = problem

    def fit_predict():
        cv = ThinPlateSplineCV(
            degree=degree,
            criterion=criterion,
            rhos=[0.0, 1e-3, 1.0],
            n_bootstraps=5,
            random_state=0,
        ).fit(Xc, y, sample_weight=w)
        return cv.predict(Xc)

    result, exc = run(fit_predict)
    check_outcome(result, exc, X, y, w, X.shape[0])


@FUZZ
@given(
    problem=regression_problem(),
    grid=st.sampled_from([{"rho": [0.0, 0.1]}, {"rho": [0.1], "degree": [1, 2]}, {"rho": [1e308]}]),
)
def test_fuzz_search(problem, grid):
    X, Xc, y, _ = problem

    def fit_predict():
        search = BootstrapLOOSearchCV(
            ThinPlateSplineRegressor(), grid, n_bootstraps=5, random_state=0
        ).fit(Xc, y)
        return search.predict(Xc)

    result, exc = run(fit_predict)
    check_outcome(result, exc, X, y, None, X.shape[0])


@FUZZ
@given(problem=regression_problem(), rho=st.sampled_from([0.0, 0.1, 1e308]))
def test_fuzz_error_estimates(problem, rho):
    X, Xc, y, _ = problem
    est = ThinPlateSplineRegressor(rho=rho)

    def estimates():
        cv = BootstrapLOOSplitter(n_bootstraps=5, random_state=0)
        return np.array(
            [bootstrap_loo_error(est, Xc, y, cv=cv), training_error(est, Xc, y)], dtype=float
        )

    result, exc = run(estimates)
    if exc is not None:
        check_error(exc)
    elif finite_input(X, y, None):
        assert np.all(np.isfinite(result)) and np.all(result >= 0), result


@st.composite
def clouds(draw):
    X = draw(coordinates(min_n=1, max_n=40, d=3))
    return X, as_container(draw, X)


@FUZZ
@given(
    cloud=clouds(),
    k=st.sampled_from([6, 10, 15]),
    degree=st.sampled_from([1, "auto"]),
    criterion=st.sampled_from(["loo", "gcv", "bootstrap_loo"]),
)
def test_fuzz_local_smoother(cloud, k, degree, criterion):
    X, Xc = cloud

    def smooth():
        est = LocalTPSSmoother(
            n_neighbors=k, degree=degree, criterion=criterion, n_bootstraps=5, random_state=0
        )
        return est.fit_transform(Xc)

    result, exc = run(smooth)
    if exc is not None:
        check_error(exc)
    elif isinstance(X, np.ndarray) and np.all(np.isfinite(X)) and X.dtype == float:
        assert result.shape == X.shape
        assert np.all(np.isfinite(result))


@FUZZ
@given(
    cloud=coordinates(min_n=0, max_n=8, d=3),
    suffix=st.sampled_from([".xyz", ".ply"]),
    normals=st.booleans(),
)
def test_fuzz_point_cloud_round_trip(cloud, suffix, normals):
    if suffix == ".ply":
        pytest.importorskip("plyfile")
    nrm = np.ones_like(cloud) if normals else None
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "cloud" + suffix)
        _, exc = run(lambda: write_point_cloud(path, cloud, nrm))
        if exc is not None:
            check_error(exc)
            assert not os.listdir(tmp), "a failed write left a file behind"
            return
        back, exc = run(lambda: read_point_cloud(path))
        if exc is not None:
            check_error(exc)
            return
        pts = back[0] if isinstance(back, tuple) else back
        np.testing.assert_array_equal(pts, cloud)


@FUZZ
@given(
    text=st.text(alphabet="0123456789 .-+eE\nnaifNAIF,#\t", max_size=80),
    suffix=st.sampled_from([".xyz", ".txt", ".ply", ""]),
)
def test_fuzz_read_adversarial_files(text, suffix):
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "in" + suffix)
        with open(path, "w") as f:
            f.write(text)
        result, exc = run(lambda: read_point_cloud(path))
        if exc is not None:
            check_error(exc)
            return
        pts = result[0] if isinstance(result, tuple) else result
        assert pts.ndim == 2 and pts.shape[1] == 3
        assert np.all(np.isfinite(pts))


@pytest.mark.parametrize("rho, factor", [(1e308, 1.0), (1.0, 1e-155), (1.0, 1e150)])
def test_rank_reduced_path_at_extreme_rho_and_scales(rho, factor):
    # The rank-reduced path converts rho with the one core conversion
    # (rho_to_normalized): no OverflowError, no NaN, at any representable scale.
    X = np.random.default_rng(0).uniform(size=(60, 2)) * factor
    y = np.sin(3 * X[:, 0] / factor) + X[:, 1] / factor
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reg = ThinPlateSplineRegressor(rho=rho, n_basis=20, random_state=0).fit(X, y)
        cv = ThinPlateSplineCV([0.0, rho], n_basis=20, criterion="gcv", random_state=0).fit(X, y)
    assert np.all(np.isfinite(reg.predict(X)))
    assert np.all(np.isfinite(cv.predict(X)))
