"""Robustness of ``PartitionOfUnityTPSCV(n_select=...)``: the subset choice against every point.

For each data set (none of them the seeds ``n_select``'s default was tuned
on) the CV is fitted with each variant of the evaluation subset and with
``n_select=None`` (criteria at every point), alternating in one process;
printed: the chosen ``(patch size, rho)`` of each, the true RMSE (against
the noise-free surface at 10,000 uniform points) relative to ``None``,
CPU seconds of the fit (``time.process_time``, both threads), the number of
points evaluated and ``rho_selection_`` (with the default
``rho_selection="auto"``, every point, ``None``, always tries per-patch
rhos; a subset only where its patches are a third of all, so the default
variants differ from ``None`` there too).

Data (unit square, noise sd 0.05 unless said):

- ``bumps<s>``: 300 Gaussian bumps as in ``bench_pou.py``, surface seed s;
- ``fbm<s>``: the fractional-Brownian surface of ``bench_pou.py``, seed s;
- ``franke<sd>``: Franke's function, noise sd;
- ``chirp``: ``sin(2 pi (3 + 12 x) x) cos(3 pi y)`` (detail grows along x
  only: anisotropic, nonuniform);
- ``cluster``: the bumps of seed 7 at sites drawn 70% from 40 Gaussian
  clusters (sd 0.03) and 30% uniform (nonuniform density).

Variants: ``None`` (every point), ``auto`` (the default: 2500 points,
more while the choice is unresolved), ``2500`` (runs of
``EVAL_RUN_CELLS`` cells), and ``n_select:group`` with ``group`` the cells
per run, ``n_select:group:m`` with the runs at the middles of the
segments of the tree order (``2500:32:m``: the previous default; without
``:m`` at offsets varying by the golden ratio, the library's rule);
``global`` or ``global:<variant>``: that variant with
``rho_selection="global"`` (the default ``"auto"`` may take per-patch rhos).

Run: ``python benchmarks/bench_pou_select.py --sizes 20000 50000 100000 200000``
(``--data bumps3 fbm5 ...``, ``--variants 2500:32 2500``).

``--size-test ROW ...``: what ``patch_size="auto"`` sees when it grows the
patches (could a paired test on the evaluation points, or a quarter of
them, tell a worthwhile larger size from a worthless one?). Rows:
``bunny`` (the heights of ``bench_pou.py``), ``franke:<sd>:<seed>``
(``bench_pou.py``'s 2,000 Franke points) and ``<data>:<N>:<seed>`` (the
data above, e.g. ``franke0.1:20000:13``). For each size evaluated, on the
same evaluation points as the first: the criterion, its mean paired gain
over the first size's per-point terms (each at its chosen rho) with its
``z`` (mean over standard error; ``z 1/4``: on a random quarter of the
points; ``z run``: on the points of every fourth run of cells, a quarter
as the evaluation could take it; ``z prev``: against the previous size,
the best so far), the noise variance ``s2 = n RSS / (n - dof)`` of the blended fit,
the criterion's excess over it, and the effective dof per point; then the
size chosen and the held-out RMSE (``--fixed-size`` adds the RMSE of each
size fitted on its own).
"""

import argparse
import functools
import os
import time

import numpy as np

import skrbf._pou as pou_mod
from skrbf import PartitionOfUnityTPSCV
from skrbf._core._patches import EVAL_RUN_CELLS, evaluation_subset

try:  # as bench_pou.py
    from bench_pou import bumps_surface, fbm_surface
except ImportError:  # pragma: no cover
    import sys

    sys.path.insert(0, os.path.dirname(__file__))
    from bench_pou import bumps_surface, fbm_surface

N_TEST = 10_000


def surface(name):
    from skrbf.datasets import franke

    if name.startswith("bumps"):
        return bumps_surface(seed=int(name[5:])), 0.05, "uniform"
    if name.startswith("fbm"):
        return fbm_surface(seed=int(name[3:])), 0.05, "uniform"
    if name.startswith("franke"):
        return franke, float(name[6:]), "uniform"
    if name == "chirp":
        return (
            lambda X: (
                np.sin(2 * np.pi * (3 + 12 * X[:, 0]) * X[:, 0]) * np.cos(3 * np.pi * X[:, 1])
            ),
            0.05,
            "uniform",
        )
    if name == "cluster":
        return bumps_surface(seed=7), 0.05, "cluster"
    raise ValueError(name)


