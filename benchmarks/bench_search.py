"""Rho search: ThinPlateSplineCV vs GridSearchCV and a loop over scipy.

Side by side in one process, on the same splits, printing time ratios
(peer time / skrbf time: above 1 means skrbf is faster). Absolute times
drift on shared machines; the ratios are the result. skrbf runs with its
defaults (``n_jobs=None``: one joblib worker, as the peers), and once more
with ``n_jobs=-1``.

1. N = 500 Franke points with noise, B = 50 bootstrap sets, 20 and 100 rhos:
   ThinPlateSplineCV vs ``GridSearchCV(ThinPlateSplineRegressor(), ...,
   cv=BootstrapLOOSplitter(50))`` vs a plain loop over scipy's
   RBFInterpolator.
2. The paper's configuration: 200 neighborhoods of N = 50 bunny points
   (local height fields z = f(x, y)), B = 50, 14 rhos: the batched engine
   vs the scipy loop (one noise level; the paper's study has four).
3. N = 2000, exact LOO and GCV for 100 rhos vs one dense symmetric
   eigendecomposition (scipy.linalg.eigh) and vs one solve per rho.

Run: ``python benchmarks/bench_search.py [--quick]``
"""

import argparse
import time
import warnings

import numpy as np
from scipy import linalg
from scipy.interpolate import RBFInterpolator
from scipy.spatial import cKDTree
from sklearn.model_selection import GridSearchCV

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf._core._bootstrap import draw_bootstrap
from skrbf._core._fit import normalize
from skrbf._core._kernel import polynomial_matrix, polynomial_powers, tps_kernel
from skrbf._core._path import Grouped, bootstrap_paths, decompose, path_coefficients
from skrbf.datasets import load_bunny, make_franke
from skrbf.model_selection import BootstrapLOOSplitter

PAPER_RHOS = [0, 3e-6, 5e-6, 7e-6, 1e-5, 5e-5, 7e-5, 1e-4, 5e-4, 7e-4, 1e-3, 2.5e-3, 3e-3, 5e-3]


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def scipy_loop(X, y, splits, rhos):
    """Eq. 7 by brute force with scipy: one RBFInterpolator per split and rho."""
    sums = np.zeros((len(y), len(rhos)))
    counts = np.zeros(len(y))
    for train, test in splits:
        for r, rho in enumerate(rhos):
            f = RBFInterpolator(X[train], y[train], kernel="thin_plate_spline", smoothing=rho)
            sums[test, r] += np.abs(f(X[test]) - y[test])
        counts[test] += 1
    ok = counts > 0
    return (sums[ok] / counts[ok, None]).mean(axis=0)


def row(label, ours, peers):
    text = f"{label:<44} skrbf {ours:8.3f} s"
    for name, t in peers:
        text += f" | {name} {t:8.3f} s = {t / ours:6.1f}x"
    print(text)


def franke_search(n_rhos_list, B, quick):
    X, y = make_franke(500, noise=0.1, random_state=0)
    splits = list(BootstrapLOOSplitter(B, random_state=0).split(X))
    for n_rhos in n_rhos_list:
        rhos = np.concatenate([[0.0], np.geomspace(1e-7, 1e-1, n_rhos - 1)])
        t_ours, cv = timed(
            lambda rhos=rhos: ThinPlateSplineCV(
                rhos, cv=splits, loss="absolute", scale_rho_by_size=False
            ).fit(X, y)
        )
        t_all, _ = timed(
            lambda rhos=rhos: ThinPlateSplineCV(
                rhos, cv=splits, n_jobs=-1, loss="absolute", scale_rho_by_size=False
            ).fit(X, y)
        )
        peers = []
        if not (quick and n_rhos > 20):
            t_grid, grid = timed(
                lambda rhos=rhos: GridSearchCV(
                    ThinPlateSplineRegressor(),
                    {"rho": list(rhos)},
                    cv=splits,
                    scoring="neg_mean_absolute_error",
                    refit=False,
                ).fit(X, y)
            )
            t_loop, ref = timed(lambda rhos=rhos: scipy_loop(X, y, splits, rhos))
            err = np.abs(cv.cv_results_["bootstrap_loo_error"] - ref).max() / ref.max()
            peers = [("GridSearchCV", t_grid), ("scipy loop", t_loop)]
            same = np.allclose(
                -grid.cv_results_["mean_test_score"], cv.cv_results_["split_mean_error"]
            )
            note = f"(Eq. 7 vs scipy loop: {err:.1e} relative; split mean = GridSearchCV: {same})"
        else:
            note = "(--quick: peers skipped)"
        row(f"Franke N=500, B={B}, {n_rhos} rhos", t_ours, peers)
        print(f"{'':<44} all cores (n_jobs=-1): {t_all:.3f} s {note}")


