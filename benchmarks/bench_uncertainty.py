"""Coverage of the Bayesian and bootstrap bands of the thin plate smoothing spline.

For truth-known surfaces on [0, 1]^2 (Franke's function and two more of the
classic test functions of Franke (1979)), noise levels given as fractions of
the function's range, rho chosen by ``ThinPlateSplineCV()`` with its default
criterion, and many seeds, this measures

* the across-the-function coverage (Nychka 1988) of the pointwise 95% bands
  ``fit +- 1.96 std`` from ``predict(X, return_std=True)``: the fraction of
  the design points, and of a fine grid, where ``|fit - truth| <= 1.96 std``;
* the same for the bootstrap percentile band
  ``predict_interval(X, kind="bootstrap")`` (refits at the chosen rho with
  the bootstrap multiplicities as weights), for the sizes up to
  ``--bootstrap-max-n``;
* the mean width of each band relative to the Bayesian band, and the cost
  (seconds; the first ``return_std`` call includes the O(N^3) factor).

Each row averages over the seeds (mean, and the 10th percentile over seeds
of the coverage on the grid). Usage::

    python benchmarks/bench_uncertainty.py --quick
    python benchmarks/bench_uncertainty.py --sizes 200 500 1000 --seeds 50
    python benchmarks/bench_uncertainty.py --cost --sizes 500 1000 2000
"""

import argparse
import time

import numpy as np

from skrbf import ThinPlateSplineCV
from skrbf.datasets import classic_function, make_classic

SURFACES = ("franke", "cliff", "saddle")  # Renka & Brown F1, F2, F3
Z95 = 1.959963984540054


def grid(n_side):
    t = np.linspace(0.0, 1.0, n_side)
    gx, gy = np.meshgrid(t, t)
    return np.column_stack([gx.ravel(), gy.ravel()])


def one_run(name, n, noise, seed, Xg, n_boot, do_boot):
    X, y, truth = make_classic(name, n, noise=noise, random_state=seed, return_truth=True)
    truth_g = classic_function(name, Xg)
    sd = noise * float(np.ptp(classic_function(name, grid(201))))
    t0 = time.perf_counter()
    cv = ThinPlateSplineCV(random_state=seed).fit(X, y)
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    best = cv.best_estimator_  # the refit at rho_
    pred, std = best.predict(X, return_std=True)
    t_std_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    pred_g, std_g = best.predict(Xg, return_std=True)
    t_std_grid = time.perf_counter() - t0
    row = {
        "rho": cv.rho_,
        "design": np.mean(np.abs(pred - truth) <= Z95 * std),
        "grid": np.mean(np.abs(pred_g - truth_g) <= Z95 * std_g),
        "sigma_ratio": float(best.noise_std_) / sd,
        "t_fit": t_fit,
        "t_std_first": t_std_first,
        "t_std_grid": t_std_grid,
    }
    if do_boot:
        t0 = time.perf_counter()
        Xall = np.vstack([X, Xg])
        lo, hi = best.predict_interval(
            Xall, kind="bootstrap", coverage=0.95, n_bootstraps=n_boot, random_state=seed
        )
        row["t_boot"] = time.perf_counter() - t0
        tall = np.concatenate([truth, truth_g])
        inside = (lo <= tall) & (tall <= hi)
        row["boot_design"] = inside[:n].mean()
        row["boot_grid"] = inside[n:].mean()
        row["boot_width"] = np.mean(hi[n:] - lo[n:]) / np.mean(2 * Z95 * std_g)
    return row


