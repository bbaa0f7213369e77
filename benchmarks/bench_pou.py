"""Partition-of-unity thin plate splines against scipy's local RBF and the global splines.

Rows (one process, methods side by side, the same data for each):

- ``bumps``: 300 Gaussian bumps (widths 0.01-0.05, amplitudes N(0, 1)) on
  the unit square, noise sd 0.05; N scattered training points, held-out
  error against the noise-free surface at 10,000 uniform points.
- ``fbm``: a fractional-Brownian surface (Hurst 0.8, spectral synthesis on a
  1024 x 1024 grid over the unit square, scaled to sd 1; the truth is its
  bilinear interpolant), noise sd 0.05; held out as ``bumps``.
- ``bunny``: the Stanford bunny's front (vertices whose area-weighted
  normal has z-component > 0.5), heights ``z(x, y)``: 80% of them for
  training, with noise sd 0.5 h (h = 0.001, the mean vertex spacing) added,
  20% held out (error against their scanned heights).
- ``franke``: smooth data, Franke's function, N = 2000, noise sd 0.05 (or
  ``--franke N:noise:seed ...``); error on a 100 x 100 grid.

Methods; ``time`` is ``fit`` + ``predict`` of the 10,000 held-out points,
``map`` adds a prediction on a 316 x 316 grid (1e5 points, as for a map):
scipy's local mode costs per query, the patch fits per training point:

- ``pou``: ``PartitionOfUnityTPSCV()`` with its defaults, patch size and rho
  chosen from the data (blended exact leave-one-out; one rho, or per-patch
  rhos where ``rho_selection="auto"`` takes them: the notes then give their
  median); ``pou size=s``: the
  same with ``patch_size=s`` fixed (``--fixed 100``); ``pou <variant>``:
  with the parameters of ``--variants "loss='absolute'" degree=2,overlap=3``;
- ``scipy``: ``RBFInterpolator(kernel="thin_plate_spline", neighbors=50,
  smoothing=s)`` at its best ``s`` of a grid **chosen with the truth** (an
  oracle choice skrbf does not get); the time is one fit + predict at that s;
- ``lowrank``: the global rank-reduced ``ThinPlateSplineCV(n_basis=k,
  criterion="gcv")``;
- ``franke`` only: the exact ``ThinPlateSplineCV(criterion="loo")``.

The machine is shared: read the ratios, not the absolute times.

Run: ``python benchmarks/bench_pou.py`` (``--sizes 10000 30000 100000``,
``--rows bumps fbm bunny franke``, ``--basis 400``, ``--fixed 50 100``;
``--repeats 3`` times pou (defaults and each ``--fixed`` size) and scipy
as the minimum of alternating runs, against the load of a shared machine,
and prints their CPU seconds).

``--profile ROW ...`` (``bunny``, ``bumps:10000``, ``franke:2000:0.05``):
where the CPU time of ``fit`` + ``predict`` goes, on one thread
(``threadpool_limits(1)``: skrbf's blocks run inline, so CPU seconds add
up), for the defaults and each ``--fixed`` size; the minimum of
``--repeats`` runs per phase (inclusive: indented phases are part of the
one above; the evaluation also per patch size evaluated; phases a version
of skrbf does not have are left out, so the script also profiles an older
checkout on ``PYTHONPATH``).
"""

import argparse
import time

import numpy as np

NOISE = 0.05
SEED = 0
N_TEST = 10_000


# ---------------------------------------------------------------- surfaces
def bumps_surface(seed=1, n_bumps=300):
    rng = np.random.default_rng(seed)
    C = rng.uniform(size=(n_bumps, 2))
    S = rng.uniform(0.01, 0.05, n_bumps)
    A = rng.standard_normal(n_bumps)

    def f(X):
        out = np.empty(X.shape[0])
        for s in range(0, X.shape[0], 10_000):
            d2 = ((X[s : s + 10_000, None, :] - C[None]) ** 2).sum(-1)
            out[s : s + 10_000] = np.exp(-d2 / (2 * S**2)) @ A
        return out

    return f


