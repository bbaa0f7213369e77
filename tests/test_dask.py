"""Every joblib-parallel part of skrbf under joblib's Dask backend.

Each search runs once with ``n_jobs=1`` (sequential, in this process) and
once inside ``joblib.parallel_config(backend="dask")`` with a
``distributed.Client`` of a two-worker ``LocalCluster`` (worker processes, so
every task is pickled and shipped), and the results must be *identical*:
skrbf's own small systems (every engine task, every regressor fit of a few
hundred points) run BLAS on one thread, and the work items and their order
are fixed, so neither the number of workers nor where they run may change a
single bit.

Needs the optional ``dask`` extra (``pip install "skrbf[dask]"``); skipped
otherwise.
"""

import warnings

import numpy as np
import pytest
from sklearn.base import clone

distributed = pytest.importorskip("distributed")
joblib = pytest.importorskip("joblib")

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor  # noqa: E402
from skrbf.datasets import make_franke  # noqa: E402
from skrbf.model_selection import (  # noqa: E402
    BootstrapLOOSearchCV,
    BootstrapLOOSplitter,
    bootstrap_loo_error,
)

# Small B on purpose (fast); a point that lands in every bootstrap set is
# reported by a warning and left out of Eq. 7 the same way on both sides.
pytestmark = pytest.mark.filterwarnings("ignore:.*were in every bootstrap set:UserWarning")


def on_dask(client, fn):
    """Run ``fn()`` under the Dask backend; check that tasks reached the workers."""
    with distributed.get_task_stream(client) as stream:
        with joblib.parallel_config(backend="dask"):
            out = fn()
    assert len(stream.data) > 0, "no task ran on the Dask cluster"
    return out


def assert_same_results(a, b):
    """Equal ``cv_results_`` dicts: same keys, bit-identical numbers (NaN == NaN)."""
    assert sorted(a) == sorted(b)
    for key in a:
        if key == "params":
            assert a[key] == b[key]
            continue
        x, y = np.asarray(a[key]), np.asarray(b[key])
        if x.dtype == object:
            assert list(x) == list(y), key
        else:
            np.testing.assert_array_equal(x, y, err_msg=key)


# ---------------------------------------------------------------- ThinPlateSplineCV
@pytest.mark.parametrize(
    "n_samples, degree, n_jobs",
    [
        (120, 1, -1),  # bootstrap sets of ~76 points: stacked batches (batched eigh)
        (300, 2, 2),  # ~190 points: one tridiagonal reduction per set
    ],
)
def test_tps_cv_dask_equals_sequential(client, n_samples, degree, n_jobs):
    X, y = make_franke(n_samples, noise=0.1, random_state=0)
    params = dict(rhos=12, degree=degree, n_bootstraps=12, random_state=0)
    ref = ThinPlateSplineCV(**params, n_jobs=1).fit(X, y)
    got = on_dask(client, lambda: ThinPlateSplineCV(**params, n_jobs=n_jobs).fit(X, y))
    assert got.rho_ == ref.rho_
    assert got.best_index_ == ref.best_index_
    assert_same_results(got.cv_results_, ref.cv_results_)
    np.testing.assert_array_equal(got.point_errors_, ref.point_errors_)
    np.testing.assert_array_equal(got.predict(X[:20]), ref.predict(X[:20]))


def test_tps_cv_dask_multi_output_and_weights(client):
    X, y = make_franke(150, noise=0.1, random_state=1)
    Y = np.column_stack([y, y**2])
    w = np.random.default_rng(0).uniform(0.5, 2.0, size=y.size)
    cv = BootstrapLOOSplitter(8, random_state=3)
    params = dict(rhos=[0.0, 1e-5, 1e-3, 1e-1], cv=cv, loss="squared")
    ref = ThinPlateSplineCV(**params, n_jobs=1).fit(X, Y, sample_weight=w)
    got = on_dask(client, lambda: ThinPlateSplineCV(**params, n_jobs=-1).fit(X, Y, sample_weight=w))
    assert_same_results(got.cv_results_, ref.cv_results_)


# ------------------------------------------------------------- BootstrapLOOSearchCV
def test_search_general_path_dask_equals_sequential(client):
    X, y = make_franke(80, noise=0.1, random_state=2)
    grid = {"degree": [1, 2], "rho": [1e-4, 1e-2]}
    params = dict(n_bootstraps=10, random_state=0)
    ref = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, **params, n_jobs=1).fit(X, y)
    got = on_dask(
        client,
        lambda: BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, **params, n_jobs=-1).fit(
            X, y
        ),
    )
    assert not got.fast_path_ and not ref.fast_path_
    assert got.best_params_ == ref.best_params_
    assert_same_results(got.cv_results_, ref.cv_results_)
    np.testing.assert_array_equal(got.point_errors_, ref.point_errors_)