def cost(sizes, n_queries=2000, repeats=3):
    """Time fit, the first and a cached return_std, predict and gradients side by side."""
    from skrbf import ThinPlateSplineRegressor

    print(f"# cost (best of {repeats}); {n_queries} queries; ratios to one fit in the same process")
    head = (
        f"{'N':>5} | {'fit s':>7} | {'factor s':>8} {'/fit':>5} | {'std s':>7} {'/pred':>6}"
        f" | {'predict':>7} | {'gradient':>8} {'/pred':>6}"
    )
    print(head)
    print("-" * len(head))
    for n in sizes:
        X, y = make_classic("franke", n, noise=0.1, random_state=0)
        Xq = np.random.default_rng(1).uniform(size=(n_queries, 2))

        def best(fn):
            out = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                fn()
                out.append(time.perf_counter() - t0)
            return min(out)

        reg = ThinPlateSplineRegressor(rho=1e-3)
        t_fit = best(lambda reg=reg, X=X, y=y: reg.fit(X, y))

        def first(reg=reg, X=X, y=y, Xq=Xq):
            reg.fit(X, y)
            reg.predict(Xq, return_std=True)

        t_std = best(lambda reg=reg, Xq=Xq: reg.predict(Xq, return_std=True))
        t_factor = best(first) - t_fit - t_std  # the first return_std builds the factor
        t_pred = best(lambda reg=reg, Xq=Xq: reg.predict(Xq))
        t_grad = best(lambda reg=reg, Xq=Xq: reg.predict_gradient(Xq))
        print(
            f"{n:5d} | {t_fit:7.3f} | {t_factor:8.3f} {t_factor / t_fit:5.2f} | {t_std:7.3f}"
            f" {t_std / t_pred:6.2f} | {t_pred:7.3f} | {t_grad:8.3f} {t_grad / t_pred:6.2f}",
            flush=True,
        )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N = 200, 500; 10 seeds; B = 50")
    parser.add_argument("--sizes", type=int, nargs="+", default=[200, 500, 1000, 2000])
    parser.add_argument("--noise", type=float, nargs="+", default=[0.05, 0.1, 0.2])
    parser.add_argument("--surfaces", nargs="+", default=list(SURFACES), choices=list(SURFACES))
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--n-bootstraps", type=int, default=100)
    parser.add_argument("--bootstrap-max-n", type=int, default=500)
    parser.add_argument("--grid", type=int, default=41, help="points per side of the grid")
    parser.add_argument(
        "--cost", action="store_true", help="only time fit / std / gradient for --sizes"
    )
    args = parser.parse_args(argv)
    if args.cost:
        cost(args.sizes)
        return
    if args.quick:
        args.sizes, args.seeds, args.n_bootstraps = [200, 500], 10, 50
    Xg = grid(args.grid)
    criterion = ThinPlateSplineCV().criterion
    print(
        f"# rho by ThinPlateSplineCV() (criterion={criterion!r}); {args.seeds} seeds; "
        f"95% bands; grid {args.grid}x{args.grid}; bootstrap B={args.n_bootstraps} "
        f"for N <= {args.bootstrap_max_n}; noise = fraction of the function's range"
    )
    head = (
        f"{'surface':8} {'N':>5} {'noise':>5} | {'Bayes design':>12} {'grid':>6} {'grid p10':>8}"
        f" | {'boot design':>11} {'grid':>6} {'width':>5} | {'sig/true':>8}"
        f" | {'fit s':>6} {'std s':>6} {'boot s':>6}"
    )
    print(head)
    print("-" * len(head))
    for name in args.surfaces:
        for n in args.sizes:
            for noise in args.noise:
                do_boot = n <= args.bootstrap_max_n
                rows = [
                    one_run(name, n, noise, s, Xg, args.n_bootstraps, do_boot)
                    for s in range(args.seeds)
                ]

                def mean(key, rows=rows):
                    return float(np.mean([r[key] for r in rows]))

                p10 = float(np.percentile([r["grid"] for r in rows], 10))
                boot = (
                    f"{mean('boot_design'):11.3f} {mean('boot_grid'):6.3f} "
                    f"{mean('boot_width'):5.2f}"
                    if do_boot
                    else f"{'-':>11} {'-':>6} {'-':>5}"
                )
                t_boot = f"{mean('t_boot'):6.2f}" if do_boot else f"{'-':>6}"
                print(
                    f"{name:8} {n:5d} {noise:5.2f} | {mean('design'):12.3f} {mean('grid'):6.3f}"
                    f" {p10:8.3f} | {boot} | {mean('sigma_ratio'):8.3f}"
                    f" | {mean('t_fit'):6.2f} {mean('t_std_first'):6.2f} {t_boot}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
