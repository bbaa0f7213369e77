"""PartitionOfUnityTPSRegressor / CV with the patch tasks on a Dask cluster.

Each fit runs once with ``n_jobs=1`` (sequential, in this process) and once
inside ``joblib.parallel_config(backend="dask")`` with a
``distributed.Client`` of a two-worker ``LocalCluster`` (worker processes:
every block of patches is pickled, shipped and solved on a worker). The
blocks are fixed, each task runs BLAS on one thread and the results are
accumulated in task order, so every number must be *identical*. Dask
*arrays* (``X``, ``y``, weights) are computed on the cluster and give the
in-memory fit; ``predict`` of a dask array is a dask array of its row chunks.

Needs the optional ``dask`` extra; skipped otherwise.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.base import clone

distributed = pytest.importorskip("distributed")
joblib = pytest.importorskip("joblib")

from skrbf import PartitionOfUnityTPSCV, PartitionOfUnityTPSRegressor, _pou  # noqa: E402


@pytest.fixture(autouse=True)
def small_tasks(monkeypatch):
    """Blocks of 16 patches of 40 points: many tasks per fit (the default block is larger)."""
    monkeypatch.setattr(_pou, "_TASK_ENTRIES", 16 * 40 * 40)


def on_dask(client, fn):
    """Run ``fn()`` under joblib's Dask backend; check that many tasks reached the workers."""
    with distributed.get_task_stream(client) as stream:
        with joblib.parallel_config(backend="dask"):
            out = fn()
    assert len(stream.data) >= 4, "the patch blocks did not run as tasks on the Dask cluster"
    return out


def _data(n=1200, t=1, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(size=(n, 2))
    f = np.sin(5 * X[:, :1]) * np.cos(4 * X[:, 1:]) * np.arange(1, t + 1)
    y = f + 0.05 * rng.standard_normal((n, t))
    return X, (y[:, 0] if t == 1 else y), rng.uniform(size=(300, 2))


def _assert_same_fit(a, b, Xq):
    assert_array_equal(a.predict(Xq), b.predict(Xq))
    assert_array_equal(a.patch_centers_, b.patch_centers_)
    assert_array_equal(a.patch_radii_, b.patch_radii_)
    if hasattr(a, "cv_results_"):
        assert a.rho_ == b.rho_ and a.patch_size_ == b.patch_size_
        assert_array_equal(a.patch_rhos_, b.patch_rhos_)
        assert a.best_error_ == b.best_error_
        for key in ("loo_error", "gcv", "training_error", "effective_dof"):
            assert_array_equal(a.cv_results_[key], b.cv_results_[key], err_msg=key)


@pytest.mark.parametrize(
    "params",
    [
        dict(patch_size=40),  # the subset path: a second pass fits every patch
        dict(patch_size=40, n_select=None),  # every patch decomposed and stored
        dict(patch_size=[30, 80], criterion="gcv"),
        dict(patch_size=40, rho_selection="per_patch"),
    ],
    ids=["subset", "all", "sizes-gcv", "per-patch"],
)
def test_cv_on_dask_equals_sequential(client, params):
    X, y, Xq = _data()
    params = dict(params, n_select=params.get("n_select", 400))
    ref = PartitionOfUnityTPSCV(**params, n_jobs=1).fit(X, y)
    # The subset path where asked for (every point otherwise).
    subset = params["n_select"] is not None and params.get("rho_selection") != "per_patch"
    assert (ref.n_select_ < X.shape[0]) == subset
    got = on_dask(client, lambda: PartitionOfUnityTPSCV(**params, n_jobs=-1).fit(X, y))
    _assert_same_fit(ref, got, Xq)


def test_cv_on_dask_multi_output_and_weights(client):
    X, Y, Xq = _data(t=2, seed=1)
    w = np.random.default_rng(2).uniform(0.5, 2.0, X.shape[0])
    ref = PartitionOfUnityTPSCV(patch_size=40, n_jobs=1).fit(X, Y, sample_weight=w)
    got = on_dask(
        client,
        lambda: PartitionOfUnityTPSCV(patch_size=40, n_jobs=-1).fit(X, Y, sample_weight=w),
    )
    _assert_same_fit(ref, got, Xq)


@pytest.mark.parametrize("rho", [0.0, 1e-4])
def test_regressor_on_dask_equals_sequential(client, rho):
    X, y, Xq = _data(seed=3)
    ref = PartitionOfUnityTPSRegressor(rho=rho, patch_size=40, n_jobs=1).fit(X, y)
    got = on_dask(
        client, lambda: PartitionOfUnityTPSRegressor(rho=rho, patch_size=40, n_jobs=2).fit(X, y)
    )
    _assert_same_fit(ref, got, Xq)


# ------------------------------------------------------------ dask arrays
def test_fit_on_dask_arrays_equals_in_memory(client):
    """Dask X, y and weights (any chunks, even unknown sizes) fit as the numpy arrays."""
    da = pytest.importorskip("dask.array")
    X, Y, Xq = _data(t=2, seed=4)
    w = np.random.default_rng(5).uniform(0.5, 2.0, X.shape[0])
    keep = X[:, 0] > 0.05
    ref = PartitionOfUnityTPSCV(patch_size=40, n_select=400).fit(X[keep], Y[keep], w[keep])
    assert ref.n_select_ < keep.sum()  # the subset path
    Xd, Yd, wd = (da.from_array(a, chunks=(333,) + a.shape[1:]) for a in (X, Y, w))
    mask = Xd[:, 0] > 0.05  # boolean indexing: unknown chunk sizes
    with distributed.get_task_stream(client) as stream:
        got = PartitionOfUnityTPSCV(patch_size=40, n_select=400).fit(Xd[mask], Yd[mask], wd[mask])
    assert len(stream.data) > 0, "the dask arrays were not computed on the cluster"
    _assert_same_fit(ref, got, Xq)
    reg = PartitionOfUnityTPSRegressor(rho=1e-4, patch_size=40)
    _assert_same_fit(clone(reg).fit(X, Y[:, 0]), clone(reg).fit(Xd, Yd[:, 0]), Xq)


@pytest.mark.parametrize("t", [1, 2])
def test_predict_on_a_dask_array_returns_a_dask_array(client, t):
    da = pytest.importorskip("dask.array")
    X, y, _ = _data(t=t, seed=6)
    cv = PartitionOfUnityTPSCV(patch_size=40, n_select=400).fit(X, y)
    Xq = np.random.default_rng(7).uniform(-0.1, 1.1, size=(1500, 2))
    Xqd = da.from_array(Xq, chunks=(400, 1))
    out = cv.predict(Xqd)
    assert isinstance(out, da.Array)
    assert out.chunks[0] == Xqd.chunks[0] and out.shape == cv.predict(Xq).shape
    with distributed.get_task_stream(client) as stream:
        got = out.compute()
    assert len(stream.data) >= 4, "the chunks were not predicted on the cluster"
    # Each chunk is one in-memory predict: the same values to rounding.
    assert_allclose(got, cv.predict(Xq), rtol=1e-13, atol=1e-13)
    assert_array_equal(got[:400], cv.predict(Xq[:400]))
    with pytest.raises(ValueError, match="features"):
        cv.predict(da.from_array(np.zeros((10, 3))))
    with pytest.raises(ValueError, match="2D"):
        cv.predict(da.zeros(10))