def fbm_surface(seed=2, size=1024, hurst=0.8):
    from scipy.interpolate import RegularGridInterpolator

    rng = np.random.default_rng(seed)
    k = np.fft.fftfreq(size) * size
    kk = np.sqrt(k[:, None] ** 2 + k[None, :] ** 2)
    kk[0, 0] = np.inf
    amp = kk ** (-(hurst + 1.0))
    phase = np.exp(2j * np.pi * rng.uniform(size=(size, size)))
    field = np.fft.ifft2(amp * phase * rng.standard_normal((size, size))).real
    field = (field - field.mean()) / field.std()
    g = np.linspace(0.0, 1.0, size)
    interp = RegularGridInterpolator((g, g), field)
    return lambda X: interp(np.clip(X, 0.0, 1.0))


def synthetic(name, n, seed=SEED):
    f = bumps_surface() if name == "bumps" else fbm_surface()
    rng = np.random.default_rng(seed)
    X = rng.uniform(size=(n, 2))
    y = f(X) + NOISE * rng.standard_normal(n)
    Xt = rng.uniform(size=(N_TEST, 2))
    return X, y, Xt, f(Xt)


def bunny_heights(seed=SEED):
    from skrbf.datasets import load_bunny

    b = load_bunny()
    V, F = b.vertices, b.faces
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # area-weighted
    vn = np.zeros_like(V)
    for j in range(3):
        np.add.at(vn, F[:, j], fn)
    norm = np.linalg.norm(vn, axis=1)
    front = np.flatnonzero(norm > 0)
    front = front[vn[front, 2] / norm[front] > 0.5]
    rng = np.random.default_rng(seed)
    perm = rng.permutation(front)
    n_train = int(0.8 * perm.size)
    tr, te = perm[:n_train], perm[n_train:]
    h = 0.001
    y = V[tr, 2] + 0.5 * h * rng.standard_normal(tr.size)
    return V[tr, :2], y, V[te, :2], V[te, 2]


def franke_data(n=2000, noise=NOISE, seed=SEED):
    from skrbf.datasets import franke, make_franke

    X, y = make_franke(n, noise=noise, random_state=seed)
    g = np.linspace(0, 1, 100)
    G = np.column_stack([a.ravel() for a in np.meshgrid(g, g)])
    return X, y, G, franke(G)


# ----------------------------------------------------------------- methods
def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


MAP_SIDE = 316
GRID = np.column_stack([a.ravel() for a in np.meshgrid(*[np.linspace(0, 1, MAP_SIDE)] * 2)])
MAP = {}


def timed(make, X, y, Xt):
    """Time of fit + predict(Xt), and of a further predict on the map grid."""
    t0 = time.perf_counter()
    est = make().fit(X, y)
    pred = est.predict(Xt)
    t = time.perf_counter() - t0
    t0 = time.perf_counter()
    est.predict(_map_points(X))
    MAP["last"] = t + time.perf_counter() - t0
    return t, pred, est


def _map_points(X):
    lo, hi = X.min(axis=0), X.max(axis=0)
    return lo + GRID * (hi - lo)


def run_pou(X, y, Xt, ft, **kw):
    from skrbf import PartitionOfUnityTPSCV

    t, pred, est = timed(lambda: PartitionOfUnityTPSCV(**kw), X, y, Xt)
    extra = f"P={est.n_patches_}, patch={est.patch_size_}, rho={est.rho_:.3g}"
    if est.rho_selection_ == "per_patch":
        extra += " (per-patch median)"
    return t, rmse(pred, ft), extra


def run_scipy(X, y, Xt, ft, span2):
    from scipy.interpolate import RBFInterpolator

    best = None
    for s in span2 * np.array([0.0, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2]):
        t0 = time.perf_counter()
        rbf = RBFInterpolator(X, y, kernel="thin_plate_spline", neighbors=50, smoothing=s)
        pred = rbf(Xt)
        t = time.perf_counter() - t0
        e = rmse(pred, ft)
        if best is None or e < best[1]:
            best = (t, e, f"s={s:.3g} (oracle)", rbf, t)
    t0 = time.perf_counter()
    best[3](_map_points(X))
    MAP["last"] = best[4] + time.perf_counter() - t0
    return best[:3]


