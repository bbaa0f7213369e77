"""skrbf's BLAS and kernel threads: fixed by the configuration, never by load (issue 11)."""

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from joblib import Parallel, delayed
from threadpoolctl import threadpool_info, threadpool_limits

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf._core import _kernel
from skrbf._core._kernel import (
    SMALL_SYSTEM,
    blas_context,
    blas_thread_limit,
    default_n_threads,
    single_blas_thread,
    tps_kernel,
)

#: 1-minute load averages of an idle and of a very busy machine.
IDLE, BUSY = (0.0, 0.0, 0.0), (64.0, 64.0, 64.0)


def _blas_counts():
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_kernel_threads_never_exceed_the_blas_limit(monkeypatch):
    # Pretend the process may use many cores: the cap is then the BLAS limit.
    monkeypatch.setattr(_kernel, "available_cores", lambda: 64)
    with threadpool_limits(limits=1, user_api="blas"):
        assert default_n_threads() == 1
    with single_blas_thread():
        assert default_n_threads() == 1
    with threadpool_limits(limits=2, user_api="blas"):
        assert default_n_threads() <= 2
    assert 1 <= default_n_threads() <= _kernel.MAX_KERNEL_THREADS


def test_kernel_threads_never_exceed_the_cores(monkeypatch):
    monkeypatch.setattr(_kernel, "available_cores", lambda: 1)
    assert default_n_threads() == 1


def test_single_blas_thread_restores_and_nests():
    before = _blas_counts()
    with single_blas_thread():
        assert all(c == 1 for c in _blas_counts())
        with single_blas_thread():
            assert all(c == 1 for c in _blas_counts())
        assert all(c == 1 for c in _blas_counts())  # the outer one still holds
        assert blas_thread_limit() == 1
    assert _blas_counts() == before


def test_single_blas_thread_works_in_worker_threads():
    # threadpoolctl ignores limits set by a thread other than the first one
    # that set any; the engine's tasks run as threads under joblib's
    # threading backend and must still get one BLAS thread.
    before = _blas_counts()
    with single_blas_thread():  # the main thread sets a limit first
        pass

    def in_thread():
        with single_blas_thread():
            return _blas_counts()

    with ThreadPoolExecutor(max_workers=1) as pool:
        inside = pool.submit(in_thread).result()
    assert all(c == 1 for c in inside)
    assert _blas_counts() == before
    with threadpool_limits(limits=1, user_api="blas"):  # the main thread still controls
        assert all(c == 1 for c in _blas_counts())
    assert _blas_counts() == before


def test_blas_context_depends_on_size_only(monkeypatch):
    before = _blas_counts()
    for load in (IDLE, BUSY):
        monkeypatch.setattr(os, "getloadavg", lambda load=load: load)
        with blas_context(SMALL_SYSTEM):
            assert all(c == 1 for c in _blas_counts())
        with blas_context(SMALL_SYSTEM + 1):
            assert _blas_counts() == before  # the limit in force, untouched
        with threadpool_limits(limits=1, user_api="blas"), blas_context(SMALL_SYSTEM + 1):
            assert all(c == 1 for c in _blas_counts())


def _threads_in_worker():
    return default_n_threads()


