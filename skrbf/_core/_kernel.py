"""Thin plate spline kernel, polynomial basis and chunked evaluation.

Plain numpy in, numpy out. Nothing here knows about estimators.
"""

import contextlib
import math
import os
import threading
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from itertools import combinations_with_replacement
from math import comb

import numpy as np
from scipy.spatial.distance import cdist
from threadpoolctl import ThreadpoolController

from ._tolerances import TINY_SQDIST

__all__ = [
    "blas_context",
    "evaluate_tps",
    "n_polynomial_terms",
    "ordered_map",
    "polynomial_matrix",
    "polynomial_powers",
    "single_blas_thread",
    "tps_from_sqdist",
    "tps_kernel",
    "tps_kernel_upper",
]

#: Default scratch memory for one evaluation chunk, in bytes.
DEFAULT_CHUNK_BYTES = 32 * 2**20
#: Below this many kernel entries, threads cost more than they save.
_PARALLEL_MIN_ENTRIES = 1_000_000


def n_polynomial_terms(n_features, degree):
    """Number of monomials of total degree <= ``degree`` in ``n_features``."""
    return comb(n_features + degree, degree)


def polynomial_powers(n_features, degree):
    """Exponents of the monomials of total degree <= ``degree``.

    Returns an int array of shape ``(n_terms, n_features)``, ordered by total
    degree: the constant first, then the linear terms ``x_0, ..., x_{d-1}``,
    then the quadratic terms.
    """
    rows = []
    for k in range(degree + 1):
        for combo in combinations_with_replacement(range(n_features), k):
            row = np.zeros(n_features, dtype=np.int64)
            for j in combo:
                row[j] += 1
            rows.append(row)
    return np.array(rows, dtype=np.int64).reshape(-1, n_features)


def polynomial_matrix(X, powers):
    """Monomials evaluated at the rows of ``X``: shape ``(..., n, n_terms)``."""
    X = np.asarray(X, dtype=float)
    out = np.ones(X.shape[:-1] + (powers.shape[0],))
    for t, p in enumerate(powers.tolist()):  # Python ints: no numpy scalar overhead
        for j, pj in enumerate(p):
            if pj == 1:
                out[..., t] *= X[..., j]
            elif pj:
                out[..., t] *= X[..., j] ** pj
    return out


def tps_from_sqdist(d2, out=None, *, overwrite_d2=False, half=True):
    """``phi(r) = r^2 log r`` from squared distances, ``phi(0) = 0``.

    Computed as ``0.5 * t * log(t)`` with ``t = max(d2, 1e-300)``, so zero
    and slightly negative (rounded) squared distances give 0 to within
    1e-297. ``out`` may be ``d2`` itself (one temporary of the same size is
    used); with ``overwrite_d2`` the clipped ``t`` is written into ``d2``
    instead of a temporary (then ``out`` must be another array). With
    ``half=False`` the factor 0.5 is left out: the result is
    ``t log t = 2 phi`` (exactly, 0.5 being a power of two), for callers that
    fold the 0.5 into coefficients applied afterwards (one pass fewer).
    """
    t = np.maximum(d2, TINY_SQDIST, out=d2 if overwrite_d2 else None)
    out = np.log(t, out=out)
    out *= t
    if half:
        out *= 0.5
    return out


_CONTROLLER = []


def _blas_libraries():
    """threadpoolctl's controllers of the loaded BLAS libraries (found once).

    Finding the libraries costs ~0.2 ms, so it is done on first use and
    cached; numpy's and scipy's OpenBLAS are both loaded by then (skrbf's
    core imports ``scipy.linalg``).
    """
    if not _CONTROLLER:
        _CONTROLLER.append(ThreadpoolController().select(user_api="blas").lib_controllers)
    return _CONTROLLER[0]


_LIMIT_LOCK = threading.Lock()
_LIMIT_STATE = {"depth": 0, "saved": None}