def make(name, n, seed=11):
    f, noise, sites = surface(name)
    rng = np.random.default_rng(seed)
    if sites == "uniform":
        X = rng.uniform(size=(n, 2))
    else:
        centres = rng.uniform(0.1, 0.9, size=(40, 2))
        k = int(0.7 * n)
        X = np.vstack(
            [
                centres[rng.integers(0, 40, k)] + 0.03 * rng.standard_normal((k, 2)),
                rng.uniform(size=(n - k, 2)),
            ]
        )
        X = np.clip(X, 0.0, 1.0)
    y = f(X) + noise * rng.standard_normal(n)
    Xt = rng.uniform(size=(N_TEST, 2))
    return X, y, Xt, f(Xt)


def fit(variant, X, y, Xt, ft):
    spread = "golden"
    kw = {}
    if variant.startswith("global"):  # "global" or "global:<variant>": one rho for the data
        kw["rho_selection"] = "global"
        variant = variant.partition(":")[2] or "auto"
    if variant in ("None", "auto"):
        n_select, group = None if variant == "None" else "auto", EVAL_RUN_CELLS
    elif ":" in variant:
        parts = variant.split(":")
        n_select, group = int(parts[0]), int(parts[1])
        if len(parts) > 2:
            spread = {"m": "middle", "g": "golden"}[parts[2]]
    else:
        n_select, group = int(variant), EVAL_RUN_CELLS
    pou_mod.evaluation_subset = functools.partial(evaluation_subset, group=group, spread=spread)
    try:
        c0 = time.process_time()
        est = PartitionOfUnityTPSCV(n_select=n_select, **kw).fit(X, y)
        cpu = time.process_time() - c0
    finally:
        pou_mod.evaluation_subset = evaluation_subset
    e = float(np.sqrt(np.mean((est.predict(Xt) - ft) ** 2)))
    return est.patch_size_, est.rho_, e, cpu, est.n_select_, est.rho_selection_


def size_test_data(row):
    """``(X, y, Xt, ft)`` of a ``--size-test`` row."""
    from bench_pou import bunny_heights, franke_data

    if row == "bunny":
        return bunny_heights()
    name, *rest = row.split(":")
    if name == "franke":
        return franke_data(2000, float(rest[0]), int(rest[1]))
    return make(name, int(rest[0]), int(rest[1]))


