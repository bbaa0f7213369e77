"""Does scaling rho by the bootstrap set's size improve the Eq. 7 choice?

Eq. 5's data term is a sum over points, so a bootstrap fit on ~63% of the
points is smoothed more by the same rho than the fit to all N points.
``ThinPlateSplineCV(scale_rho_by_size=True)`` fits bootstrap set b with
``rho * n_b / N``. On Franke data with known truth this script compares, for
both settings, the chosen rho with the rho that minimises the true error of
the full fit (mean absolute error against the noise-free function on a
dense grid), over many seeds.

Run: ``python benchmarks/measure_rho_scaling.py [--seeds 20]``
"""

import argparse
import warnings

import numpy as np

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf.datasets import franke, make_franke


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--n", type=int, default=200)
    args = parser.parse_args(argv)
    g = np.linspace(0, 1, 60)
    grid = np.column_stack([a.ravel() for a in np.meshgrid(g, g)])
    truth = franke(grid)
    rhos = np.concatenate([[0.0], np.geomspace(1e-7, 1e-1, 31)])
    print(f"{'noise':>6} {'scaling':>8} {'|log10 ratio|':>14} {'excess true error':>18}")
    for noise in (0.02, 0.05, 0.1, 0.2):
        rows = {False: [], True: []}
        for seed in range(args.seeds):
            X, y = make_franke(args.n, noise=noise, random_state=seed)
            true_err = np.array(
                [
                    np.abs(ThinPlateSplineRegressor(rho=r).fit(X, y).predict(grid) - truth).mean()
                    for r in rhos
                ]
            )
            best = int(np.argmin(true_err))
            for scaling in (False, True):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    cv = ThinPlateSplineCV(
                        rhos,
                        n_bootstraps=50,
                        random_state=seed,
                        loss="absolute",  # the loss of the user guide's table
                        scale_rho_by_size=scaling,
                        refit=False,
                    ).fit(X, y)
                j = cv.best_index_
                gap = abs(np.log10(max(rhos[j], 1e-9)) - np.log10(max(rhos[best], 1e-9)))
                rows[scaling].append((gap, true_err[j] / true_err[best] - 1.0))
        for scaling in (False, True):
            r = np.array(rows[scaling])
            print(
                f"{noise:>6} {scaling!s:>8} {np.median(r[:, 0]):>14.2f} "
                f"{100 * np.mean(r[:, 1]):>17.1f}%"
            )


if __name__ == "__main__":
    main()
