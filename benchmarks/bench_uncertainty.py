"""Coverage of the Bayesian and bootstrap bands of the thin plate smoothing spline.

For truth-known surfaces on [0, 1]^2 (Franke's function and two more of the
classic test functions of Franke (1979)), noise levels given as fractions of
the function's range, rho chosen by ``ThinPlateSplineCV(loss="absolute")``
(Eq. 7 with the absolute loss and size scaling: the default criterion when
the user guide's tables were measured; the default loss is now squared, see
the selection user guide), and many seeds, this measures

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
of the coverage on the grid), and says how many seeds it holds.

``--shared`` shares the work of the data sets that have the same sites:
``make_classic`` draws the sites first and then the standard normal noise,
so for one seed every surface and noise level has the same ``X`` and the
same noise draws. The all-data eigendecomposition and the 50 bootstrap
fits of ``ThinPlateSplineCV()`` depend on ``X`` and the bootstrap draws
only, so one multi-target pass gives every column's out-of-bag losses; each
column's Eq. 7 criterion is then aggregated by the library's own
``OOBAccumulator`` and minimised exactly as ``ThinPlateSplineCV`` does, and
the columns are refitted (multi-output, grouped by the chosen rho) for the
bands. ``--verify-seeds k`` runs the plain ``ThinPlateSplineCV`` per column
on the first ``k`` seeds and stops if any chosen rho differs. ``--out FILE``
appends one JSON line per data set (resumable; ``--summarize FILE...``
prints the table from such files). Usage::

    python benchmarks/bench_uncertainty.py --quick
    python benchmarks/bench_uncertainty.py --sizes 200 500 1000 --seeds 50
    python benchmarks/bench_uncertainty.py --shared --sizes 1000 --seeds 50 --out u.jsonl
    python benchmarks/bench_uncertainty.py --summarize u.jsonl
    python benchmarks/bench_uncertainty.py --cost --sizes 500 1000 2000
"""

import argparse
import json
import os
import time

import numpy as np

from skrbf import ThinPlateSplineCV
from skrbf.datasets import classic_function, make_classic

SURFACES = ("franke", "cliff", "saddle")  # Renka & Brown F1, F2, F3
Z95 = 1.959963984540054

#: The chooser of rho of every table this script printed for the user guide:
#: Eq. 7 with the absolute loss (ThinPlateSplineCV's default loss until issue
#: 13's benchmark moved it to the squared loss), size scaling and the grid.
CHOOSER = {"loss": "absolute"}


def grid(n_side):
    t = np.linspace(0.0, 1.0, n_side)
    gx, gy = np.meshgrid(t, t)
    return np.column_stack([gx.ravel(), gy.ravel()])


def one_run(name, n, noise, seed, Xg, n_boot, do_boot):
    X, y, truth = make_classic(name, n, noise=noise, random_state=seed, return_truth=True)
    truth_g = classic_function(name, Xg)
    sd = noise * float(np.ptp(classic_function(name, grid(201))))
    t0 = time.perf_counter()
    cv = ThinPlateSplineCV(random_state=seed, **CHOOSER).fit(X, y)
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