def size_test(rows, fixed_size=False):
    """Print the paired comparison of each grown patch size with the first (module docs)."""
    seen = []
    evaluate = PartitionOfUnityTPSCV._evaluate

    def recording(self, prep, rhos, locs, everything, mode, **kw):
        ev = evaluate(self, prep, rhos, locs, everything, mode, **kw)
        seen.append((prep.cover.members.shape[1], locs, ev, prep.cover.cells))
        return ev

    def z_of(d):
        return d.mean() / (d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else np.nan

    print(f"load average at start: {os.getloadavg()[0]:.1f}")
    print(
        f"{'row':20s} {'size':>5s} {'n_eval':>6s} {'criterion':>10s} {'gain %':>7s} "
        f"{'z':>6s} {'z 1/4':>6s} {'z run':>6s} {'z prev':>6s} {'s2':>10s} {'excess %':>8s} "
        f"{'dof/pt':>7s}"
    )
    PartitionOfUnityTPSCV._evaluate = recording
    try:
        for row in rows:
            X, y, Xt, ft = size_test_data(row)
            seen.clear()
            est = PartitionOfUnityTPSCV().fit(X, y)
            e = float(np.sqrt(np.mean((est.predict(Xt) - ft) ** 2)))
            first = prev = None
            quarter = run = None
            for size, locs, ev, cells in seen:
                b, n = ev.best, locs.size
                crit, dof = ev.errors["loo_error"][b], ev.dof[b]
                s2 = n * ev.errors["training_error"][b] / (n - dof)
                gain = z = zq = zr = zp = np.nan
                # per-sample terms; in the order of the sample locations (one per distinct
                # location here: the benchmarks' data have no repeated locations)
                terms = None if ev.evidence is None else ev.evidence[1][:, b]
                if terms is None or terms.size != locs.size:
                    continue  # every point (no subset terms) or repeated locations
                if first is None:
                    first = (locs, terms, crit)
                    quarter = np.random.default_rng(0).permutation(terms.size)[: terms.size // 4]
                    # the run (of EVAL_RUN_CELLS tree cells) of each evaluation location
                    cell = np.empty(max(c.max() for c in cells) + 1, dtype=int)
                    for i, c in enumerate(cells):
                        cell[c] = i
                    runs = cell[locs] // EVAL_RUN_CELLS
                    run = np.isin(runs, np.unique(runs)[::4])
                elif np.array_equal(locs, first[0]):
                    d = first[1] - terms
                    gain = 100 * d.mean() / first[2]
                    z, zq, zr, zp = z_of(d), z_of(d[quarter]), z_of(d[run]), z_of(prev - terms)
                else:
                    continue  # a later evaluation on more points (n_select="auto")
                prev = terms
                print(
                    f"{row:20s} {size:5d} {n:6d} {crit:10.4e} {gain:7.2f} {z:6.2f} {zq:6.2f} "
                    f"{zr:6.2f} {zp:6.2f} {s2:10.4e} {100 * (crit - s2) / crit:8.1f} "
                    f"{dof / n:7.3f}",
                    flush=True,
                )
            print(f"{row:20s} chosen patch_size={est.patch_size_}, held-out RMSE {e:.5f}")
            if fixed_size:
                for size in sorted({s for s, *_ in seen}):
                    f = PartitionOfUnityTPSCV(patch_size=size).fit(X, y)
                    e = float(np.sqrt(np.mean((f.predict(Xt) - ft) ** 2)))
                    print(f"{row:20s} patch_size={size}: held-out RMSE {e:.5f}", flush=True)
    finally:
        PartitionOfUnityTPSCV._evaluate = evaluate
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[20_000, 50_000, 100_000, 200_000])
    p.add_argument(
        "--data",
        nargs="+",
        default=["bumps3", "bumps4", "fbm5", "fbm6", "franke0.02", "franke0.1", "chirp", "cluster"],
    )
    p.add_argument("--variants", nargs="+", default=["2500", "auto"])
    p.add_argument("--seeds", type=int, nargs="+", default=[11], help="seeds of sites, noise")
    p.add_argument("--size-test", nargs="+", metavar="ROW", help="the paired size comparison")
    p.add_argument("--fixed-size", action="store_true", help="with --size-test: each size alone")
    args = p.parse_args(argv)
    if args.size_test:
        return size_test(args.size_test, args.fixed_size)
    print(f"load average at start: {os.getloadavg()[0]:.1f}")
    print(
        f"{'data':11s} {'N':>7s} {'variant':9s} {'size':>5s} {'rho':>9s} {'RMSE':>9s} "
        f"{'/None':>6s} {'CPU s':>6s} {'/None':>6s} {'n_eval':>7s} {'rho':6s}"
    )
    summary = {v: [] for v in args.variants}
    for n in args.sizes:
        for name, seed in ((d, s) for d in args.data for s in args.seeds):
            X, y, Xt, ft = make(name, n, seed)
            res = {}
            for v in ["None", *args.variants]:  # alternate: None first, then each variant
                res[v] = fit(v, X, y, Xt, ft)
            ref = res["None"]
            for v in ["None", *args.variants]:
                s, r, e, c, k, how = res[v]
                same = "" if v == "None" or (s, r) == ref[:2] else " *"
                print(
                    f"{name:11s} {n:7d} {v:9s} {s:5d} {r:9.3g} {e:9.5f} {e / ref[2]:6.3f} "
                    f"{c:6.2f} {c / ref[3]:6.2f} {k:7d} {how[:6]:6s}{same}",
                    flush=True,
                )
                if v != "None":
                    summary[v].append(((s, r) != ref[:2], e / ref[2], c / ref[3]))
    print(f"load average at end: {os.getloadavg()[0]:.1f}")
    for v, rows in summary.items():
        d, er, cr = (np.array(a) for a in zip(*rows, strict=True))
        print(
            f"variant {v}: {int(d.sum())}/{d.size} choices differ from None; RMSE/None mean "
            f"{er.mean():.4f}, worst {er.max():.4f}; CPU/None mean {cr.mean():.2f}"
        )


if __name__ == "__main__":
    main()