def bunny_neighborhoods(n_points=200, k=50, seed=0):
    V = load_bunny().vertices
    rng = np.random.RandomState(seed)
    sample = V[rng.choice(V.shape[0], n_points, replace=False)]
    _, nn = cKDTree(sample).query(sample, k=k)
    return [(sample[idx, :2], sample[idx, 2]) for idx in nn]


def paper_configuration(B, quick):
    hoods = bunny_neighborhoods()
    if quick:
        hoods = hoods[:50]
    rhos = np.asarray(PAPER_RHOS)
    rng = np.random.RandomState(0)
    all_splits = [draw_bootstrap(len(y), B, rng) for _, y in hoods]

    def ours():
        problems, rho_n, fulls = [], [], []
        powers = polynomial_powers(2, 1)
        for X, y in hoods:
            Xu, inv = np.unique(X, axis=0, return_inverse=True)
            norm = normalize(Xu)
            Xn = norm.apply(Xu)
            K, P = tps_kernel(Xn), polynomial_matrix(Xn, powers)
            w = np.ones(len(y))
            problems.append(Grouped(K, P, inv.reshape(-1), y[:, None], w, Xu.shape[0] == len(y)))
            rho_n.append(rhos / norm.scale**2)
            fulls.append((K, P, y))
        losses = bootstrap_paths(problems, all_splits, np.stack(rho_n), "absolute")
        # The full fits (training error), stacked where sizes agree.
        same = [f for f in fulls if f[0].shape[0] == len(hoods[0][1])]
        if same:
            sp = decompose(
                np.stack([f[0] for f in same]),
                np.stack([f[1] for f in same]),
                np.stack([f[2][:, None] for f in same]),
            )
            path_coefficients(sp, np.stack(rho_n[: len(same)]))
        return losses

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t_ours, _ = timed(ours)
        t_cvloop, _ = timed(
            lambda: [
                ThinPlateSplineCV(rhos, cv=s, loss="absolute", scale_rho_by_size=False).fit(X, y)
                for (X, y), s in zip(hoods, all_splits, strict=True)
            ]
        )

        def loop():
            for (X, y), s in zip(hoods, all_splits, strict=True):
                scipy_loop(X, y, s, rhos)
                for rho in rhos:
                    RBFInterpolator(X, y, kernel="thin_plate_spline", smoothing=rho)(X)

        t_loop, _ = timed(loop)
    n = len(hoods)
    row(f"paper: {n} hoods x N=50, B={B}, 14 rhos", t_ours, [("scipy loop", t_loop)])
    print(f"{'':<44} ThinPlateSplineCV per neighborhood: {t_cvloop:.3f} s")


def loo_gcv(n, n_rhos):
    X, y = make_franke(n, noise=0.1, random_state=1)
    M = tps_kernel(normalize(X).apply(X))
    t_eigh, _ = timed(lambda: linalg.eigh(M))
    t_ours, cv = timed(lambda: ThinPlateSplineCV(n_rhos, criterion="gcv").fit(X, y))
    rhos = cv.rhos_
    sub = rhos[:: max(1, n_rhos // 10)]
    t_solve, _ = timed(lambda: [ThinPlateSplineRegressor(rho=r).fit(X, y) for r in sub])
    t_solve *= len(rhos) / len(sub)
    print(
        f"{'N=' + str(n) + ' LOO + GCV, ' + str(n_rhos) + ' rhos':<44} skrbf {t_ours:8.3f} s"
        f" | one eigh {t_eigh:.3f} s: skrbf / eigh = {t_ours / t_eigh:.2f}"
        f" | one solve per rho {t_solve:.3f} s (extrapolated from {len(sub)}) "
        f"= {t_solve / t_ours:.1f}x"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="smaller peers, for a smoke run")
    args = parser.parse_args(argv)
    B = 50
    franke_search([20, 100], B, args.quick)
    paper_configuration(B, args.quick)
    loo_gcv(1000 if args.quick else 2000, 100)


if __name__ == "__main__":
    main()