def test_search_fast_path_dask_equals_sequential(client):
    X, y = make_franke(150, noise=0.1, random_state=3)
    grid = {"rho": [0.0, 1e-5, 1e-4, 1e-3, 1e-2]}
    params = dict(n_bootstraps=10, random_state=0)
    ref = BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, **params, n_jobs=1).fit(X, y)
    got = on_dask(
        client,
        lambda: BootstrapLOOSearchCV(ThinPlateSplineRegressor(), grid, **params, n_jobs=2).fit(
            X, y
        ),
    )
    assert got.fast_path_ and ref.fast_path_
    assert_same_results(got.cv_results_, ref.cv_results_)


# --------------------------------------------------------------- bootstrap_loo_error
def test_bootstrap_loo_error_dask_equals_sequential(client):
    X, y = make_franke(80, noise=0.1, random_state=4)
    est = ThinPlateSplineRegressor(rho=1e-3)
    cv = BootstrapLOOSplitter(10, random_state=0)
    ref = bootstrap_loo_error(est, X, y, cv=cv, n_jobs=1, return_details=True)
    got = on_dask(
        client, lambda: bootstrap_loo_error(est, X, y, cv=cv, n_jobs=-1, return_details=True)
    )
    for field in ref.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(got, field), getattr(ref, field), err_msg=field)


# ------------------------------------------------------------------ LocalTPSSmoother
def _cloud(n=300, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, size=(n, 2))
    clean = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0]) * np.cos(uv[:, 1])])
    return clean + rng.normal(scale=0.02, size=clean.shape)


@pytest.mark.parametrize("selection", ["pooled", "local"])
def test_local_smoother_dask_equals_sequential(client, selection):
    surface = pytest.importorskip("skrbf.surface")
    points = _cloud(200)  # "local": a bootstrap curve per point, the test's cost
    params = dict(
        n_neighbors=20,
        criterion="bootstrap_loo",  # the default, "loo", makes no bootstrap fits
        n_bootstraps=8,
        n_select=60,
        selection=selection,
        chunk_size=70,  # several chunks (three), each a separate parallel call
        random_state=0,
    )
    ref = surface.LocalTPSSmoother(**params, n_jobs=1).fit(points)
    got = on_dask(client, lambda: surface.LocalTPSSmoother(**params, n_jobs=-1).fit(points))
    np.testing.assert_array_equal(got.smoothed_points_, ref.smoothed_points_)
    np.testing.assert_array_equal(got.rho_, ref.rho_)
    np.testing.assert_array_equal(got.degree_, ref.degree_)
    if selection == "pooled":
        assert sorted(got.selection_curves_, key=str) == sorted(ref.selection_curves_, key=str)
        for key, curve in ref.selection_curves_.items():
            np.testing.assert_array_equal(got.selection_curves_[key], curve)


# ---------------------------------------------------------- in-process workers
def test_in_process_workers_agree_and_restore_blas():
    threadpoolctl = pytest.importorskip("threadpoolctl")

    def blas_threads():
        return [
            i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"
        ]

    X, y = make_franke(300, noise=0.1, random_state=5)
    est = ThinPlateSplineRegressor(rho=1e-3)
    cv = BootstrapLOOSplitter(30, random_state=0)
    ref = bootstrap_loo_error(est, X, y, cv=cv, n_jobs=1)
    before = blas_threads()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cluster = distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
        )
    with cluster, distributed.Client(cluster), joblib.parallel_config(backend="dask"):
        got = [bootstrap_loo_error(est, X, y, cv=cv, n_jobs=-1) for _ in range(3)]
    # The process-wide BLAS limit is shared by concurrent tasks and restored
    # by the last one out.
    assert blas_threads() == before
    # Bit-identity holds for worker processes (tested above). In threads of
    # one process OpenBLAS does not take the thread-count limit from a
    # non-main thread, so LAPACK may block differently: equal to rounding.
    assert got[0] == got[1] == got[2]
    np.testing.assert_allclose(got, [ref] * 3, rtol=1e-12)


