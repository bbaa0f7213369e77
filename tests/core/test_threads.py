"""The kernel's own threads follow threadpoolctl's BLAS limit (issue 11)."""

import os

import numpy as np
from joblib import Parallel, delayed
from threadpoolctl import threadpool_limits

from skrbf._core import _kernel
from skrbf._core._kernel import default_n_threads, single_blas_thread, tps_kernel


def test_kernel_threads_never_exceed_the_blas_limit(monkeypatch):
    # Pretend the machine is idle with many cores: the cap is then the limit.
    monkeypatch.setattr(_kernel, "idle_cores", lambda: 64.0)
    with threadpool_limits(limits=1, user_api="blas"):
        assert default_n_threads() == 1
    with single_blas_thread():
        assert default_n_threads() == 1
    with threadpool_limits(limits=2, user_api="blas"):
        assert default_n_threads() <= 2
    assert 1 <= default_n_threads() <= 4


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