def duel(X, y, Xt, s, repeats, fixed=()):
    """Minimum over ``repeats`` alternating runs of pou and scipy (at ``s``): fit + predict.

    ``fixed``: patch sizes of pou rows timed in the same alternation (their
    wall times are returned too, by size).
    """
    from scipy.interpolate import RBFInterpolator

    from skrbf import PartitionOfUnityTPSCV

    makers = [("pou", {})] + [(f"pou size={k}", {"patch_size": k}) for k in fixed]
    wall = {name: [] for name, _ in makers}
    cpu = {name: [] for name, _ in makers}
    ts, cs = [], []
    for _ in range(repeats):
        for name, kw in makers:
            t0, c0 = time.perf_counter(), time.process_time()
            PartitionOfUnityTPSCV(**kw).fit(X, y).predict(Xt)
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
        t0, c0 = time.perf_counter(), time.process_time()
        RBFInterpolator(X, y, kernel="thin_plate_spline", neighbors=50, smoothing=s)(Xt)
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    parts = [
        f"{name} wall {min(wall[name]):.2f} s, CPU {min(cpu[name]):.2f} s" for name, _ in makers
    ]
    print(
        f"  duel ({repeats} alternating runs, fit + predict of the held-out points): "
        + "; ".join(parts)
        + f"; scipy wall {min(ts):.2f} s, CPU {min(cs):.2f} s; "
        f"CPU ratio scipy/pou {min(cs) / min(cpu['pou']):.2f}",
        flush=True,
    )
    return min(wall["pou"]), min(ts), {k: min(wall[f"pou size={k}"]) for k in fixed}


def run_lowrank(X, y, Xt, ft, k):
    from skrbf import ThinPlateSplineCV

    t, pred, est = timed(
        lambda: ThinPlateSplineCV(n_basis=k, criterion="gcv", random_state=0), X, y, Xt
    )
    return t, rmse(pred, ft), f"k={k}, rho={est.rho_:.3g}"


def run_exact(X, y, Xt, ft):
    from skrbf import ThinPlateSplineCV

    t, pred, est = timed(lambda: ThinPlateSplineCV(criterion="loo"), X, y, Xt)
    return t, rmse(pred, ft), f"rho={est.rho_:.3g}"


def table(rows):
    head = f"{'data':8s} {'N':>7s} {'method':26s} {'RMSE':>9s} {'time s':>7s} {'map s':>7s} " + (
        f"{'RMSE/pou':>8s} {'time/pou':>8s} {'map/pou':>8s}  notes"
    )
    print(head)
    print("-" * len(head))
    for data, n, method, t, tm, e, ref, extra in rows:
        print(
            f"{data:8s} {n:7d} {method:26s} {e:9.5f} {t:7.2f} {tm:7.2f} "
            f"{e / ref[1]:8.2f} {t / ref[0]:8.2f} {tm / ref[3]:8.2f}  {extra}",
            flush=True,
        )


#: ``--profile`` phases: (label, module path, attribute, depth).
PROFILE_PHASES = [
    ("fit", "skrbf._pou", "PartitionOfUnityTPSCV.fit", 0),
    ("cover, frames, weights (_prepare)", "skrbf._pou", "_prepare", 1),
    ("evaluation (criteria on the subset)", "skrbf._pou", "PartitionOfUnityTPSCV._evaluate", 1),
    ("the grid (its patches decomposed)", "skrbf._pou", "PartitionOfUnityTPSCV._first_grid", 2),
    ("the grid from spectra (_grid)", "skrbf._pou", "PartitionOfUnityTPSCV._grid", 2),
    ("patch decompositions (the grid's too)", "skrbf._core._patches", "_decompose", 2),
    ("of which eigh", "numpy.linalg", "eigh", 3),
    ("rho path: fitted, LOO values", "skrbf._core._patches", "path_fit_criteria", 2),
    ("final fit of the other patches (Cholesky)", "skrbf._pou", "_fit_model", 1),
    ("predict", "skrbf._pou", "_predict", 0),
]


