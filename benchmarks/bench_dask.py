"""Overhead of a local Dask cluster for smoothing the bunny.

Smooths a noisy subset of the Stanford bunny with
:class:`skrbf.surface.LocalTPSSmoother` (pooled selection by Eq. 7,
``criterion="bootstrap_loo"``) four
ways, same random_state, and prints the wall times and whether the results
are identical:

- ``n_jobs=None`` (the default): one joblib worker, sequential, as
  ``n_jobs=1``;
- ``n_jobs=-1``: joblib's default backend (loky worker processes) on all
  cores;
- ``n_jobs=-1`` under ``joblib.parallel_config(backend="dask")`` with a
  ``distributed.LocalCluster`` of 2 single-threaded workers, as threads of
  this process (``processes=False``) and as separate processes
  (``processes=True``, every task pickled and sent over TCP).

The numbers are quoted in ``docs/user_guide/scaling.rst``.

Run: ``python benchmarks/bench_dask.py [--n-points 35947] [--repeats 3]``

``--large N [N ...]`` times the rank-reduced fit on dask arrays instead
(issue 9): Franke data as in ``benchmarks/bench_large.py``,
``ThinPlateSplineCV(criterion=c, n_basis=k)`` with the recommended
``k`` for each ``c`` of ``--criteria`` (default ``gcv``; ``loo`` adds the
second pass over the chunks), in memory and on a ``LocalCluster`` of 2
single-threaded worker processes (the data persisted on the workers first,
in ``--chunk-rows`` row chunks; only the k x k factors and per-chunk sums
come back), and the largest relative differences of their predictions on
the 100 x 100 grid and of the criterion column. Numbers quoted in
``docs/user_guide/large_n.rst``.
"""

import argparse
import logging
import statistics
import time
import warnings

import numpy as np


