"""ThinPlateSplineRegressor.fit vs scipy's RBFInterpolator and vs the floor.

Same data, same rho, medians of ``--repeats`` runs in one process; the three
timings of one repeat run back to back in rotating order, so that a shared
machine's load affects them alike. The floor is what no exact fit can beat
with this method: one evaluation of the N x N kernel matrix (skrbf's own
threaded ``tps_kernel``) plus one Cholesky factorisation (LAPACK ``potrf``) of
the projected ``(N - m) x (N - m)`` system, with the same BLAS threading as
the fit (the fit itself evaluates only the upper triangle of the kernel). Prints
the ratios skrbf / scipy (below 1: skrbf faster) and skrbf / floor. Also the
prediction time and the peak memory numpy allocates during ``predict``
(tracemalloc).

``--blas-threads k`` runs everything under ``threadpoolctl.threadpool_limits(k)``
(the user's knob for skrbf's and SciPy's BLAS threads); without it the
library default is in force (one thread per core for OpenBLAS).

Run: ``python benchmarks/bench_regressor.py [--repeats 9] [--sizes 100 500 ...]
[--clock cpu] [--blas-threads 1]``
"""

import argparse
import contextlib
import os
import statistics
import time
import tracemalloc

import numpy as np
from scipy.interpolate import RBFInterpolator
from scipy.linalg import lapack
from threadpoolctl import threadpool_info, threadpool_limits

from skrbf import ThinPlateSplineRegressor
from skrbf._core._fit import _projected_blocks, normalize
from skrbf._core._kernel import blas_context, polynomial_matrix, polynomial_powers, tps_kernel
from skrbf._core._linalg import nullspace


def peak_memory(fn):
    tracemalloc.start()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak


def projected_system(Xn, rho_n, degree=1):
    """``Q2^T K Q2 + rho I`` (Fortran order, upper triangle), built once."""
    powers = polynomial_powers(Xn.shape[1], degree)
    ns = nullspace(polynomial_matrix(Xn, powers))
    m = powers.shape[0]
    G, _ = _projected_blocks(ns, tps_kernel(Xn[:m], Xn), np.asfortranarray(tps_kernel(Xn[m:])))
    G.flat[:: G.shape[0] + 1] += rho_n
    return G


def floor_fit(Xn, G, clock):
    """The floor: one kernel evaluation (all N x N entries) plus one Cholesky
    factorisation of the projected system; the copy of ``G`` is not timed."""
    A = G.copy(order="F")
    with blas_context(Xn.shape[0]):
        t0 = clock()
        tps_kernel(Xn)
        _, info = lapack.dpotrf(A, lower=0, overwrite_a=1, clean=0)
        elapsed = clock() - t0
    assert info == 0, "the projected system must be positive definite"
    return elapsed


def time_interleaved(tasks, repeats, clock=time.perf_counter):
    """Median time of each task; the order rotates between repeats.

    ``clock`` is ``time.perf_counter`` (wall time) or ``time.process_time``
    (CPU time of all threads of the process: on a loaded shared machine, the
    scheduler's time slices dominate the wall time of short runs, the CPU
    time does not). A task that returns a float reports its own timed part
    (measured with ``clock``).
    """
    names = list(tasks)
    times = {k: [] for k in names}
    for r in range(repeats):
        for k in names[r % len(names) :] + names[: r % len(names)]:
            t0 = clock()
            own = tasks[k](clock)
            elapsed = clock() - t0
            times[k].append(own if isinstance(own, float) else elapsed)
    return {k: statistics.median(v) for k, v in times.items()}