# ------------------------------------- dask arrays in the rank-reduced fit (issue 9)
def _lowrank_data(n=6000, seed=0, t=1):
    X, y = make_franke(n, noise=0.05, random_state=seed)
    if t == 2:
        y = np.column_stack([y, np.cos(2 * X[:, 1])])
    w = np.random.default_rng(seed).uniform(0.5, 2.0, n)
    w[::17] = 0.0  # zero weights: the centres are drawn among the others
    return X, y, w


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / np.abs(b).max())


def _on_workers(client, fn):
    with distributed.get_task_stream(client) as stream:
        out = fn()
    assert len(stream.data) > 0, "no task ran on the Dask cluster"
    return out


@pytest.mark.parametrize(
    "t, chunks",
    [
        (2, (700, 1234)),  # two targets, nine row chunks, y's chunks re-aligned to X's
        (1, (2500, 6000)),  # one target, three row chunks, y in one chunk
    ],
)
def test_dask_regressor_equals_in_memory(client, t, chunks):
    da = pytest.importorskip("dask.array")
    X, y, w = _lowrank_data(t=t)  # 6000 rows > K_CHECK_ROWS: the k-check subsamples
    params = dict(rho=1e-4, n_basis=60, random_state=0)
    ref = ThinPlateSplineRegressor(**params).fit(X, y, sample_weight=w)
    Xd = da.from_array(X, chunks=(chunks[0], 1))  # column chunks are merged
    yd = da.from_array(y, chunks=chunks[1])  # rows re-aligned to X's chunks
    got = _on_workers(
        client, lambda: ThinPlateSplineRegressor(**params).fit(Xd, yd, sample_weight=w)
    )
    # the same centres whatever the chunking
    np.testing.assert_array_equal(got.centers_, ref.centers_)
    assert got.n_basis_ == ref.n_basis_ == 60 and got.n_features_in_ == 2
    assert _rel(got.rbf_coef_, ref.rbf_coef_) < 1e-10
    assert _rel(got.poly_coef_, ref.poly_coef_) < 1e-10
    assert got.effective_dof_ == pytest.approx(ref.effective_dof_, rel=1e-10)
    assert got.k_check_["k_index"] == pytest.approx(ref.k_check_["k_index"], rel=1e-10)
    assert got.k_check_["p_value"] == ref.k_check_["p_value"]
    Q = X[:300]
    assert _rel(got.predict(Q), ref.predict(Q)) < 1e-10
    # predict on a dask array is a dask array of the same row chunks
    Qd = da.from_array(Q, chunks=(128, 2))
    lazy = got.predict(Qd)
    assert isinstance(lazy, da.Array) and lazy.chunks[0] == Qd.chunks[0]
    assert lazy.shape == ref.predict(Q).shape
    np.testing.assert_allclose(_on_workers(client, lazy.compute), got.predict(Q), rtol=1e-12)
    mean, std = got.predict(Qd, return_std=True)
    m2, s2 = got.predict(Q, return_std=True)
    np.testing.assert_allclose(mean.compute(), m2, rtol=1e-12)
    np.testing.assert_allclose(std.compute(), s2, rtol=1e-12)  # BLAS blocks by query chunk


@pytest.mark.parametrize("criterion", ["gcv", "reml"])
def test_dask_cv_equals_in_memory(client, criterion):
    da = pytest.importorskip("dask.array")
    X, y, w = _lowrank_data(4000, seed=1)
    params = dict(criterion=criterion, n_basis=50, random_state=0)
    ref = ThinPlateSplineCV(**params).fit(X, y, sample_weight=w)
    Xd, yd, wd = (da.from_array(a, chunks=900) for a in (X, y, w))
    got = _on_workers(client, lambda: ThinPlateSplineCV(**params).fit(Xd, yd, sample_weight=wd))
    assert got.best_index_ == ref.best_index_
    assert got.rho_ == pytest.approx(ref.rho_, rel=1e-10)
    assert _rel(got.rhos_, ref.rhos_) < 1e-10
    for col in ("gcv", "reml", "effective_dof"):
        ok = np.isfinite(ref.cv_results_[col])
        assert _rel(got.cv_results_[col][ok], ref.cv_results_[col][ok]) < 1e-10
    assert got.noise_std_ == pytest.approx(ref.noise_std_, rel=1e-10)
    np.testing.assert_array_equal(got.best_estimator_.centers_, ref.best_estimator_.centers_)
    assert _rel(got.predict(X[:200]), ref.predict(X[:200])) < 1e-10
    lazy = got.predict(da.from_array(X[:200], chunks=64))
    assert isinstance(lazy, da.Array)
    assert _rel(lazy.compute(), ref.predict(X[:200])) < 1e-10