def profile(rows, fixed, repeats):
    """Print the CPU seconds of each phase of ``fit`` + ``predict`` (module docs)."""
    import importlib

    from threadpoolctl import threadpool_limits

    from skrbf import PartitionOfUnityTPSCV

    spent = {}

    def timed_phase(label, f):
        def wrapper(*args, **kwargs):
            if label in active:  # nested (recursive) calls count once
                return f(*args, **kwargs)
            active.add(label)
            c0 = time.process_time()
            try:
                return f(*args, **kwargs)
            finally:
                dt = time.process_time() - c0
                spent[label] = spent.get(label, 0.0) + dt
                if f is evaluate:  # also per patch size (args: self, prep, ...)
                    key = (label, int(args[1].cover.members.shape[1]))
                    spent[key] = spent.get(key, 0.0) + dt
                active.discard(label)

        return wrapper

    active = set()
    undo = []
    evaluate = PartitionOfUnityTPSCV._evaluate
    for label, module, attr, _ in PROFILE_PHASES:
        owner = importlib.import_module(module)
        *path, name = attr.split(".")
        for part in path:
            owner = getattr(owner, part)
        f = getattr(owner, name, None)
        if f is None:  # a phase of another version of skrbf
            continue
        setattr(owner, name, timed_phase(label, f))
        undo.append((owner, name, f))
    try:
        for row in rows:
            X, y, Xt, _ = _profile_data(row)
            for size in [None, *fixed]:
                kw = {} if size is None else {"patch_size": size}
                best, total = {}, None
                with threadpool_limits(1):
                    for _ in range(max(1, repeats)):
                        spent.clear()
                        c0 = time.process_time()
                        est = PartitionOfUnityTPSCV(**kw).fit(X, y)
                        est.predict(Xt)
                        t = time.process_time() - c0
                        total = t if total is None else min(total, t)
                        for k, v in spent.items():
                            best[k] = min(best.get(k, np.inf), v)
                print(
                    f"{row} {'defaults' if size is None else f'patch_size={size}'} "
                    f"(chosen {est.patch_size_}, {est.n_patches_} patches): CPU s of fit + "
                    f"predict of {Xt.shape[0]} points, one thread, min of {max(1, repeats)}"
                )
                for label, _, _, depth in PROFILE_PHASES:
                    if label in best:
                        print(f"  {'  ' * depth}{label:{50 - 2 * depth}s} {best[label]:6.3f}")
                    for key in sorted(k for k in best if isinstance(k, tuple) and k[0] == label):
                        name = f"patch_size={key[1]}"
                        print(f"  {'  ' * (depth + 1)}{name:{48 - 2 * depth}s} {best[key]:6.3f}")
                print(f"  {'total':50s} {total:6.3f}", flush=True)
    finally:
        for owner, name, f in undo:
            setattr(owner, name, f)


def _profile_data(row):
    name, *rest = row.split(":")
    if name == "bunny":
        return bunny_heights()
    if name == "franke":
        n, noise = (int(rest[0]), float(rest[1])) if rest else (2000, NOISE)
        return franke_data(n, noise)
    return synthetic(name, int(rest[0]))


