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
    args = p.parse_args(argv)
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