def shared_choice(X, Y, seed):
    """``ThinPlateSplineCV(random_state=seed, **CHOOSER).fit(X, Y[:, k]).rho_`` for every k.

    One multi-target pass of the default criterion's work (the all-data
    decomposition and the bootstrap fits are the same for every column);
    the per-column out-of-bag absolute losses are recorded by a loss
    callable and aggregated per column by the library's ``OOBAccumulator``.
    """
    from skrbf._core._bootstrap import OOBAccumulator, draw_bootstrap, resolve_loss
    from skrbf._core._path import bootstrap_path, polynomial_accept
    from skrbf._core._rho_cv import DEFAULT_N_RHOS, RhoPath, best_index

    ref = ThinPlateSplineCV(**CHOOSER)
    assert (ref.criterion, ref.loss, ref.scale_rho_by_size, ref.refine, ref.rhos, ref.degree) == (
        "bootstrap_loo",
        "absolute",
        True,
        False,
        None,
        1,
    ), "shared_choice reproduces the defaults it was written for only"
    n, t = Y.shape
    w = np.ones(n)
    path = RhoPath(X, Y, w, ref.degree)
    rhos = path.default_grid(DEFAULT_N_RHOS)
    rng = np.random.RandomState(seed)
    splits = draw_bootstrap(
        n, ref.n_bootstraps, rng, accept=polynomial_accept(X, ref.degree, w), degree=ref.degree
    )
    absolute = resolve_loss("absolute")
    records = []

    def loss(y_true, y_pred):  # called once per rho column of every fit, in order
        e = absolute(y_true, y_pred)
        records.append(e)
        return e.mean(axis=1)

    pieces = bootstrap_path(
        path.data, splits, path.to_normalized_units(rhos), loss, size_scaling=True
    )
    R = rhos.size
    by_key = {}
    for j in range(0, len(records), R):
        E = np.stack(records[j : j + R], axis=1)  # (q, R, t)
        by_key[E.mean(axis=2).tobytes()] = E
    acc = OOBAccumulator(n, R * t)
    for test, losses in pieces:  # split order, as the library adds them
        E = by_key.pop(np.ascontiguousarray(losses).tobytes())
        acc.add(test, E.reshape(len(test), R * t))
    assert not by_key, "every recorded fit matched one split"
    crit = acc.bootstrap_loo_error().reshape(R, t)
    return np.array([rhos[best_index(crit[:, k], "bootstrap_loo")] for k in range(t)])


def shared_runs(n, seed, cases, Xg, n_boot, boot_cases, verify):
    """One row per (surface, noise) case at the sites of ``seed``."""
    from skrbf import ThinPlateSplineRegressor

    data = [make_classic(nm, n, noise=nz, random_state=seed, return_truth=True) for nm, nz in cases]
    X = data[0][0]
    for Xc, _, _ in data:
        assert np.array_equal(Xc, X), "make_classic draws the sites first"
    Y = np.column_stack([d[1] for d in data])
    T = np.column_stack([d[2] for d in data])
    Tg = np.column_stack([classic_function(nm, Xg) for nm, _ in cases])
    t0 = time.perf_counter()
    rho = shared_choice(X, Y, seed)
    t_choice = time.perf_counter() - t0
    rows = [None] * len(cases)
    for r in np.unique(rho):
        cols = np.flatnonzero(rho == r)
        t0 = time.perf_counter()
        reg = ThinPlateSplineRegressor(rho=float(r)).fit(X, Y[:, cols])
        pred, std = reg.predict(X, return_std=True)
        pred_g, std_g = reg.predict(Xg, return_std=True)
        t_std = time.perf_counter() - t0
        bcols = [j for j, c in enumerate(cols) if cases[c] in boot_cases]
        if bcols:
            t0 = time.perf_counter()
            lo, hi = reg.predict_interval(
                np.vstack([X, Xg]), kind="bootstrap", n_bootstraps=n_boot, random_state=seed
            )
            t_boot = time.perf_counter() - t0
        for j, c in enumerate(cols):
            name, noise = cases[c]
            sd = noise * float(np.ptp(classic_function(name, grid(201))))
            row = {
                "surface": name, "n": n, "noise": noise, "seed": seed, "rho": float(r),
                "design": float(np.mean(np.abs(pred[:, j] - T[:, c]) <= Z95 * std[:, j])),
                "grid": float(np.mean(np.abs(pred_g[:, j] - Tg[:, c]) <= Z95 * std_g[:, j])),
                "sigma_ratio": float(np.atleast_1d(reg.noise_std_)[j]) / sd,
                "t_fit": t_choice, "t_std_first": t_std, "shared": len(cases),
            }  # fmt: skip
            if j in bcols:
                tall = np.concatenate([T[:, c], Tg[:, c]])
                inside = (lo[:, j] <= tall) & (tall <= hi[:, j])
                row["boot_design"] = float(inside[:n].mean())
                row["boot_grid"] = float(inside[n:].mean())
                row["boot_width"] = float(
                    np.mean(hi[n:, j] - lo[n:, j]) / np.mean(2 * Z95 * std_g[:, j])
                )
                row["t_boot"] = t_boot
                row["n_boot"] = n_boot
            rows[c] = row
    if verify:
        for c, (name, noise) in enumerate(cases):
            t0 = time.perf_counter()
            cv = ThinPlateSplineCV(random_state=seed, **CHOOSER).fit(X, Y[:, c])
            rows[c]["t_plain_fit"] = time.perf_counter() - t0
            if cv.rho_ != rows[c]["rho"]:
                raise AssertionError(
                    f"shared choice differs from ThinPlateSplineCV: {name} N={n} noise={noise} "
                    f"seed={seed}: {rows[c]['rho']!r} != {cv.rho_!r}"
                )
            rows[c]["verified"] = True
    return rows