def _with_duplicates(X, y, w):
    """Copies of some locations within a chunk and across chunks (other targets)."""
    rng = np.random.default_rng(7)
    src = rng.choice(X.shape[0], 150, replace=False)
    X2 = np.vstack([X, X[src], X[src[:40]]])
    y2 = np.concatenate([y, y[src] + 0.05 * rng.normal(size=(150,) + y.shape[1:])])
    y2 = np.concatenate([y2, y[src[:40]] - 0.02])
    w2 = np.concatenate([w, rng.uniform(0.5, 2.0, 190)])
    X2[src[:5]] = -0.0 * X2[src[:5]] + X2[src[:5]]  # -0.0 + x is x: still equal rows
    return X2, y2, w2


@pytest.mark.parametrize("t, loss", [(1, "absolute"), (2, "squared")])
def test_dask_cv_loo_equals_in_memory(client, t, loss):
    # Exact leave-one-out by a second pass over the chunks: every location is
    # left out with all its copies, also when they sit in different chunks.
    da = pytest.importorskip("dask.array")
    X, y, w = _with_duplicates(*_lowrank_data(3500, seed=5, t=t))
    params = dict(criterion="loo", n_basis=50, random_state=0, loss=loss)
    ref = ThinPlateSplineCV(**params).fit(X, y, sample_weight=w)
    Xd, yd, wd = (da.from_array(a, chunks=800) for a in (X, y, w))
    got = _on_workers(client, lambda: ThinPlateSplineCV(**params).fit(Xd, yd, sample_weight=wd))
    assert got.best_index_ == ref.best_index_
    assert got.rho_ == pytest.approx(ref.rho_, rel=1e-10)
    for col in ("loo_error", "training_error", "gcv", "reml", "effective_dof"):
        ok = np.isfinite(ref.cv_results_[col])
        assert ok.sum() >= ok.size - 1, col
        np.testing.assert_array_equal(np.isfinite(got.cv_results_[col]), ok, err_msg=col)
        assert _rel(got.cv_results_[col][ok], ref.cv_results_[col][ok]) < 1e-10, col
    assert got.best_error_ == pytest.approx(ref.best_error_, rel=1e-10)
    assert np.isnan(got.cv_results_["no_information_error"]).all()  # needs all fits at once
    assert _rel(got.predict(X[:200]), ref.predict(X[:200])) < 1e-10


def test_dask_loo_needs_the_copies_in_other_chunks(client, monkeypatch):
    # Without the table of locations repeated across chunks the curve differs:
    # the test above checks something.
    da = pytest.importorskip("dask.array")
    import skrbf._dask as sd

    X, y, w = _with_duplicates(*_lowrank_data(3500, seed=5))
    params = dict(criterion="loo", n_basis=50, random_state=0)
    ref = ThinPlateSplineCV(**params).fit(X, y, sample_weight=w)
    empty = (np.empty((0, 2)), np.empty(0), np.empty((0, 1)))
    monkeypatch.setattr(sd, "_repeated_table", lambda parts: empty)
    Xd, yd, wd = (da.from_array(a, chunks=800) for a in (X, y, w))
    got = ThinPlateSplineCV(**params).fit(Xd, yd, sample_weight=wd)
    ok = np.isfinite(ref.cv_results_["loo_error"])
    assert _rel(got.cv_results_["loo_error"][ok], ref.cv_results_["loo_error"][ok]) > 1e-6


def test_dask_cv_gcv_small_n_has_the_row_columns_of_in_memory(client):
    da = pytest.importorskip("dask.array")
    X, y, w = _lowrank_data(2500, seed=6)
    params = dict(criterion="gcv", n_basis=40, random_state=0)
    ref = ThinPlateSplineCV(**params).fit(X, y, sample_weight=w)
    got = ThinPlateSplineCV(**params).fit(
        da.from_array(X, chunks=600), da.from_array(y, chunks=600), sample_weight=w
    )
    for col in ("loo_error", "training_error"):
        assert np.isfinite(ref.cv_results_[col]).all()
        assert _rel(got.cv_results_[col], ref.cv_results_[col]) < 1e-10