@contextlib.contextmanager
def single_blas_thread():
    """Context manager: BLAS/LAPACK on one thread (process-wide).

    Sets every loaded BLAS library to one thread through threadpoolctl's
    cached library controllers (a few microseconds; a fresh
    ``threadpool_limits`` costs ~40 us, which matters for small fits) and
    restores the previous counts on exit. Small LAPACK problems are much
    faster single-threaded, and rounding does not then depend on the number
    of workers. Thread-safe: the limit is a process-wide setting, so nested
    and concurrent uses (tasks running as threads of one process) share it,
    the first one in applies it and the last one out restores the original
    thread counts.
    """
    with _LIMIT_LOCK:
        if _LIMIT_STATE["depth"] == 0:
            saved = []
            for lib in _blas_libraries():
                n = lib.get_num_threads()
                if n != 1:
                    _set_threads(lib, 1)
                    saved.append((lib, n))
            _LIMIT_STATE["saved"] = saved
        _LIMIT_STATE["depth"] += 1
    try:
        yield
    finally:
        with _LIMIT_LOCK:
            _LIMIT_STATE["depth"] -= 1
            if _LIMIT_STATE["depth"] == 0:
                for lib, n in _LIMIT_STATE["saved"]:
                    _set_threads(lib, n)
                _LIMIT_STATE["saved"] = None


def _set_threads(lib, n):
    """Set a library's (process-wide) thread count from whichever thread calls.

    threadpoolctl lets only one Python thread (the first that set a limit)
    change OpenBLAS's process-wide count and silently ignores the others, so
    a limit taken in a worker thread (joblib's threading backend) would do
    nothing. skrbf serializes its own changes under ``_LIMIT_LOCK``: it takes
    control for the change and gives it up afterwards.
    """
    clear = getattr(lib, "clear_controlling_thread", None)
    if clear is not None:
        clear(force=True)
    lib.set_num_threads(n)
    if clear is not None:
        clear(force=True)


#: Systems of at most this many rows are factorized with BLAS on one thread:
#: below it LAPACK runs faster on one thread than on several.
SMALL_SYSTEM = 600