def test_joblib_workers_get_at_most_their_share():
    # loky limits each worker's BLAS to cpu_count // n_jobs threads; the
    # kernel's thread pool follows that limit inside the worker.
    out = Parallel(n_jobs=2)(delayed(_threads_in_worker)() for _ in range(2))
    assert all(1 <= t <= max(1, (os.cpu_count() or 1) // 2) for t in out)


def test_kernel_same_for_any_thread_count():
    X = np.random.default_rng(0).uniform(size=(1200, 2))
    K1 = tps_kernel(X, n_threads=1)
    K3 = tps_kernel(X, n_threads=3)
    np.testing.assert_array_equal(K1, K3)


def _data(n, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(size=(n, 2))
    y = np.sin(6 * X[:, 0]) * np.cos(4 * X[:, 1]) + 0.05 * rng.normal(size=n)
    return X, y, rng.uniform(size=(3000, 2))


def test_fit_bit_identical_on_idle_and_busy_machine(monkeypatch):
    # 700 distinct points: above SMALL_SYSTEM, where the old rule (threads
    # from the load average) switched between threaded and one-thread BLAS.
    X, y, Xq = _data(SMALL_SYSTEM + 100)
    out = {}
    for name, load in (("idle", IDLE), ("busy", BUSY)):
        monkeypatch.setattr(os, "getloadavg", lambda load=load: load)
        reg = ThinPlateSplineRegressor(rho=1e-3).fit(X, y)
        out[name] = (reg.rbf_coef_, reg.poly_coef_, reg.condition_rcond_, reg.predict(Xq))
    for a, b in zip(out["idle"], out["busy"], strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.filterwarnings("ignore:.*in every bootstrap set:UserWarning")
def test_cv_bit_identical_for_every_n_jobs_and_load(monkeypatch):
    # 650 points: the all-data decomposition is above SMALL_SYSTEM (BLAS
    # threads as configured), the bootstrap sets below it (one thread).
    X, y, Xq = _data(SMALL_SYSTEM + 50, seed=1)
    kw = {"rhos": [1e-4, 1e-3, 1e-2], "n_bootstraps": 3, "random_state": 0}
    runs = []
    for load, n_jobs in ((IDLE, None), (BUSY, 1), (IDLE, 2), (BUSY, 2)):
        monkeypatch.setattr(os, "getloadavg", lambda load=load: load)
        cv = ThinPlateSplineCV(**kw, n_jobs=n_jobs).fit(X, y)
        runs.append((cv.cv_results_, cv.rho_, cv.predict(Xq)))
    ref = runs[0]
    for res, rho, pred in runs[1:]:
        assert rho == ref[1]
        np.testing.assert_array_equal(pred, ref[2])
        for key, val in ref[0].items():
            if isinstance(val, np.ndarray) and val.dtype.kind == "f":
                np.testing.assert_array_equal(res[key], val, err_msg=key)


# ------------------------------------------------- ordered_map: the one thread pool
def test_ordered_map_yields_in_task_order_whatever_finishes_first():
    import threading
    import time

    def work(i):
        time.sleep(0.002 * (5 - i % 5))  # later tasks finish first
        return i, threading.get_ident()

    out = list(_kernel.ordered_map(work, range(20), 3))
    assert [i for i, _ in out] == list(range(20))
    assert len({t for _, t in out}) > 1  # it did use several threads
    inline = list(_kernel.ordered_map(work, iter(range(4)), 1))
    assert {t for _, t in inline} == {threading.get_ident()}  # one thread: inline


def test_ordered_map_bounds_the_tasks_in_flight():
    # The tasks are consumed lazily: never more than ahead * n_threads ahead
    # of the results taken.
    drawn = []

    def tasks():
        for i in range(50):
            drawn.append(i)
            yield i

    for i, r in enumerate(_kernel.ordered_map(lambda t: t * 2, tasks(), 2, ahead=2)):
        assert r == 2 * i
        assert len(drawn) - i <= 2 * 2 + 1


def test_ordered_map_runs_blas_on_one_thread_and_restores_it():
    before = _blas_counts()
    seen = list(_kernel.ordered_map(lambda _: blas_thread_limit(), range(6), 2))
    assert set(seen) <= {1, None}
    assert _blas_counts() == before


def test_ordered_map_propagates_errors_and_cleans_up():
    def work(i):
        if i == 3:
            raise ValueError("task 3")
        return i

    before = _blas_counts()
    with pytest.raises(ValueError, match="task 3"):
        list(_kernel.ordered_map(work, range(40), 2))
    gen = _kernel.ordered_map(lambda t: t, range(40), 2)
    assert next(gen) == 0
    gen.close()  # an abandoned generator releases its pool and the BLAS limit
    assert _blas_counts() == before