def test_dask_repeated_locations_found_across_chunks():
    from skrbf._dask import _chunk_hashes, _merge_hashes, _repeated_table, _row_hash

    X = np.array([[0.0, 1.0], [2.0, 3.0], [-0.0, 1.0], [4.0, 5.0], [2.0, 3.0], [6.0, 7.0]])
    assert _row_hash(X)[0] == _row_hash(X)[2]  # -0.0 and 0.0: one location
    a, b, c = _chunk_hashes(X[:2]), _chunk_hashes(X[2:4]), _chunk_hashes(X[4:])
    _, repeated = _merge_hashes(_merge_hashes(a, b), c)
    np.testing.assert_array_equal(np.sort(repeated), np.sort(_row_hash(X[:2])))
    parts = [(X[[0, 1]], np.array([1.0, 2.0]), np.array([[1.0], [3.0]])),
             (X[[2]], np.array([3.0]), np.array([[5.0]])),
             (X[[4]], np.array([2.0]), np.array([[7.0]]))]  # fmt: skip
    Xu, wg, yg = _repeated_table(parts)
    assert Xu.shape == (2, 2)
    i0 = int(np.flatnonzero((Xu == [0.0, 1.0]).all(axis=1))[0])
    assert wg[i0] == 4.0 and yg[i0, 0] == pytest.approx((1.0 + 15.0) / 4.0)
    assert wg[1 - i0] == 4.0 and yg[1 - i0, 0] == pytest.approx((6.0 + 14.0) / 4.0)


def test_dask_given_centers_and_unit_weights(client):
    da = pytest.importorskip("dask.array")
    X, y, _ = _lowrank_data(3000, seed=2)
    C = X[:70]
    ref = ThinPlateSplineRegressor(1e-3, centers=C, n_basis=40).fit(X, y)
    got = ThinPlateSplineRegressor(1e-3, centers=C, n_basis=40).fit(
        da.from_array(X, chunks=1000), da.from_array(y, chunks=1000)
    )
    np.testing.assert_array_equal(got.centers_, ref.centers_)
    assert _rel(got.predict(X[:100]), ref.predict(X[:100])) < 1e-10


@pytest.mark.parametrize(
    "spread",
    [
        pytest.param(lambda X: X * 1e-310, id="span-below-tiny"),
        pytest.param(lambda X: X * 1.5e308, id="scale-overflows"),
    ],
)
def test_dask_degenerate_span_same_message_as_in_memory(client, spread):
    da = pytest.importorskip("dask.array")
    X, y, _ = _lowrank_data(600, seed=4)
    X = spread(2.0 * X - 1.0)
    reg = ThinPlateSplineRegressor(1e-3, n_basis=30, random_state=0)
    with pytest.raises(ValueError) as mem:
        clone(reg).fit(X, y)
    with pytest.raises(ValueError) as lazy:
        clone(reg).fit(da.from_array(X, chunks=(200, 2)), da.from_array(y, chunks=200))
    assert "rescale X" in str(mem.value)
    assert str(lazy.value) == str(mem.value)


def test_dask_bad_input(client):
    da = pytest.importorskip("dask.array")
    X, y, w = _lowrank_data(600, seed=3)
    Xd, yd = da.from_array(X, chunks=200), da.from_array(y, chunks=200)
    reg = ThinPlateSplineRegressor(1e-3, n_basis=30, random_state=0)
    with pytest.raises(ValueError, match="n_basis=k"):
        ThinPlateSplineRegressor(1e-3).fit(Xd, yd)
    with pytest.raises(ValueError, match="n_basis=k"):
        ThinPlateSplineCV(criterion="gcv").fit(Xd, yd)
    unknown = Xd[Xd[:, 0] > -np.inf]  # boolean indexing: unknown chunk sizes
    with pytest.raises(ValueError, match="unknown chunk sizes"):
        reg.fit(unknown, yd)
    with pytest.raises(ValueError, match="unknown chunk sizes"):
        reg.fit(Xd, yd[yd > -np.inf])
    with pytest.raises(ValueError, match="inconsistent numbers of samples"):
        reg.fit(Xd, yd[:500])
    bad = X.copy()
    bad[450, 1] = np.nan
    with pytest.raises(ValueError, match="NaN or infinity"):
        reg.fit(da.from_array(bad, chunks=200), yd)
    with pytest.raises(ValueError, match="Negative"):
        reg.fit(Xd, yd, sample_weight=da.from_array(-w, chunks=100))
    with pytest.raises(ValueError, match="zero for every sample"):
        reg.fit(Xd, yd, sample_weight=da.zeros(600, chunks=200))
    with pytest.raises(ValueError, match="numeric"):
        reg.fit(da.from_array(X.astype(str), chunks=200), yd)
    for criterion in ("bootstrap_loo", "632plus"):
        with pytest.raises(ValueError, match="refits every bootstrap set"):
            ThinPlateSplineCV(criterion=criterion, n_basis=30).fit(Xd, yd)
    fitted = reg.fit(Xd, yd)
    with pytest.raises(ValueError, match="features"):
        fitted.predict(da.ones((10, 3), chunks=5))