def parse_variant(text):
    """``"a=1,b='x'"`` -> ``{"a": 1, "b": "x"}`` (values Python literals)."""
    import ast

    call = ast.parse(f"f({text})", mode="eval").body
    return {k.arg: ast.literal_eval(k.value) for k in call.keywords}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 30_000, 100_000])
    parser.add_argument("--rows", nargs="+", default=["bumps", "fbm", "bunny", "franke"])
    parser.add_argument("--basis", type=int, default=400, help="k of the rank-reduced spline")
    parser.add_argument(
        "--repeats", type=int, default=1, help="time pou and scipy as the min of alternating runs"
    )
    parser.add_argument("--lowrank-max", type=int, default=30_000, help="largest N for lowrank")
    parser.add_argument(
        "--fixed", type=int, nargs="*", default=[100], help="rows with patch_size fixed"
    )
    parser.add_argument(
        "--franke", nargs="+", default=["2000:0.05:0"], help="franke rows as N:noise:seed"
    )
    parser.add_argument(
        "--variants",
        nargs="*",
        default=[],
        help="extra pou rows, each 'key=value,key=value' of PartitionOfUnityTPSCV "
        "parameters (values Python literals), e.g. loss='absolute' degree=2,overlap=3",
    )
    parser.add_argument("--profile", nargs="+", metavar="ROW", help="CPU seconds per phase")
    args = parser.parse_args(argv)
    if args.profile:
        return profile(args.profile, args.fixed, args.repeats)
    rows = []
    variants = [(v, parse_variant(v)) for v in args.variants]

    def variant_rows(data, X, y, Xt, ft, ref):
        out = []
        for name, kw in variants:
            t, e, extra = run_pou(X, y, Xt, ft, **kw)
            out.append((data, X.shape[0], f"pou {name}", t, MAP["last"], e, ref, extra))
        return out

    def block(data, X, y, Xt, ft, span2, *, lowrank=True):
        n = X.shape[0]
        ref = run_pou(X, y, Xt, ft) + (MAP["last"],)
        out = [(data, n, "pou (defaults, LOO)", ref[0], ref[3], ref[1], ref, ref[2])]
        for size in args.fixed:
            t, e, extra = run_pou(X, y, Xt, ft, patch_size=size)
            out.append((data, n, f"pou size={size}", t, MAP["last"], e, ref, extra))
        out.extend(variant_rows(data, X, y, Xt, ft, ref))
        t, e, extra = run_scipy(X, y, Xt, ft, span2)
        out.append((data, n, "scipy neighbors=50", t, MAP["last"], e, ref, extra))
        if args.repeats > 1:
            s_best = float(extra.split("=")[1].split()[0])
            tp, ts, tf = duel(X, y, Xt, s_best, args.repeats, args.fixed)
            ref = (tp,) + ref[1:]
            timed_rows = {0: tp, len(out) - 1: ts}
            timed_rows.update({1 + i: tf[k] for i, k in enumerate(args.fixed)})
            out = [(*r[:3], timed_rows.get(i, r[3]), *r[4:6], ref, r[7]) for i, r in enumerate(out)]
            note = f", time: min of {args.repeats} alternating runs"
            out = [r[:7] + (r[7] + (note if i in timed_rows else ""),) for i, r in enumerate(out)]
        if lowrank and n <= args.lowrank_max:
            t, e, extra = run_lowrank(X, y, Xt, ft, args.basis)
            out.append((data, n, f"lowrank GCV k={args.basis}", t, MAP["last"], e, ref, extra))
        table(out)
        rows.extend(out)

    for name in ("bumps", "fbm"):
        if name in args.rows:
            for n in args.sizes:
                X, y, Xt, ft = synthetic(name, n)
                block(name, X, y, Xt, ft, 1.0)
    if "bunny" in args.rows:
        X, y, Xt, ft = bunny_heights()
        span2 = float(np.ptp(X, axis=0).max()) ** 2
        block("bunny", X, y, Xt, ft, span2)
    if "franke" in args.rows:
        for spec in args.franke:
            n, noise, seed = spec.split(":")
            n, noise, seed = int(n), float(noise), int(seed)
            X, y, G, fg = franke_data(n, noise, seed)
            label = f"franke{noise:g}"
            ref = run_pou(X, y, G, fg) + (MAP["last"],)
            out = [(label, n, "pou (defaults, LOO)", ref[0], ref[3], ref[1], ref, ref[2])]
            for size in args.fixed:
                t, e, extra = run_pou(X, y, G, fg, patch_size=size)
                out.append((label, n, f"pou size={size}", t, MAP["last"], e, ref, extra))
            out.extend(variant_rows(label, X, y, G, fg, ref))
            t, e, extra = run_exact(X, y, G, fg)
            out.append((label, n, "exact ThinPlateSplineCV", t, MAP["last"], e, ref, extra))
            t, e, extra = run_scipy(X, y, G, fg, 1.0)
            out.append((label, n, "scipy neighbors=50", t, MAP["last"], e, ref, extra))
            table(out)
            rows.extend(out)
    print()
    print("Full table:")
    table(rows)


if __name__ == "__main__":
    main()