def summarize(rows):
    """The table of :func:`main` from per-data-set rows (JSON lines)."""
    head = (
        f"{'surface':8} {'N':>5} {'noise':>5} {'seeds':>5} | {'Bayes design':>12} {'grid':>6}"
        f" {'grid p10':>8} | {'boot design':>11} {'grid':>6} {'width':>5} {'seeds':>5}"
        f" | {'sig/true':>8}"
    )
    print(head)
    print("-" * len(head))
    groups = {}
    for r in rows:
        groups.setdefault((r["surface"], r["n"], r["noise"]), {})[r["seed"]] = r  # dedupe seeds
    order = {s: i for i, s in enumerate(SURFACES)}
    for key in sorted(groups, key=lambda k: (order[k[0]], k[1], k[2])):
        rs = list(groups[key].values())

        def mean(k, rs=rs):
            return float(np.mean([r[k] for r in rs]))

        p10 = float(np.percentile([r["grid"] for r in rs], 10))
        br = [r for r in rs if "boot_design" in r]
        boot = (
            f"{mean('boot_design', br):11.3f} {mean('boot_grid', br):6.3f} "
            f"{mean('boot_width', br):5.2f} {len(br):5d}"
            if br
            else f"{'-':>11} {'-':>6} {'-':>5} {'-':>5}"
        )
        print(
            f"{key[0]:8} {key[1]:5d} {key[2]:5.2f} {len(rs):5d} | {mean('design'):12.3f}"
            f" {mean('grid'):6.3f} {p10:8.3f} | {boot} | {mean('sigma_ratio'):8.3f}"
        )


def run_shared(args, Xg):
    cases = [(nm, nz) for nm in args.surfaces for nz in args.noise]
    boot_cases = [c for c in cases if c[0] in args.bootstrap_surfaces]
    done = set()
    if args.out and os.path.exists(args.out):
        with open(args.out) as fh:
            done = {
                (r["n"], r["seed"]) for r in map(json.loads, fh) if r.get("shared") == len(cases)
            }
    for n in args.sizes:
        bc = boot_cases if n <= args.bootstrap_max_n else []
        for seed in range(args.seed_start, args.seed_start + args.seeds):
            if (n, seed) in done:
                continue
            t0 = time.perf_counter()
            rows = shared_runs(
                n,
                seed,
                cases,
                Xg,
                args.n_bootstraps,
                bc,
                seed - args.seed_start < args.verify_seeds,
            )
            if args.out:
                with open(args.out, "a") as fh:
                    fh.writelines(json.dumps(r) + "\n" for r in rows)
            print(f"# N={n} seed={seed}: {time.perf_counter() - t0:.1f} s", flush=True)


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
    parser.add_argument("--shared", action="store_true", help="share work over same-site data sets")
    parser.add_argument("--seed-start", type=int, default=0)
    parser.add_argument("--verify-seeds", type=int, default=1)
    parser.add_argument(
        "--bootstrap-surfaces", nargs="+", default=list(SURFACES), choices=list(SURFACES)
    )
    parser.add_argument("--out", help="append one JSON line per data set (with --shared)")
    parser.add_argument("--summarize", nargs="+", metavar="FILE", help="print the table")
    args = parser.parse_args(argv)
    if args.summarize:
        rows = []
        for f in args.summarize:
            with open(f) as fh:
                rows += [json.loads(line) for line in fh]
        summarize(rows)
        return
    if args.cost:
        cost(args.sizes)
        return
    if args.quick:
        args.sizes, args.seeds, args.n_bootstraps = [200, 500], 10, 50
    Xg = grid(args.grid)
    if args.shared:
        run_shared(args, Xg)
        return
    criterion = ThinPlateSplineCV(**CHOOSER).criterion
    print(
        f"# rho by ThinPlateSplineCV(loss={CHOOSER['loss']!r}) (criterion={criterion!r}); "
        f"{args.seeds} seeds; "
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