def fixed_cost(rng, n, runs, clock=time.perf_counter):
    """Minimum times at small N: the fit, SciPy's fit and the parts of the fit
    that scikit-learn's conventions require (parameter and input validation),
    all in this process, interleaved; the minimum is the least disturbed by a
    shared machine's load."""
    from sklearn.utils.validation import validate_data

    X = rng.uniform(size=(n, 2))
    y = np.sin(6 * X[:, 0]) * np.cos(4 * X[:, 1])
    reg = ThinPlateSplineRegressor(rho=1e-3)
    tasks = {
        "skrbf fit": lambda: ThinPlateSplineRegressor(rho=1e-3).fit(X, y),
        "scipy fit": lambda: RBFInterpolator(X, y, kernel="thin_plate_spline", smoothing=1e-3),
        "validate_data": lambda: validate_data(
            reg, X, y, multi_output=True, y_numeric=True, dtype=np.float64
        ),
        "_validate_params": reg._validate_params,
    }
    best = {k: float("inf") for k in tasks}
    for _ in range(runs):
        for k, f in tasks.items():
            t0 = clock()
            f()
            best[k] = min(best[k], clock() - t0)
    print(
        f"fixed cost at N={n} (min of {runs} runs): "
        + ", ".join(f"{k} {v * 1e6:.0f} us" for k, v in best.items())
        + f"; skrbf/scipy {best['skrbf fit'] / best['scipy fit']:.2f}"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--rho", type=float, default=1e-3)
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 500, 1000, 2000, 4000])
    parser.add_argument("--no-predict", action="store_true")
    parser.add_argument(
        "--clock", choices=["wall", "cpu"], default="wall",
        help="wall time (perf_counter) or CPU time of the process (process_time)",
    )  # fmt: skip
    parser.add_argument(
        "--blas-threads", type=int, default=None,
        help="run under threadpoolctl.threadpool_limits(k) (default: the library default)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    limit = (
        contextlib.nullcontext()
        if args.blas_threads is None
        else threadpool_limits(limits=args.blas_threads, user_api="blas")
    )
    with limit:
        run(args)


def run(args):
    rng = np.random.default_rng(0)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    clock = time.perf_counter if args.clock == "wall" else time.process_time
    blas = sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
    print(
        f"# {os.cpu_count()} CPUs, 1-minute load {load:.1f}; BLAS threads {blas}; "
        f"{args.clock} time, medians of {args.repeats} runs"
    )
    print(
        f"{'N':>6} {'skrbf s':>9} {'scipy s':>9} {'floor s':>9} "
        f"{'skrbf/scipy':>12} {'skrbf/floor':>12}"
    )
    for n in args.sizes:
        X = rng.uniform(size=(n, 2))
        y = np.sin(6 * X[:, 0]) * np.cos(4 * X[:, 1]) + 0.05 * rng.normal(size=n)
        norm = normalize(X)
        Xn = norm.apply(X)
        rho_n = args.rho / norm.scale**2
        G = projected_system(Xn, rho_n)
        tasks = {
            "skrbf": lambda c, X=X, y=y: ThinPlateSplineRegressor(rho=args.rho).fit(X, y),
            "scipy": lambda c, X=X, y=y: RBFInterpolator(
                X, y, kernel="thin_plate_spline", smoothing=args.rho
            ),
            "floor": lambda c, Xn=Xn, G=G: floor_fit(Xn, G, c),
        }
        t = time_interleaved(tasks, args.repeats, clock)
        print(
            f"{n:>6} {t['skrbf']:>9.4f} {t['scipy']:>9.4f} {t['floor']:>9.4f} "
            f"{t['skrbf'] / t['scipy']:>12.2f} {t['skrbf'] / t['floor']:>12.2f}",
            flush=True,
        )
    fixed_cost(rng, 100, 300, clock)
    fixed_cost(rng, 500, 60, clock)
    if args.no_predict:
        return

    n = 2000
    X = rng.uniform(size=(n, 2))
    y = np.sin(6 * X[:, 0]) * np.cos(4 * X[:, 1])
    Xq = rng.uniform(size=(100_000, 2))
    ours = ThinPlateSplineRegressor(rho=args.rho).fit(X, y)
    theirs = RBFInterpolator(X, y, kernel="thin_plate_spline", smoothing=args.rho)
    err = np.abs(ours.predict(Xq) - theirs(Xq)).max() / np.abs(theirs(Xq)).max()
    reps = max(3, args.repeats // 2)
    t = time_interleaved(
        {"skrbf": lambda c: ours.predict(Xq), "scipy": lambda c: theirs(Xq)}, reps, clock
    )
    print(
        f"predict 100k from N=2000: skrbf {t['skrbf']:.4f} s, scipy {t['scipy']:.4f} s, "
        f"ratio {t['skrbf'] / t['scipy']:.2f}"
    )
    peak = peak_memory(lambda: ours.predict(Xq))
    out_mb = Xq.shape[0] * 8 / 2**20
    print(
        f"predict peak numpy memory: {peak / 2**20:.0f} MB "
        f"(output {out_mb:.1f} MB; a dense 100k x 2000 kernel would be "
        f"{Xq.shape[0] * n * 8 / 2**20:.0f} MB); max relative difference to scipy {err:.1e}"
    )


if __name__ == "__main__":
    main()