def available_cores():
    """CPUs this process may run on: its affinity mask, else ``os.cpu_count()``.

    A fixed property of the process (``taskset``, cgroup cpusets), never of
    how busy the machine is.
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def blas_context(n):
    """BLAS threads for a factorization of ``n`` rows: one when small, else the limit.

    :func:`single_blas_thread` when ``n <= SMALL_SYSTEM`` (threads cost more
    than they save); otherwise the BLAS thread count in force is left alone:
    the library default, ``OPENBLAS_NUM_THREADS``, a
    ``threadpoolctl.threadpool_limits`` context, or the per-worker limit
    joblib sets in its workers. The choice depends only on ``n`` and those
    settings, never on the machine's load, so the rounding of a fit is the
    same however busy the machine is.
    """
    if n <= SMALL_SYSTEM:
        return single_blas_thread()
    return contextlib.nullcontext()


def blas_thread_limit():
    """The BLAS thread count in force now (threadpoolctl), or ``None``.

    Inside a joblib worker this is the limit joblib set for it (loky gives
    each worker ``cpu_count // n_jobs`` threads), and inside
    :func:`single_blas_thread` it is 1: the kernel's own threads follow it,
    so they never oversubscribe the machine when joblib workers run.
    """
    counts = [lib.get_num_threads() for lib in _blas_libraries()]
    counts = [c for c in counts if c is not None]
    return min(counts) if counts else None


#: At most this many threads for chunked kernel work.
MAX_KERNEL_THREADS = 4


def default_n_threads():
    """Threads for chunked kernel work.

    ``min(MAX_KERNEL_THREADS, available_cores(), blas_thread_limit())``:
    fixed by the process's CPUs and the BLAS limit in force, so that
    threadpoolctl (and joblib's per-worker limits) govern the kernel's
    threads as they govern BLAS. Never depends on the machine's load.
    """
    n = min(MAX_KERNEL_THREADS, available_cores())
    limit = blas_thread_limit()
    return n if limit is None else max(1, min(n, int(limit)))


def ordered_map(work, tasks, n_threads=None, *, ahead=2):
    """Yield ``work(task)`` for every task, in task order, on a bounded thread pool.

    The one thread mechanism of skrbf's own work (kernel chunks, batched
    local fits, partition-of-unity blocks). numpy's ufuncs, scipy's
    distance functions and LAPACK release the GIL, so threads use the cores.

    Parameters
    ----------
    work : callable
        Called with one task; what it returns is yielded.
    tasks : iterable
        Consumed lazily: at most ``ahead * n_threads`` tasks are submitted
        before their results are taken, so memory stays bounded by a few
        tasks' results however many tasks there are.
    n_threads : int or None
        ``None``: :func:`default_n_threads`. With one thread (or one task)
        the tasks run inline, in this thread.
    ahead : int
        Tasks in flight per thread.

    Yields
    ------
    result
        ``work(task)``, in the order of ``tasks`` whatever thread ran it, so
        what the caller accumulates does not depend on the threads.

    Notes
    -----
    While the pool runs, BLAS is limited to one thread
    (:func:`single_blas_thread`) to avoid oversubscription.
    """
    if n_threads is None:
        n_threads = default_n_threads()
    n_threads = max(1, int(n_threads))
    if hasattr(tasks, "__len__"):
        n_threads = max(1, min(n_threads, len(tasks)))
    if n_threads == 1:
        for task in tasks:
            yield work(task)
        return
    limit = max(1, int(ahead)) * n_threads
    with single_blas_thread(), ThreadPoolExecutor(max_workers=n_threads) as pool:
        pending = deque()
        try:
            for task in tasks:
                pending.append(pool.submit(work, task))
                if len(pending) >= limit:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for future in pending:  # an error or an abandoned generator
                future.cancel()


def run_chunks(work, starts, n_threads=None):
    """Call ``work(start)`` for every start (:func:`ordered_map`, results dropped)."""
    for _ in ordered_map(work, starts, n_threads):
        pass


def tps_kernel(X, Y=None, *, n_threads=None):
    """Kernel matrix ``phi(|x_i - y_j|)`` with exact coordinate differences.

    ``X`` and ``Y`` may carry leading batch dimensions (then they are
    broadcast against each other); 2-D input uses scipy's ``cdist`` in row
    blocks, threaded when the matrix is large.
    """
    X = np.asarray(X, dtype=float)
    Y = X if Y is None else np.asarray(Y, dtype=float)
    if X.ndim != 2 or Y.ndim != 2:
        diff = X[..., :, None, :] - Y[..., None, :, :]
        d2 = np.einsum("...k,...k->...", diff, diff)
        return tps_from_sqdist(d2, out=d2)
    n, p = X.shape[0], Y.shape[0]
    K = np.empty((n, p))
    if n * p < _PARALLEL_MIN_ENTRIES:
        n_threads = 1
    elif n_threads is None:
        n_threads = default_n_threads()
    rows = max(1, -(-n // (4 * n_threads)))

    def work(start):
        block = K[start : start + rows]
        block[...] = cdist(X[start : start + rows], Y, "sqeuclidean")
        tps_from_sqdist(block, out=block)

    run_chunks(work, list(range(0, n, rows)), n_threads)
    return K


#: Kernel entries per chunk of :func:`tps_kernel_upper` (512 KiB of float64
#: per scratch buffer, reused chunk after chunk: no allocation per chunk).
_UPPER_CHUNK = 65_536


def _upper_chunks(n, chunk=_UPPER_CHUNK):
    """Row ranges ``[s, e)`` whose lower-triangle blocks ``(e - s) x e`` hold
    about ``chunk`` entries each."""
    out, s = [], 0
    while s < n:
        r = max(1, int((-s + math.sqrt(s * s + 4.0 * chunk)) / 2.0))
        e = min(n, s + r)
        out.append((s, e))
        s = e
    return out


def tps_kernel_upper(X, *, weights=None, n_threads=None):
    """Upper triangle of the symmetric kernel matrix of ``X``, Fortran-ordered.

    Returns an ``(n, n)`` Fortran-ordered array whose upper triangle (diagonal
    included) holds ``phi(|x_i - x_j|)``; the strictly lower triangle is
    uninitialized. That is what LAPACK/BLAS routines reading ``uplo="U"``
    (``potrf``, ``syr2k``, ``symm``, ``syevd``) need, at half the kernel
    evaluations of :func:`tps_kernel` and without a copy: it is the lower
    triangle of a C-ordered array, computed in row chunks of bounded size
    (squared distances by ``cdist``, exact differences) with reused scratch
    buffers, threaded like :func:`tps_kernel` when large. The kernel is
    :func:`tps_from_sqdist` (the one definition of ``phi``). With
    ``weights`` ``d`` the entries are ``d_i phi_ij d_j``.
    """
    X = np.asarray(X, dtype=float)
    n = X.shape[0]
    K = np.empty((n, n))  # C order; its transpose is the F-ordered result
    if n == 0:
        return K.T
    if n * n < 2 * _PARALLEL_MIN_ENTRIES:
        n_threads = 1
    elif n_threads is None:
        n_threads = default_n_threads()
    chunks = _upper_chunks(n)
    size = max((e - s) * e for s, e in chunks)
    scratch = threading.local()

    def work(i):
        s, e = chunks[i]
        if not hasattr(scratch, "d2"):
            scratch.d2, scratch.phi = np.empty(size), np.empty(size)
        d2 = scratch.d2[: (e - s) * e].reshape(e - s, e)
        cdist(X[s:e], X[:e], "sqeuclidean", out=d2)
        if weights is None:
            tps_from_sqdist(d2, out=K[s:e, :e], overwrite_d2=True)
            return
        phi = tps_from_sqdist(
            d2, out=scratch.phi[: (e - s) * e].reshape(e - s, e), overwrite_d2=True
        )
        phi *= weights[s:e, None]
        np.multiply(phi, weights[None, :e], out=K[s:e, :e])

    run_chunks(work, list(range(len(chunks))), n_threads)
    return K.T


#: Scratch bytes of one block of :func:`_evaluate_chunk` (two such arrays:
#: they stay in cache, where the whole chunk's kernel would not).
_EVAL_BLOCK_BYTES = 2**19
#: :func:`evaluate_tps` splits the queries into at least this many chunks
#: (fixed by the number of queries, never by the threads) so that the
#: threads share even a small evaluation ...
_EVAL_MIN_CHUNKS = 4
#: ... but no chunk has fewer rows than this (below it a thread costs more
#: than it saves).
_EVAL_MIN_ROWS = 1024


def _evaluate_chunk(Xq, centers, coef_half, poly_coef, powers):
    # Cache-blocked: each block of rows is taken from the squared distances
    # (scipy's cdist, exact coordinate differences) to the kernel and its
    # weighted sum while its two scratch arrays are in cache, instead of
    # several passes over a chunk-sized array in memory. ``coef_half`` is
    # ``0.5 * coef``: phi = 0.5 t log t, and the factor 0.5 (a power of two,
    # exact) is applied to the coefficients once instead of to every entry.
    rows, n_c = Xq.shape[0], centers.shape[0]
    out = polynomial_matrix(Xq, powers) @ poly_coef
    b = max(16, min(rows, _EVAL_BLOCK_BYTES // (8 * max(n_c, 1))))
    d2 = np.empty((b, n_c))
    lg = np.empty((b, n_c))
    for s in range(0, rows, b):
        e = min(s + b, rows)
        dd, ll = d2[: e - s], lg[: e - s]
        cdist(Xq[s:e], centers, "sqeuclidean", out=dd)
        out[s:e] += tps_from_sqdist(dd, out=ll, overwrite_d2=True, half=False) @ coef_half
    return out


def evaluate_tps(
    Xq,
    centers,
    coef,
    poly_coef,
    powers,
    *,
    chunk_bytes=DEFAULT_CHUNK_BYTES,
    n_threads=None,
):
    """Evaluate ``s(x) = p(x) + sum_j coef_j phi(|x - c_j|)`` in chunks.

    Parameters
    ----------
    Xq : ndarray of shape (n_queries, n_features)
        Query points (in the same coordinates as ``centers``).
    centers : ndarray of shape (n_centers, n_features)
    coef : ndarray of shape (n_centers, n_targets)
    poly_coef : ndarray of shape (n_terms, n_targets)
    powers : ndarray of shape (n_terms, n_features)
    chunk_bytes : int
        Scratch memory per chunk (one ``n_chunk x n_centers`` float array);
        the peak is about ``n_threads`` times this.
    n_threads : int or None
        Threads over chunks (numpy and BLAS release the GIL); ``None`` means
        one per CPU, at most 4.

    Returns
    -------
    ndarray of shape (n_queries, n_targets)
    """
    n_q = Xq.shape[0]
    n_c = centers.shape[0]
    out = np.empty((n_q, coef.shape[1]))
    if n_q == 0:
        return out
    Xq = np.ascontiguousarray(Xq, dtype=float)
    centers = np.ascontiguousarray(centers, dtype=float)
    rows = max(1, int(chunk_bytes // (8 * max(n_c, 1))))
    # at least _EVAL_MIN_CHUNKS chunks of at least _EVAL_MIN_ROWS rows: the
    # layout depends on the queries only, so the result does not depend on
    # the number of threads
    rows = min(rows, max(_EVAL_MIN_ROWS, -(-n_q // _EVAL_MIN_CHUNKS)))
    starts = list(range(0, n_q, rows))
    coef_half = 0.5 * np.asarray(coef, dtype=float)

    def work(start):
        stop = min(start + rows, n_q)
        out[start:stop] = _evaluate_chunk(Xq[start:stop], centers, coef_half, poly_coef, powers)

    run_chunks(work, starts, n_threads)
    return out