def main(argv=None):
    import joblib
    from distributed import Client, LocalCluster

    from skrbf.datasets import add_noise, load_bunny
    from skrbf.surface import LocalTPSSmoother

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n-points", type=int, default=35947)
    parser.add_argument("--n-neighbors", type=int, default=50)
    parser.add_argument("--n-bootstraps", type=int, default=50)
    parser.add_argument("--n-select", type=int, default=1000)
    parser.add_argument("--n-iter", default="auto")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--large", type=int, nargs="+", metavar="N")
    parser.add_argument("--chunk-rows", type=int, default=100_000)
    parser.add_argument("--criteria", nargs="+", default=["gcv"], help="with --large")
    args = parser.parse_args(argv)
    if args.large:
        return large(args.large, args.chunk_rows, args.repeats, args.criteria)

    vertices = load_bunny().vertices
    rng = np.random.default_rng(0)
    take = rng.choice(vertices.shape[0], min(args.n_points, vertices.shape[0]), replace=False)
    noisy = add_noise(vertices[np.sort(take)], 1.0, random_state=0)
    params = dict(
        n_neighbors=args.n_neighbors,
        criterion="bootstrap_loo",  # Eq. 7: the bootstrap fits are what is distributed
        n_bootstraps=args.n_bootstraps,
        n_select=args.n_select,
        n_passes=args.n_iter if args.n_iter == "auto" else int(args.n_iter),
        random_state=0,
    )
    print(
        f"bunny: {noisy.shape[0]} points, k={args.n_neighbors}, B={args.n_bootstraps}, "
        f"n_select={args.n_select}, n_passes={args.n_iter}; median of {args.repeats} runs"
    )

    def run(n_jobs):
        times, out = [], None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            out = LocalTPSSmoother(**params, n_jobs=n_jobs).fit(noisy).smoothed_points_
            times.append(time.perf_counter() - t0)
        return statistics.median(times), out

    t_seq, ref = run(None)
    t_all, all_cores = run(-1)
    rows = [
        ("sequential (n_jobs=None)", t_seq, ref),
        ("loky, all cores (n_jobs=-1)", t_all, all_cores),
    ]
    for processes in (False, True):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cluster = LocalCluster(
                n_workers=2,
                threads_per_worker=1,
                processes=processes,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
        with cluster, Client(cluster):
            run_on = "processes" if processes else "threads"
            with joblib.parallel_config(backend="dask"):
                t, out = run(-1)
            rows.append((f"Dask, 2 worker {run_on}", t, out))
    for label, t, out in rows:
        same = np.array_equal(out, ref)
        print(f"{label:<40} {t:7.2f} s  {t / t_seq:5.2f}x sequential  identical: {same}")
    shipped(params, noisy)


def large(sizes, chunk_rows, repeats, criteria=("gcv",)):
    """In-memory vs Dask rank-reduced ``ThinPlateSplineCV`` at each N and criterion."""
    import os
    import sys

    import dask.array as da
    from distributed import Client, LocalCluster, wait

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_large import franke_data, grid, recommended_k

    from skrbf import ThinPlateSplineCV

    print(f"# {' '.join([os.path.basename(sys.executable), *sys.argv])}")
    print(f"# load average at start: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    G, _ = grid()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cluster = LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
    print(
        f"{'N':>8} {'k':>4} {'criterion':>9} {'in-memory s':>12} {'dask s':>8} {'ratio':>6} "
        f"{'max rel diff':>13} {'criterion diff':>14}"
    )
    with cluster, Client(cluster) as client:
        for n in sizes:
            X, y = franke_data(n)
            k = recommended_k(n)
            Xd = da.from_array(X, chunks=(chunk_rows, 2))
            yd = da.from_array(y, chunks=chunk_rows)
            with warnings.catch_warnings():
                # the benchmark's data come from this process (a large graph once)
                warnings.filterwarnings("ignore", message="Sending large graph")
                Xd, yd = client.persist([Xd, yd])
                wait([Xd, yd])
            for crit in criteria:
                params = dict(criterion=crit, n_basis=k, random_state=0)
                t_mem, t_dask = [], []
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    ref = ThinPlateSplineCV(**params).fit(X, y)
                    t_mem.append(time.perf_counter() - t0)
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    got = ThinPlateSplineCV(**params).fit(Xd, yd)
                    t_dask.append(time.perf_counter() - t0)
                a, b = got.predict(G), ref.predict(G)
                diff = float(np.abs(a - b).max() / np.abs(b).max())
                col = {"loo": "loo_error"}.get(crit, crit)
                ca, cb = got.cv_results_[col], ref.cv_results_[col]
                ok = np.isfinite(cb)
                cdiff = float(np.abs(ca[ok] - cb[ok]).max() / np.abs(cb[ok]).max())
                tm, td = statistics.median(t_mem), statistics.median(t_dask)
                print(
                    f"{n:>8} {k:>4} {crit:>9} {tm:12.2f} {td:8.2f} {td / tm:6.2f} {diff:13.1e} "
                    f"{cdiff:14.1e}",
                    flush=True,
                )
    print(f"# load average at end: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    print(f"# median of {repeats} runs each; chunks of {chunk_rows} rows; 2 worker processes")


def _nbytes(arrs):
    """Bytes of the arrays of one task's FitArrays."""
    return sum(v.nbytes for v in arrs._asdict().values() if isinstance(v, np.ndarray))


def shipped(params, noisy):
    """The bytes of the arrays that the engine's tasks carry (one fit).

    Wraps the engine's internal gather functions (not public API) to add up
    the arrays that each joblib task receives.
    """
    from skrbf._core import _path
    from skrbf.surface import LocalTPSSmoother

    total = {"bytes": 0, "tasks": 0}
    originals = _path._gather_stacked, _path._gather_single

    def stacked(pack, items):
        arrs = originals[0](pack, items)
        total["bytes"] += _nbytes(arrs)
        total["tasks"] += 1
        return arrs

    def single(data, item):
        arrs = originals[1](data, item)
        total["bytes"] += _nbytes(arrs)
        total["tasks"] += 1
        return arrs

    _path._gather_stacked, _path._gather_single = stacked, single
    try:
        est = LocalTPSSmoother(**params, n_jobs=1).fit(noisy)
    finally:
        _path._gather_stacked, _path._gather_single = originals
    raw = est.n_passes_ * len(est._degrees()) * min(est.n_select or noisy.shape[0], noisy.shape[0])
    raw *= est.n_neighbors * 3 * 8
    print(
        f"tasks carry {total['bytes'] / 2**20:.0f} MB in {total['tasks']} batches "
        f"({est.n_passes_} passes); the neighborhoods they come from hold "
        f"{raw / 2**20:.1f} MB of coordinates"
    )


if __name__ == "__main__":
    main()