@pytest.mark.parametrize("t", [1, 2])
def test_dask_discretize_equals_in_memory(client, t):
    # Each chunk is reduced to per-cell sums on its worker; the sums are
    # merged by cell id and the fit is built from them as in memory.
    da = pytest.importorskip("dask.array")
    X, y, w = _lowrank_data(5000, seed=2, t=t)
    params = dict(rho=1e-4, n_basis=50, discretize=30, random_state=0)
    ref = ThinPlateSplineRegressor(**params).fit(X, y, sample_weight=w)
    for chunks in (700, 2600):
        Xd, yd, wd = (da.from_array(a, chunks=chunks) for a in (X, y, w))
        got = _on_workers(
            client,
            lambda Xd=Xd, yd=yd, wd=wd: ThinPlateSplineRegressor(**params).fit(
                Xd, yd, sample_weight=wd
            ),
        )
        assert got.n_cells_ == ref.n_cells_
        np.testing.assert_allclose(got.centers_, ref.centers_, rtol=1e-13)
        assert _rel(got.predict(X[:200]), ref.predict(X[:200])) < 1e-10
        assert got.effective_dof_ == pytest.approx(ref.effective_dof_, rel=1e-10)
    cv_params = dict(criterion="reml", n_basis=50, discretize="auto", random_state=0)
    cref = ThinPlateSplineCV(**cv_params).fit(X, y, sample_weight=w)
    Xd, yd, wd = (da.from_array(a, chunks=900) for a in (X, y, w))
    got = _on_workers(client, lambda: ThinPlateSplineCV(**cv_params).fit(Xd, yd, sample_weight=wd))
    assert got.best_index_ == cref.best_index_ and got.n_cells_ == cref.n_cells_
    for col in ("gcv", "reml", "effective_dof"):
        ok = np.isfinite(cref.cv_results_[col])
        assert _rel(got.cv_results_[col][ok], cref.cv_results_[col][ok]) < 1e-10
    assert _rel(got.predict(X[:200]), cref.predict(X[:200])) < 1e-10
    with pytest.raises(ValueError, match="needs the rows themselves"):
        ThinPlateSplineCV(criterion="loo", n_basis=50, discretize=30).fit(Xd, yd)


@pytest.mark.parametrize(
    "extreme, other",
    [
        pytest.param(1e200, 1.0, id="huge-on-zero-weight"),
        pytest.param(1.0, 1e-200, id="only-zero-weight-row-is-not-tiny"),
    ],
)
def test_dask_target_magnitude_over_positive_rows_as_in_memory(client, extreme, other):
    # A zero weight removes the row (in memory as in scikit-learn), so the
    # largest |y| is taken over the rows of positive weight; Dask must refuse
    # or accept the same data.
    da = pytest.importorskip("dask.array")
    X, y, w = _lowrank_data(600, seed=5)
    y = other * y
    w[7] = 0.0
    y[7] = extreme  # the only row of this size has zero weight
    cv = ThinPlateSplineCV(criterion="gcv", n_basis=30, random_state=0)
    Xd, yd, wd = (da.from_array(a, chunks=200) for a in (X, y, w))
    if other < 1.0:  # refused on both sides (the kept rows are tiny), same message
        with pytest.raises(ValueError, match=r"largest \|y\|") as mem:
            clone(cv).fit(X, y, sample_weight=w)
        with pytest.raises(ValueError, match=r"largest \|y\|") as lazy:
            _on_workers(client, lambda: clone(cv).fit(Xd, yd, sample_weight=wd))
        assert str(lazy.value) == str(mem.value)
    else:  # accepted on both sides: the largest |y| of the kept rows is about 1
        ref = clone(cv).fit(X, y, sample_weight=w)
        got = _on_workers(client, lambda: clone(cv).fit(Xd, yd, sample_weight=wd))
        assert got.best_index_ == ref.best_index_
        assert _rel(got.predict(X[:50]), ref.predict(X[:50])) < 1e-10
