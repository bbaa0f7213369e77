"""Large N: the rank-reduced thin plate spline against scipy, verde and mgcv.

Franke's function on the unit square plus Gaussian noise (sd 0.05); true
RMSE on a 100 x 100 grid; time from the start of ``fit`` to a fitted model
with rho chosen from the data (GCV or REML). Every row runs in its own
subprocess, one after the other, so its peak resident memory is its own
(``ru_maxrss``, including the ~150 MB of the interpreter and libraries).

Peers, side by side in the same run:

- scipy ``RBFInterpolator(kernel="thin_plate_spline", neighbors=50,
  smoothing=s)`` at its best ``s`` **found with the truth** (an oracle
  choice that skrbf does not get); the time is one fit + grid prediction at
  that ``s``.
- verde ``Spline(damping=d, force_coords=...)`` (when installed) with ``k``
  forces at random data points (``--verde-forces``, 200 and 400) and ``d``
  also chosen with the truth (``VERDE_DAMPINGS``); and verde's
  ``SplineCV`` on the same grid, ``d`` chosen by its 5-fold cross-validation
  from the data (up to ``--verde-cv-max``). Their time is the fit, as
  skrbf's (the grid prediction's CPU seconds are in the notes); SciPy's
  local interpolator does its work in the prediction, so its time is fit +
  prediction.
- mgcv via ``Rscript`` (when installed): ``bam(y ~ s(x1, x2, bs="tp",
  k=100), method="fREML", discrete=TRUE)`` and ``gam(..., method="REML")``
  (``gam`` only up to ``--gam-max``); time of the model fit inside R.
- At ``--exact-n`` the exact ``ThinPlateSplineCV(criterion="gcv")`` against
  the rank-reduced fit with the recommended ``k``.

Every row is timed warm: skrbf and verde's ``SplineCV`` after one warm-up
fit on 2,000 other points, scipy and verde's ``Spline`` after their oracle
search (imports, BLAS and thread start-up are not in their time; the exact
spline at ``--exact-n`` is timed cold, its start-up negligible against it).

The machine is shared: read the ratios, not the absolute times.

Run: ``python benchmarks/bench_large.py`` (``--sizes 10000 100000 1000000``,
``--quick`` for N = 1e4 and 1e5 only); ``--centres 100000`` prints the
centre-choice measurement of the user guide instead, ``--candidates N``
the candidates-per-basis-function measurement (``--ks``, ``--mults``,
``--seeds``). ``--extra-ks`` adds skrbf rows with other ``n_basis`` (first
criterion), ``--no-mgcv`` leaves out the R rows; ``--row-cost`` prints
the CPU time per row of each step of the design and the data factor,
``--factor N`` the data factor's CPU time by QR updates and by the Gram,
``--parts N`` the CPU time of each step of one GCV fit; ``--versus verde
N`` times skrbf and verde in one process, alternating, by the issue's
protocol (the fit) and fit + grid prediction, with verde's ``SplineCV``
and verde's ``Spline`` on one BLAS thread (``--versus-states S`` and
``--versus-data-seeds D`` then the true RMSE over S seeds and D data sets);
``--verde-parts N`` the steps of verde's ``Spline.fit`` (its jacobian and
its least squares) alternating with skrbf's fit (``--versus-k``,
``--repeats``); ``--levers N`` the accuracy and CPU time of the levers
tried on that fit (candidates, ``n_basis``, the rho choice, candidate
sets).
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

NOISE = 0.05
SEED = 0
#: Untimed pause before each timed run of ``--versus`` and ``--verde-parts``:
#: OpenBLAS's threads spin for a while after a call (verde's ``Ridge``), and
#: that CPU time would be charged to whichever run follows (measured: about
#: 30 ms of CPU on the skrbf fit right after verde's at load 10).
PAUSE = 0.25
#: verde's damping grid (its best is chosen with the truth, or by SplineCV)
VERDE_DAMPINGS = [1e-4, 1e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0]
#: The ``--versus verde`` row of verde's ``Spline`` with BLAS on one thread
#: (threadpoolctl): its own work without its BLAS threads, which on a busy
#: machine spin and wait for each other (its default-threads CPU time is
#: 0.10 s on an idle machine, 0.3-0.6 s at load 5-13).
ONE_THREAD_LABEL = "verde Spline, BLAS 1 thread"


def recommended_k(n):
    """The rule of docs/user_guide/large_n.rst: 120 up to 1e5 points, 150 beyond."""
    return 120 if n <= 100_000 else 150


def franke_data(n, seed=SEED):
    from skrbf.datasets import franke

    rng = np.random.RandomState(seed)
    X = rng.uniform(size=(n, 2))
    y = franke(X) + NOISE * rng.normal(size=n)
    return X, y


def grid():
    from skrbf.datasets import franke

    g = np.linspace(0.0, 1.0, 100)
    G = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    return G, franke(G)


def rmse(pred, truth):
    return float(np.sqrt(np.mean((np.asarray(pred).reshape(-1) - truth) ** 2)))


# --------------------------------------------------------------------------
# One measurement (run in a child process)
# --------------------------------------------------------------------------
def _skrbf_cv(X, y, k, criterion, bins=None):
    from skrbf import ThinPlateSplineCV
    from skrbf._tps_cv import CV_CRITERIA

    if criterion in CV_CRITERIA:
        return ThinPlateSplineCV(
            n_basis=k, criterion=criterion, random_state=SEED, discretize=bins
        ).fit(X, y)
    # REML before ThinPlateSplineCV accepts criterion="reml": the same path
    # object ThinPlateSplineCV uses, rho = argmin of its "reml" column.
    from types import SimpleNamespace

    from sklearn.base import BaseEstimator

    from skrbf._lowrank_fit import LowRankRhoPath

    est = BaseEstimator()
    est.n_features_in_ = X.shape[1]
    path = LowRankRhoPath(
        X, y[:, None], np.ones(X.shape[0]), 1, n_basis=k, centers=None,
        random_state=SEED, criterion=criterion,
    )  # fmt: skip
    rhos = path.default_grid(30)
    res = path.evaluate(rhos)
    rho = float(rhos[int(np.nanargmin(res.errors[criterion]))])
    best = path.refit(rho, est, True)
    return SimpleNamespace(best_estimator_=best, predict=best.predict, rho_=rho)


def run_one(spec):
    G, truth = grid()
    X, y = franke_data(spec["n"])
    kind = spec["kind"]
    out = {}
    if kind == "skrbf":
        # one warm-up fit on other data (imports, BLAS and thread start-up), as
        # the peers are timed after their oracle search: every row is timed warm
        Xw, yw = franke_data(2000, seed=SEED + 1)
        bins = spec.get("bins")
        _skrbf_cv(Xw, yw, min(spec["k"], 100), spec["criterion"], bins)
        t0, c0 = time.perf_counter(), time.process_time()
        cv = _skrbf_cv(X, y, spec["k"], spec["criterion"], bins)
        out["time"] = time.perf_counter() - t0
        out["cpu"] = time.process_time() - c0
        out["rmse"] = rmse(cv.predict(G), truth)
        kc = cv.best_estimator_.k_check_
        out["info"] = f"edf {kc['effective_dof']:.0f}, k-index {kc['k_index']:.2f}"
        if bins is not None:
            out["info"] += f", {cv.n_cells_} cells"
    elif kind == "exact":
        from skrbf import ThinPlateSplineCV

        t0, c0 = time.perf_counter(), time.process_time()
        cv = ThinPlateSplineCV(criterion="gcv").fit(X, y)
        out["time"] = time.perf_counter() - t0
        out["cpu"] = time.process_time() - c0
        out["rmse"] = rmse(cv.predict(G), truth)
        out["info"] = f"edf {cv.cv_results_['effective_dof'][cv.best_index_]:.0f}"
    elif kind == "scipy":
        from scipy.interpolate import RBFInterpolator

        best = None
        for s in spec["smoothings"]:
            f = RBFInterpolator(X, y, kernel="thin_plate_spline", neighbors=50, smoothing=s)
            e = rmse(f(G), truth)
            if best is None or e < best[1]:
                best = (s, e)
        t0, c0 = time.perf_counter(), time.process_time()
        f = RBFInterpolator(X, y, kernel="thin_plate_spline", neighbors=50, smoothing=best[0])
        pred = f(G)
        out["time"] = time.perf_counter() - t0
        out["cpu"] = time.process_time() - c0
        out["rmse"] = rmse(pred, truth)
        out["info"] = f"smoothing {best[0]:g} chosen with the truth"
    elif kind == "verde_cv":
        import warnings

        import verde as vd

        rng = np.random.RandomState(SEED)
        forces = X[rng.choice(X.shape[0], spec["k"], replace=False)]
        fc = (forces[:, 0], forces[:, 1])
        with warnings.catch_warnings():  # warm-up on other data, as the other rows
            warnings.simplefilter("ignore", FutureWarning)
            Xw, yw = franke_data(2000, seed=SEED + 1)
            vd.Spline(damping=1e-2, force_coords=fc).fit((Xw[:, 0], Xw[:, 1]), yw)
        t0, c0 = time.perf_counter(), time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            sp = vd.SplineCV(dampings=spec["dampings"], force_coords=fc).fit((X[:, 0], X[:, 1]), y)
        out["time"] = time.perf_counter() - t0  # the fit, as skrbf's rows
        out["cpu"] = time.process_time() - c0
        c1 = time.process_time()
        pred = sp.predict((G[:, 0], G[:, 1]))
        out["rmse"] = rmse(pred, truth)
        out["info"] = (
            f"{spec['k']} forces, damping {sp.damping_:g} chosen by 5-fold CV; "
            f"grid prediction {time.process_time() - c1:.2f} cpu s more"
        )
    elif kind == "verde":
        import verde as vd

        rng = np.random.RandomState(SEED)
        forces = X[rng.choice(X.shape[0], spec["k"], replace=False)]
        coords = (X[:, 0], X[:, 1])
        fc = (forces[:, 0], forces[:, 1])
        best = None
        for d in spec["dampings"]:
            sp = vd.Spline(damping=d, force_coords=fc).fit(coords, y)
            e = rmse(sp.predict((G[:, 0], G[:, 1])), truth)
            if best is None or e < best[1]:
                best = (d, e)
        t0, c0 = time.perf_counter(), time.process_time()
        sp = vd.Spline(damping=best[0], force_coords=fc).fit(coords, y)
        out["time"] = time.perf_counter() - t0  # the fit, as skrbf's rows
        out["cpu"] = time.process_time() - c0
        c1 = time.process_time()
        pred = sp.predict((G[:, 0], G[:, 1]))
        out["rmse"] = rmse(pred, truth)
        out["info"] = (
            f"{spec['k']} forces, damping {best[0]:g} chosen with the truth; "
            f"grid prediction {time.process_time() - c1:.2f} cpu s more"
        )
    elif kind in ("bam", "gam"):
        out.update(_mgcv(X, y, G, truth, kind, spec["k"]))
    return out


def _mgcv(X, y, G, truth, kind, k):
    tmp = tempfile.mkdtemp(prefix="bench_large_")
    try:
        np.savetxt(os.path.join(tmp, "d.csv"), np.column_stack([X, y]), delimiter=",")
        np.savetxt(os.path.join(tmp, "g.csv"), G, delimiter=",")
        model = (
            f'bam(y ~ s(x1, x2, bs="tp", k={k}), data=d, method="fREML", discrete=TRUE)'
            if kind == "bam"
            else f'gam(y ~ s(x1, x2, bs="tp", k={k}), data=d, method="REML")'
        )
        script = f"""
suppressMessages(library(mgcv))
d <- read.csv("{tmp}/d.csv", header=FALSE, col.names=c("x1","x2","y"))
g <- read.csv("{tmp}/g.csv", header=FALSE, col.names=c("x1","x2"))
st <- system.time(m <- {model})
p <- predict(m, newdata=g)
write.csv(data.frame(p=p), "{tmp}/p.csv", row.names=FALSE)
cat(st[["elapsed"]], st[["user.self"]] + st[["sys.self"]], sum(m$edf), "\\n")
"""
        res = subprocess.run(["Rscript", "-e", script], capture_output=True, text=True, check=True)
        t, cpu, edf = map(float, res.stdout.split()[-3:])
        pred = np.loadtxt(os.path.join(tmp, "p.csv"), delimiter=",", skiprows=1)
        info = f"edf {edf:.0f}, fit time in R"
        return {"time": t, "cpu": cpu, "rmse": rmse(pred, truth), "info": info}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def measure(spec):
    """Run ``spec`` in a child process; its result plus peak RSS (MB)."""
    p = subprocess.Popen(
        [sys.executable, __file__, "--child", json.dumps(spec)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    stdout, stderr = p.communicate()
    if p.returncode != 0:
        return {"error": stderr.strip().splitlines()[-1] if stderr.strip() else "failed"}
    return json.loads(stdout.strip().splitlines()[-1])


def child_main(spec_json):
    import resource

    spec = json.loads(spec_json)
    out = run_one(spec)
    peak = max(
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
        resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,  # Rscript
    )
    out["peak_mb"] = peak / 1024.0
    print(json.dumps(out))


# --------------------------------------------------------------------------
def centres_table(n):
    """True RMSE per basis: random knots, farthest-point knots, eigen-truncated.

    Every row fits the same data through the engine, rho by GCV over the
    pencil's grid; ``oracle`` is the best true RMSE over that grid.
    """
    from skrbf._core import _lowrank as lr
    from skrbf._core._fit import normalize
    from skrbf._core._kernel import evaluate_tps, polynomial_powers

    X, y = franke_data(n)
    G, truth = grid()
    norm = normalize(X)
    Xn, Gn = norm.apply(X), norm.apply(G)
    powers = polynomial_powers(2, 1)
    y2, w = y[:, None], np.ones(n)
    print(f"# centre choice at N={n}: {'basis':<26} {'k':>4} {'n_c':>5} "
          f"{'GCV RMSE':>9} {'oracle':>8} {'time s':>7}")  # fmt: skip

    def row(label, idx, k=None):
        t0 = time.perf_counter()
        basis = lr.make_basis(Xn[idx], powers, k)
        pc = lr.pencil(lr.accumulate(lr.RowSource(basis, Xn, y2, w)), basis)
        rhos = lr.rho_grid(pc, 40)[1:]
        pf = lr.path(pc, rhos)
        j = int(np.argmin(lr.gcv_from_path(pf, n)))
        t = time.perf_counter() - t0
        errs = [
            rmse(evaluate_tps(Gn, basis.centers, *lr.spline_coefficients(basis, pf.theta[:, i]),
                              powers), truth)
            for i in range(rhos.size)
        ]  # fmt: skip
        print(f"# {'':>14} {label:<26} {basis.n_basis:4d} {len(idx):5d} "
              f"{errs[j]:9.5f} {min(errs):8.5f} {t:7.2f}", flush=True)  # fmt: skip

    for k in (100, 200, 400):
        row("random knots", np.sort(np.random.RandomState(1).choice(n, k, replace=False)))
        row("farthest-point knots", lr.select_centers(Xn, k, np.random.RandomState(1)))
    for k in (50, 100, 150):
        for mult in (2, 4, 8):
            cand = lr.select_centers(Xn, mult * k, np.random.RandomState(1))
            row(f"eigen-truncated, {mult}k cand.", cand, k)


def candidates_table(n, ks, mults, n_seeds, min_candidates=None):
    """True RMSE and CPU time of the eigen-truncated basis by candidates per basis function.

    For each data seed, ``k`` and ``c``: the estimator's own basis
    (:func:`skrbf._lowrank_fit.prepare_lowrank`, ``random_state=0``) with
    ``CANDIDATES_PER_BASIS = c`` (the floor ``min(4 k, MIN_CANDIDATES)`` applies;
    ``min_candidates`` replaces ``MIN_CANDIDATES``), rho by
    GCV over the pencil's default grid, BLAS on one thread; ``cpu`` is the
    CPU time of centres + basis + factor + path. Then the mean and the worst
    RMSE over the seeds.
    """
    from threadpoolctl import threadpool_limits

    from skrbf import _lowrank_fit as lf
    from skrbf._core import _lowrank as lr
    from skrbf._core._kernel import evaluate_tps

    G, truth = grid()
    default, default_min = lf.CANDIDATES_PER_BASIS, lf.MIN_CANDIDATES
    if min_candidates is not None:
        lf.MIN_CANDIDATES = min_candidates
    res = {}
    print(f"# candidates per basis function at N={n}, {n_seeds} data seed(s), "
          f"floor min(4k, {lf.MIN_CANDIDATES})")  # fmt: skip
    print(f"# {'seed':>4} {'k':>4} {'c':>4} {'n_c':>5} {'true RMSE':>10} {'cpu s':>7}")
    try:
        for seed in range(n_seeds):
            X, y = franke_data(n, seed)
            for k in ks:
                for c in mults:
                    lf.CANDIDATES_PER_BASIS = c
                    c0 = time.process_time()
                    with threadpool_limits(1):
                        prob = lf.prepare_lowrank(
                            X, y[:, None], np.ones(n), degree=1, n_basis=k, centers=None,
                            random_state=0, hold=False,
                        )  # fmt: skip
                        rhos = lr.rho_grid(prob.pencil, 30)[1:]
                        pf = lr.path(prob.pencil, rhos)
                        j = int(np.argmin(lr.gcv_from_path(pf, n)))
                    cpu = time.process_time() - c0
                    lam, a = lr.spline_coefficients(prob.basis, pf.theta[:, j])
                    pred = evaluate_tps(prob.norm.apply(G), prob.basis.centers, lam, a, prob.powers)
                    e = rmse(pred, truth)
                    res.setdefault((k, c), []).append((e, cpu))
                    n_c = prob.basis.centers.shape[0]
                    print(f"# {seed:4d} {k:4d} {c:4g} {n_c:5d} {e:10.5f} {cpu:7.2f}", flush=True)
    finally:
        lf.CANDIDATES_PER_BASIS, lf.MIN_CANDIDATES = default, default_min
    print(f"# {'k':>4} {'c':>4} {'mean RMSE':>10} {'worst':>8} {'mean cpu s':>10}")
    for (k, c), v in sorted(res.items()):
        v = np.array(v)
        print(f"# {k:4d} {c:4g} {v[:, 0].mean():10.5f} {v[:, 0].max():8.5f} {v[:, 1].mean():10.2f}")


def row_cost(k=150, n_c=300):
    """CPU seconds per 1e6 rows of each step of the design and the data factor (one core).

    The steps of :func:`skrbf._core._lowrank.design_rows` on one cache block
    (squared distances, clamp, logarithms, product, projection onto the
    ``k - m`` eigen-directions) and, per chunk of :func:`chunk_rows` rows,
    the QR update (``tpqrt``) against the Gram update (``syrk``).
    """
    from scipy.linalg import blas, lapack
    from scipy.spatial.distance import cdist
    from threadpoolctl import threadpool_limits

    from skrbf._core import _lowrank as lr

    rng = np.random.RandomState(0)
    b = lr._BLOCK_BYTES // (8 * n_c)
    X, C = rng.uniform(-1, 1, (b, 2)), rng.uniform(-1, 1, (n_c, 2))
    M, out = rng.normal(size=(n_c, k - 3)), np.empty((b, k - 3))
    d2, lg = np.empty((b, n_c)), np.empty((b, n_c))
    rows = int(lr.DEFAULT_CHUNK_BYTES // (8 * (n_c + 2 * (k + 1))))
    B0 = np.asfortranarray(rng.normal(size=(rows, k + 1)))
    A0 = np.asfortranarray(np.triu(rng.normal(size=(k + 1, k + 1))))

    def qr():
        lapack.dtpqrt(0, 32, A0.copy(order="F"), B0.copy(order="F"), overwrite_a=1, overwrite_b=1)

    def gram():
        blas.dsyrk(1.0, B0, beta=1.0, c=A0.copy(order="F"), trans=1, overwrite_c=1)

    steps = [
        ("squared distances", b, lambda: cdist(X, C, "sqeuclidean", out=d2)),
        ("clamp", b, lambda: np.maximum(d2, 1e-300, out=d2)),
        ("logarithms", b, lambda: np.log(d2, out=lg)),
        ("product", b, lambda: np.multiply(lg, d2, out=lg)),
        ("projection (GEMM)", b, lambda: np.matmul(lg, M, out=out)),
        ("QR update (tpqrt)", rows, qr),
        ("Gram update (syrk)", rows, gram),
    ]
    print(f"# CPU seconds per 1e6 rows, one core, k={k}, n_c={n_c}")
    with threadpool_limits(1):
        for label, n, fn in steps:
            rep = max(3, int(2e5 // n))
            c0 = time.process_time()
            for _ in range(rep):
                fn()
            per_row = (time.process_time() - c0) / (rep * n)
            print(f"# {label:<20} {per_row * 1e6:6.2f}", flush=True)


def factor_table(n, k):
    """CPU seconds of the data factor at N: QR updates against the Gram path.

    The same rows (Franke data, ``k`` basis functions from 5000 rows, the
    design streamed, not held), :func:`skrbf._core._lowrank.accumulate` with
    ``method="qr"`` and ``"auto"`` (the Gram when accurate), twice each, and
    the largest relative difference of the two factors' fits on the grid.
    """
    from skrbf import _lowrank_fit as lf
    from skrbf._core import _lowrank as lr
    from skrbf._core._kernel import evaluate_tps

    X, y = franke_data(n)
    G, _ = grid()
    prob = lf.prepare_lowrank(
        X[:5000], y[:5000, None], np.ones(5000), degree=1, n_basis=k, centers=None,
        random_state=0, hold=False,
    )  # fmt: skip
    src = lr.RowSource(prob.basis, prob.norm.apply(X), y[:, None], np.ones(n))
    print(f"# data factor at N={n}, k={k}: CPU s (all threads)")
    fits = {}
    for _ in range(2):
        for method in ("qr", "auto"):
            c0 = time.process_time()
            fac = lr.accumulate(src, method=method)
            print(f"# {method:>5} {time.process_time() - c0:7.2f}", flush=True)
            pc = lr.pencil(fac, prob.basis)
            pf = lr.path(pc, lr.rho_grid(pc, 30)[1:])
            j = int(np.argmin(lr.gcv_from_path(pf, n)))
            lam, a = lr.spline_coefficients(prob.basis, pf.theta[:, j])
            fits[method] = evaluate_tps(prob.norm.apply(G), prob.basis.centers, lam, a, prob.powers)
    diff = np.abs(fits["auto"] - fits["qr"]).max() / np.abs(fits["qr"]).max()
    print(f"# max rel difference of the GCV fits on the grid: {diff:.1e}")


def parts_table(n, k):
    """CPU seconds of each step of one rank-reduced GCV fit at N, BLAS and chunks on one thread.

    Centres and basis, the design, the data factor (Gram), pencil and
    path, the row pass (fit and hat diagonal at every row for the 30 rhos,
    exact LOO, the no-information error; made for ``cv_results_`` only up to
    ``ROW_PASS_MAX`` samples with GCV), the k-check (computed when
    ``k_check_`` is first read); then the whole
    ``ThinPlateSplineCV(n_basis=k, criterion="gcv").fit`` (threads allowed).
    """
    from scipy.linalg import blas
    from threadpoolctl import threadpool_limits

    from skrbf import ThinPlateSplineCV
    from skrbf import _lowrank_fit as lf
    from skrbf._core import _lowrank as lr
    from skrbf._core._bootstrap import no_information_error
    from skrbf._core._fit import normalize, unique_rows
    from skrbf._core._kernel import evaluate_tps

    X, y = franke_data(n)
    y2, w = y[:, None], np.ones(n)

    def timed(label, fn, rep=5):
        # the median of rep runs (a shared machine: single runs are erratic)
        times = []
        for _ in range(rep):
            c0 = time.process_time()
            out = fn()
            times.append(time.process_time() - c0)
        print(f"# {label:<34} {np.median(times):7.3f}", flush=True)
        return out

    print(f"# steps of a GCV fit at N={n}, k={k}: CPU s (median of 5), one thread")
    with threadpool_limits(1):
        norm = normalize(X)
        basis, powers, C = timed("centres and basis", lambda: lf.lowrank_basis(
            lambda idx: X if idx is None else X[idx], n, 2, norm, degree=1, n_basis=k,
            centers=None, random_state=0))  # fmt: skip
        Xn = norm.apply(X)
        # one thread: default_n_threads() follows the BLAS limit
        src = timed("design", lambda: lr.RowSource(basis, Xn, y2, w, hold=True))
        fac = timed("data factor (Gram) from it", lambda: lr.accumulate(src, n_threads=1))
        pc = timed("pencil", lambda: lr.pencil(fac, basis))
        rhos = lr.rho_grid(pc, 30)
        pf = timed("path (30 rhos)", lambda: lr.path(pc, rhos))
        g = unique_rows(X)[1]
        fitted, _ = lr.row_path(src, pc, pf, n_threads=1)
        in_fit = "" if n <= lf.ROW_PASS_MAX else " (not in a GCV fit)"
        timed(f"row pass{in_fit}", lambda: lr.path_criteria(src, pc, pf, rhos, "absolute", g,
                                                          n_threads=1))  # fmt: skip
        timed("  of which no-information error", lambda: no_information_error(
            "absolute", y2, np.transpose(fitted, (0, 2, 1))))  # fmt: skip
        prob = lf.LowRankProblem(basis, src, pc, norm, powers, C, k, fac)
        timed("k-check (on first read)", lambda: lf.k_check(prob, pf, 6, 0))
        G, _ = grid()
        lam, a = lr.spline_coefficients(basis, pf.theta[:, 6])
        Gn = norm.apply(G)
        timed(
            "prediction (100 x 100 grid)", lambda: evaluate_tps(Gn, basis.centers, lam, a, powers)
        )
        # the floor: what no implementation of this basis avoids, in numpy
        n_c, r = basis.centers.shape[0], basis.M.shape[1]
        d2 = np.random.default_rng(0).uniform(0.01, 4.0, (n + G.shape[0]) * n_c)
        print(f"# floor: {n + G.shape[0]} rows x {n_c} candidates = {d2.size} kernel values")
        timed("  their logarithms (np.log)", lambda: np.log(d2, out=np.empty_like(d2)))
        d2f = d2[: n * n_c]
        timed(f"  of which the fit's {n} rows", lambda: np.log(d2f, out=np.empty_like(d2f)))
        Phi, Mh = d2f.reshape(n, n_c), basis.M
        timed(f"  projection onto {r} functions", lambda: Phi @ Mh)
        Zd = np.asfortranarray(src.Z)  # as the accumulator holds its chunks
        timed("  Gram of the design (syrk)", lambda: blas.dsyrk(1.0, Zd, trans=1))
    ThinPlateSplineCV(n_basis=k, criterion="gcv", random_state=0).fit(X[:2000], y[:2000])
    timed("whole fit (threads allowed)", lambda: ThinPlateSplineCV(
        n_basis=k, criterion="gcv", random_state=0).fit(X, y))  # fmt: skip
    cv = ThinPlateSplineCV(n_basis=k, criterion="gcv", random_state=0).fit(X, y)
    timed("prediction (threads allowed)", lambda: cv.predict(G))
    print(f"# load average at end: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")


def _verde_engine():
    """verde's engine for the Jacobian and prediction: numba when installed."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return "numpy (numba not installed)"
    return "numba"


def verde_parts_table(n, k, repeats):
    """Where verde's ``Spline.fit`` spends its time, alternating with skrbf's fit.

    verde 200 forces at random data points (as ``--versus``), damping 0.03;
    ``repeats`` rounds (after one warm-up round) of: the whole
    ``Spline.fit``, then its two steps separately (``Spline.jacobian``: the
    ``N x 200`` Green's functions, with verde's numba engine when numba is
    installed, else its numpy one; and ``verde.base.least_squares``: a
    ``StandardScaler`` and scikit-learn's ``Ridge``, whose Cholesky solver
    forms the ``200 x 200`` normal equations), then skrbf's
    ``ThinPlateSplineCV(n_basis=k)`` GCV and REML fits, each after an
    untimed pause of ``PAUSE`` seconds. CPU seconds of all threads and wall
    seconds, medians and minima.
    """
    import warnings

    import verde as vd
    from verde.base.least_squares import least_squares

    from skrbf import ThinPlateSplineCV

    X, y = franke_data(n)
    rng = np.random.RandomState(SEED)
    f = X[rng.choice(n, 200, replace=False)]
    forces = (f[:, 0], f[:, 1])
    coords = (X[:, 0], X[:, 1])
    engine = _verde_engine().split()[0]
    warnings.simplefilter("ignore", FutureWarning)
    ref = vd.Spline(damping=0.03, force_coords=forces)
    jobs = [
        ("verde Spline.fit (whole)", lambda: vd.Spline(damping=0.03, force_coords=forces).fit(
            coords, y)),
        (f"  jacobian ({engine} engine)", lambda: ref.jacobian(coords, forces)),
        ("  least_squares (scaler + Ridge)", None),
        (f"skrbf n_basis={k} GCV fit", lambda: ThinPlateSplineCV(
            n_basis=k, criterion="gcv", random_state=SEED).fit(X, y)),
        (f"skrbf n_basis={k} REML fit", lambda: ThinPlateSplineCV(
            n_basis=k, criterion="reml", random_state=SEED).fit(X, y)),
    ]  # fmt: skip
    print(f"# N={n}: verde {vd.__version__} Spline(damping=0.03), 200 forces, {engine} engine,")
    print(f"#   against skrbf ThinPlateSplineCV(n_basis={k}); {repeats} rounds alternating")
    print(f"# load average at start: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    runs = {name: [] for name, _ in jobs}
    for r in range(repeats + 1):
        jac = None
        for name, fn in jobs:
            if fn is None:  # the least squares on a fresh copy of the jacobian
                J = jac.copy()

                def fn(J=J):
                    return least_squares(J, y, None, 0.03)

            time.sleep(PAUSE)  # the previous step's BLAS threads go idle (not timed)
            t0, c0 = time.perf_counter(), time.process_time()
            out = fn()
            t1, c1 = time.perf_counter(), time.process_time()
            if name.startswith("  jacobian"):
                jac = out
            if r:  # the first round warms up
                runs[name].append((c1 - c0, t1 - t0))
    print(f"{'step':<36} {'med cpu':>8} {'min cpu':>8} {'med s':>7} {'min s':>7}")
    for name, vals in runs.items():
        v = np.array(vals)
        print(f"{name:<36} {np.median(v[:, 0]):8.3f} {v[:, 0].min():8.3f} "
              f"{np.median(v[:, 1]):7.3f} {v[:, 1].min():7.3f}")  # fmt: skip
    print(f"# load average at end: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")


def bins_table(n, ks, bins_list, criteria, n_seeds=3):
    """True RMSE and CPU time of the discretized fit against the bins (one process).

    For each ``k`` the rows ``discretize=None`` (every row in the design)
    and each ``b`` of ``bins_list``; the fit with rho chosen by each
    criterion, for ``random_state`` 0 .. ``n_seeds - 1`` (the centres
    differ between seeds, and so does the error: the mean and the range
    over the seeds separate the binning from the choice of centres); timed
    warm (one fit before).
    """
    from skrbf import ThinPlateSplineCV

    G, truth = grid()
    X, y = franke_data(n)
    ThinPlateSplineCV(criterion="gcv", n_basis=60, discretize=50).fit(X[:5000], y[:5000])
    print(f"# load average: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    print(
        f"# Franke + N(0, {NOISE}^2), N={n}; true RMSE on a 100 x 100 grid: mean "
        f"[min, max] over random_state 0..{n_seeds - 1}; cpu s: mean of the fits"
    )
    head = " ".join(f"{c.upper() + ' RMSE mean [min, max]':>31} {'cpu s':>6}" for c in criteria)
    print(f"{'k':>5} {'bins':>6} {'cells':>7} {head}")
    for k in ks:
        for b in [None, *bins_list]:
            cells, parts = "-", []
            for c in criteria:
                errs, cpus = [], []
                for seed in range(n_seeds):
                    c0 = time.process_time()
                    cv = ThinPlateSplineCV(
                        n_basis=k, criterion=c, random_state=seed, discretize=b
                    ).fit(X, y)
                    cpus.append(time.process_time() - c0)
                    errs.append(rmse(cv.predict(G), truth))
                    cells = getattr(cv, "n_cells_", "-")
                parts.append(
                    f"{np.mean(errs):13.5f} [{min(errs):.5f}, {max(errs):.5f}] {np.mean(cpus):6.2f}"
                )
            print(f"{k:>5} {b!s:>6} {cells!s:>7} " + " ".join(parts), flush=True)
    print(f"# load average at end: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")


def _peer_model(kind, X, y, param, forces=None):
    """A peer fitted at its oracle parameter: an object with ``predict(G)``."""
    if kind == "scipy":
        from scipy.interpolate import RBFInterpolator

        f = RBFInterpolator(X, y, kernel="thin_plate_spline", neighbors=50, smoothing=param)
        return _Predictor(f)
    import warnings

    import verde as vd

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        return _VerdePredictor(
            vd.Spline(damping=param, force_coords=forces).fit((X[:, 0], X[:, 1]), y)
        )


def _verde_cv_model(X, y, forces):
    """verde's ``SplineCV`` on ``VERDE_DAMPINGS`` (its 5-fold CV chooses the damping)."""
    import warnings

    import verde as vd

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        sp = vd.SplineCV(dampings=VERDE_DAMPINGS, force_coords=forces)
        return _VerdePredictor(sp.fit((X[:, 0], X[:, 1]), y))


class _Predictor:
    def __init__(self, f):
        self.f = f

    def predict(self, G):
        return self.f(G)


class _VerdePredictor:
    def __init__(self, sp):
        self.sp = sp

    def predict(self, G):
        return self.sp.predict((G[:, 0], G[:, 1]))


def _peer_fit(kind, X, y, G, param, forces=None):
    """One fit + grid prediction of a peer at its oracle parameter."""
    return _peer_model(kind, X, y, param, forces).predict(G)


def _print_ratios_against(runs, ref_name, digits, minima):
    """One line per skrbf row: ``ref_name``'s medians over the row's (fit, fit + predict).

    ``runs[name]`` holds rows of (fit cpu, fit wall, fit + predict cpu,
    fit + predict wall); nothing is printed when ``ref_name`` did not run.
    With ``minima`` the CPU ratio of the minima is given too.
    """
    if not runs.get(ref_name):
        return
    ref = np.array(runs[ref_name])
    for name, vals in runs.items():
        if not name.startswith("skrbf"):
            continue
        v = np.array(vals)
        parts = []
        for what, c, w in (("fit", 0, 1), ("fit + predict", 2, 3)):
            cpu = f"{what} {np.median(ref[:, c]) / np.median(v[:, c]):.{digits}f}x cpu"
            if minima:
                cpu += f" ({ref[:, c].min() / v[:, c].min():.{digits}f}x by minima)"
            parts.append(f"{cpu}, {np.median(ref[:, w]) / np.median(v[:, w]):.{digits}f}x wall")
        print(f"# {name} against {ref_name} (medians): " + "; ".join(parts))


def versus_table(n, peer, k, bins, criteria, repeats, states=0, cv_repeats=3, data_seeds=0):
    """skrbf against scipy or verde in ONE process, runs alternating.

    The peer's parameter is chosen with the truth first (not timed); then
    ``repeats`` rounds of [peer, skrbf per criterion] (and, for verde, its
    ``SplineCV`` in the first ``cv_repeats`` rounds: it makes 36 fits, and
    its ``Spline`` again with BLAS on one thread, ``ONE_THREAD_LABEL``),
    each run after an untimed pause of ``PAUSE`` seconds. Each run is timed
    twice over: the issue's protocol, ``fit`` start to a fitted
    model with rho chosen (for the peer at its oracle parameter, known to it
    in advance; ``SplineCV`` chooses verde's damping from the data), and
    then the prediction on the 100 x 100 grid, so that fit + predict is the
    sum of the two (CPU seconds of all threads, and wall). The minima and
    medians over the rounds and the peer's time over skrbf's (the speed-up)
    are printed at the end; with ``states``, then the true RMSE over that
    many ``random_state`` (:func:`_versus_states`), and with ``data_seeds``
    over that many data sets times ``states`` (:func:`_versus_data_seeds`).
    """
    from skrbf import ThinPlateSplineCV

    G, truth = grid()
    X, y = franke_data(n)
    forces = None
    if peer == "scipy":
        params = [1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0]
    else:
        rng = np.random.RandomState(SEED)
        f = X[rng.choice(n, 200, replace=False)]
        forces = (f[:, 0], f[:, 1])
        params = VERDE_DAMPINGS
    errs = [rmse(_peer_fit(peer, X, y, G, p, forces), truth) for p in params]
    best = params[int(np.argmin(errs))]
    label = {"scipy": "scipy RBF neighbors=50", "verde": "verde Spline 200 forces"}[peer]
    # warm-up of skrbf on other data (imports, threads), as the peer's search warmed it
    Xw, yw = franke_data(2000, seed=SEED + 1)
    ThinPlateSplineCV(n_basis=min(k, 100), criterion="gcv", discretize=bins).fit(Xw, yw)

    def skrbf(c):
        return ThinPlateSplineCV(n_basis=k, criterion=c, random_state=SEED, discretize=bins).fit(
            X, y
        )

    jobs = [(label, lambda: _peer_model(peer, X, y, best, forces), repeats)]
    if peer == "verde":
        from threadpoolctl import threadpool_limits

        def one_thread():
            with threadpool_limits(1):
                return _peer_model(peer, X, y, best, forces)

        jobs.append((ONE_THREAD_LABEL, one_thread, repeats))
    if peer == "verde" and cv_repeats:
        jobs.append(("verde SplineCV 200 forces", lambda: _verde_cv_model(X, y, forces),
                     min(cv_repeats, repeats)))  # fmt: skip
    jobs += [(f"skrbf {c.upper()}", lambda c=c: skrbf(c), repeats) for c in criteria]
    runs = {name: [] for name, _, _ in jobs}
    print(f"# N={n}: {label} at its oracle parameter {best:g} (chosen with the truth, so known")
    print("#   to it in advance) vs")
    print(f"#   skrbf ThinPlateSplineCV(n_basis={k}, discretize={bins}), rho by the criterion")
    if peer == "verde":
        print(f"#   ({ONE_THREAD_LABEL}: the same fit inside threadpool_limits(1))")
    if peer == "verde" and cv_repeats:
        print(f"#   (verde SplineCV: damping by its 5-fold CV over {len(VERDE_DAMPINGS)} values,"
              f" in the first {min(cv_repeats, repeats)} rounds)")  # fmt: skip
    print("# each run, in this one process, alternating: fit (start to fitted model with rho")
    print("#   chosen), then prediction on the 100 x 100 grid; cpu s = all threads;")
    print(f"#   {PAUSE} s untimed pause before each run (BLAS threads spinning after the")
    print("#   previous run would be charged to this one)")
    if peer == "verde":
        print(f"#   verde's engine: {_verde_engine()}")
    print(f"# load average at start: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    for r in range(repeats):
        line = []
        for name, fit, rounds in jobs:
            if r >= rounds:
                continue
            time.sleep(PAUSE)  # the previous run's BLAS threads go idle (not timed)
            t0, c0 = time.perf_counter(), time.process_time()
            model = fit()
            t1, c1 = time.perf_counter(), time.process_time()
            pred = model.predict(G)
            t2, c2 = time.perf_counter(), time.process_time()
            runs[name].append((c1 - c0, t1 - t0, c2 - c0, t2 - t0, rmse(pred, truth)))
            line.append(f"{name}: fit {c1 - c0:.3f} cpu s / {t1 - t0:.3f} s, "
                        f"+predict {c2 - c0:.3f} / {t2 - t0:.3f}")  # fmt: skip
        print(f"# run {r + 1}: " + "; ".join(line) + f"; load {os.getloadavg()[0]:.1f}", flush=True)
    base = np.array(runs[label])
    print(f"# {'':<27} {'-------------- fit (issue protocol) --------------':>50}"
          f"  {'------------------ fit + predict ------------------':>51}")  # fmt: skip
    head = f"{'min cpu':>8} {'med cpu':>8} {'med s':>7} {'x cpu':>6} {'x min':>6} {'x s':>6}"
    print(f"{'method':<29} {head}   {head}  {'true RMSE':>10}")
    for name, vals in runs.items():
        v = np.array(vals)
        cols = []
        for c, w in ((0, 1), (2, 3)):
            med_c, med_w, min_c = np.median(v[:, c]), np.median(v[:, w]), v[:, c].min()
            cols.append(
                f"{min_c:8.3f} {med_c:8.3f} {med_w:7.3f} {np.median(base[:, c]) / med_c:6.2f} "
                f"{base[:, c].min() / min_c:6.2f} {np.median(base[:, w]) / med_w:6.2f}"
            )
        print(f"{name:<29} {cols[0]}   {cols[1]}  {v[0, 4]:10.5f}")
    print(f"# x cpu / x min / x s: {label}'s median CPU / minimum CPU / median wall seconds")
    print("#   over this row's (above 1: this row is faster)")
    _print_ratios_against(runs, ONE_THREAD_LABEL, digits=2, minima=True)
    _print_ratios_against(runs, "verde SplineCV 200 forces", digits=0, minima=False)
    print(f"# load average at end: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    if states:
        _versus_states(peer, X, y, G, truth, k, bins, criteria, params, states)
    if data_seeds and states:
        _versus_data_seeds(peer, n, G, truth, k, bins, criteria, params, states, data_seeds)


def _versus_states(peer, X, y, G, truth, k, bins, criteria, params, states):
    """True RMSE over ``random_state`` 0 .. states-1 (not timed).

    skrbf's centres and the peer's random choices (verde's force locations,
    its damping chosen with the truth for each) change with the seed, and
    so does the error: one seed's RMSE is one draw of it.
    """
    from skrbf import ThinPlateSplineCV

    def spread(errs):
        return f"mean {np.mean(errs):.5f} [{min(errs):.5f}, {max(errs):.5f}]"

    print(f"# true RMSE over random_state 0..{states - 1} (the same data; not timed)")
    if peer == "verde":
        errs = []
        for seed in range(states):
            rng = np.random.RandomState(seed)
            f = X[rng.choice(X.shape[0], 200, replace=False)]
            errs.append(min(rmse(_peer_fit(peer, X, y, G, p, (f[:, 0], f[:, 1])), truth)
                            for p in params))  # fmt: skip
        print(f"#   verde Spline 200 forces (oracle damping per seed): {spread(errs)}")
    for c in criteria:
        errs = [rmse(ThinPlateSplineCV(n_basis=k, criterion=c, random_state=seed,
                                       discretize=bins).fit(X, y).predict(G), truth)
                for seed in range(states)]  # fmt: skip
        print(f"#   skrbf {c.upper()}: {spread(errs)}", flush=True)


def paired_standard_error(diff, data_seeds, states):
    """Per-data-set means of paired differences and the standard error of their mean.

    ``diff`` holds ``data_seeds * states`` differences, data set by data set.
    The states of one data set share its data (their differences are not
    independent), so the standard error is over the ``data_seeds`` means,
    ``std(ddof=1) / sqrt(data_seeds)`` (NaN for one data set), not over all
    pairs.

    Examples
    --------
    >>> import numpy as np
    >>> diff = np.array([1.0, 3.0, 5.0, 7.0])  # two data sets x two states
    >>> means, se = paired_standard_error(diff, 2, 2)
    >>> means.tolist(), float(se)
    ([2.0, 6.0], 2.0)
    """
    per_data = np.asarray(diff, dtype=float).reshape(data_seeds, states).mean(axis=1)
    se = per_data.std(ddof=1) / np.sqrt(data_seeds) if data_seeds > 1 else float("nan")
    return per_data, se


def _versus_data_seeds(peer, n, G, truth, k, bins, criteria, params, states, data_seeds):
    """True RMSE over ``data_seeds`` data sets x ``states`` random_state (not timed).

    :func:`_versus_states` varies skrbf's centres and verde's forces on the
    timed data set only, so its means carry that data set's own luck (the
    noise draw decides which of the two smooths it better). Here the data
    (:func:`franke_data` with seeds 0 .. data_seeds-1) vary too: for each
    data set and seed, verde at its oracle damping (chosen with the truth)
    and skrbf with rho by each criterion; then the means, ranges and the
    mean paired difference skrbf - verde (negative: skrbf more accurate)
    with its standard error over the data sets (the mean over the seeds of
    each data set first: the seeds of one data set are not independent).
    """
    from skrbf import ThinPlateSplineCV

    print(f"# true RMSE over data seeds 0..{data_seeds - 1} x random_state 0..{states - 1}"
          " (not timed)")  # fmt: skip
    errs = {"peer": [], **{c: [] for c in criteria}}
    for d in range(data_seeds):
        X, y = franke_data(n, seed=d)
        for seed in range(states):
            forces = None
            if peer == "verde":
                f = X[np.random.RandomState(seed).choice(X.shape[0], 200, replace=False)]
                forces = (f[:, 0], f[:, 1])
            errs["peer"].append(min(rmse(_peer_fit(peer, X, y, G, p, forces), truth)
                                    for p in params))  # fmt: skip
            for c in criteria:
                model = ThinPlateSplineCV(n_basis=k, criterion=c, random_state=seed,
                                          discretize=bins).fit(X, y)  # fmt: skip
                errs[c].append(rmse(model.predict(G), truth))
        line = "; ".join(f"{c}: {np.mean(v[-states:]):.5f}" for c, v in errs.items())
        print(f"#   data seed {d} (means over the seeds) {line}", flush=True)
    peer_e = np.array(errs.pop("peer"))
    label = {"scipy": "scipy RBF neighbors=50", "verde": "verde Spline 200 forces"}[peer]
    print(f"#   {label} (oracle parameter each): mean {peer_e.mean():.5f} "
          f"[{peer_e.min():.5f}, {peer_e.max():.5f}]")  # fmt: skip
    for c, v in errs.items():
        e = np.array(v)
        diff = e - peer_e
        per_data, se = paired_standard_error(diff, data_seeds, states)
        better = f"{int((diff < 0).sum())} of {diff.size} pairs"
        better_data = f"{int((per_data < 0).sum())} of {data_seeds} data sets"
        print(f"#   skrbf {c.upper()}: mean {e.mean():.5f} [{e.min():.5f}, {e.max():.5f}]; "
              f"paired skrbf - peer {diff.mean():+.5f} (standard error {se:.5f} over the "
              f"{data_seeds} data sets' means), skrbf better in {better}, "
              f"{better_data}")  # fmt: skip


def _mirror_centres(Xs, n_centres, rng):
    """Farthest-point selection with the bounding box's faces as mirrors (a lever tried).

    As :func:`skrbf._core._lowrank.select_centers` on its pool, but a point's
    distance to the chosen set starts at twice its distance to the nearest
    face of the pool's bounding box (its mirror image), so fewer candidates
    fall on the boundary; no random first point.
    """
    n = Xs.shape[0]
    pool = np.sort(rng.choice(n, size=min(n, 8 * n_centres), replace=False))
    Xp = Xs[pool]
    lo, hi = Xp.min(axis=0), Xp.max(axis=0)
    d2 = (2.0 * np.minimum(Xp - lo, hi - Xp).min(axis=1)) ** 2
    chosen = []
    for _ in range(n_centres):
        i = int(d2.argmax())
        chosen.append(i)
        np.minimum(d2, ((Xp - Xp[i]) ** 2).sum(axis=1), out=d2)
    return np.sort(pool[chosen])


def _lloyd(Xs, idx, iters):
    """``iters`` Lloyd (k-means) steps from the centres ``Xs[idx]`` on the points ``Xs``."""
    from scipy.spatial.distance import cdist

    C = Xs[idx].copy()
    for _ in range(iters):
        a = cdist(Xs, C, "sqeuclidean").argmin(axis=1)
        cnt = np.bincount(a, minlength=C.shape[0])
        hit = cnt > 0
        for j in range(Xs.shape[1]):
            C[hit, j] = np.bincount(a, weights=Xs[:, j], minlength=C.shape[0])[hit] / cnt[hit]
    return C


def levers_table(n, k, states, data_seeds):
    """The levers tried on the ``--versus verde`` fit: true RMSE and CPU time (not timed vs verde).

    On the benchmark's data set (seed 0), over ``random_state`` 0 ..
    states-1, ``ThinPlateSplineCV(n_basis=k', criterion="gcv")`` with the
    candidates' floor ``MIN_CANDIDATES`` set to m (module constant patched),
    for several (k', m): mean and range of the true RMSE and the median CPU
    seconds of the fit (default threads). Then the RMSE at the oracle rho
    (the best of 41 rhos around GCV's, chosen with the truth) against GCV's
    and GCV with ``refine=True``. Then other candidate sets of 200 passed as
    ``centers`` (truncated to ``n_basis=k``): random rows, Halton points, a
    cell-centred lattice, k-means centroids, the current farthest-point rows
    with Lloyd steps on their pool, and the mirrored farthest-point choice
    (:func:`_mirror_centres`), this last and the current choice also over
    ``data_seeds`` data sets x ``states`` seeds.
    """
    from scipy.cluster.vq import kmeans2
    from scipy.stats import qmc

    from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
    from skrbf import _lowrank_fit as lf
    from skrbf._core import _lowrank as lr
    from skrbf._core._fit import normalize, unique_rows

    G, truth = grid()
    X, y = franke_data(n)

    def spread(errs):
        return f"mean {np.mean(errs):.5f} [{min(errs):.5f}, {max(errs):.5f}]"

    print(f"# levers at N={n} (data seed {SEED}), rho by GCV, random_state 0..{states - 1}")
    print(f"# load average at start: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    default = lf.MIN_CANDIDATES
    try:
        for kk, m in ((k, 160), (k, 200), (k, 250), (k, 300), (60, 200), (90, 200),
                      (100, 200), (120, 200)):  # fmt: skip
            lf.MIN_CANDIDATES = m
            errs, cpus = [], []
            for s in range(states):
                c0 = time.process_time()
                model = ThinPlateSplineCV(n_basis=kk, criterion="gcv", random_state=s).fit(X, y)
                cpus.append(time.process_time() - c0)
                errs.append(rmse(model.predict(G), truth))
            print(f"#   n_basis={kk:<4d} {lf.n_candidates(kk):4d} candidates: {spread(errs)}, "
                  f"fit {np.median(cpus):.3f} CPU s (median)", flush=True)  # fmt: skip
    finally:
        lf.MIN_CANDIDATES = default
    gcv, ref, orc = [], [], []
    for s in range(states):
        cv = ThinPlateSplineCV(n_basis=k, criterion="gcv", random_state=s).fit(X, y)
        cvr = ThinPlateSplineCV(n_basis=k, criterion="gcv", random_state=s, refine=True)
        gcv.append(rmse(cv.predict(G), truth))
        ref.append(rmse(cvr.fit(X, y).predict(G), truth))
        orc.append(min(rmse(ThinPlateSplineRegressor(n_basis=k, rho=r, random_state=s)
                            .fit(X, y).predict(G), truth)
                       for r in np.geomspace(cv.rho_ / 30, cv.rho_ * 30, 41)))  # fmt: skip
    print(f"#   n_basis={k}: GCV {spread(gcv)}; refine=True {spread(ref)}; "
          f"oracle rho {spread(orc)}", flush=True)  # fmt: skip

    def pool(s, Xd_all):
        rng = np.random.RandomState(s)
        Xd = unique_rows(Xd_all[np.sort(rng.choice(Xd_all.shape[0], 1600, replace=False))])[0]
        nm = normalize(Xd)
        return Xd, nm, nm.apply(Xd), rng

    def fps(s, Xa):
        Xd, _, Xs, rng = pool(s, Xa)
        return Xd[lr.select_centers(Xs, 200, rng)]

    def lloyd(it):
        def make(s, Xa):
            _, nm, Xs, rng = pool(s, Xa)
            C = _lloyd(Xs, lr.select_centers(Xs, 200, rng), it)
            return C * nm.scale + nm.shift

        return make

    def mirror(s, Xa):
        rng = np.random.RandomState(s)
        Xs = normalize(Xa).apply(Xa)
        return Xa[_mirror_centres(Xs, 200, rng)]

    g = (np.arange(14) + 0.5) / 14
    lattice = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    sets = [
        ("farthest-point rows (current)", fps),
        ("random rows", lambda s, Xa: Xa[np.random.RandomState(s).choice(Xa.shape[0], 200,
                                                                          replace=False)]),
        ("Halton points", lambda s, Xa: qmc.Halton(2, seed=s).random(200)),
        ("cell-centred 14 x 14 lattice", lambda s, Xa: lattice),
        ("k-means centroids (10 steps, all data)",
         lambda s, Xa: kmeans2(Xa, 200, seed=s, minit="++", iter=10)[0]),
        ("farthest-point + 1 Lloyd step on the pool", lloyd(1)),
        ("farthest-point + 4 Lloyd steps on the pool", lloyd(4)),
        ("farthest-point, box faces as mirrors", mirror),
    ]  # fmt: skip
    print(f"# candidate sets of 200 as centers=, n_basis={k}, GCV, random_state 0..{states - 1}")
    for name, make in sets:
        errs = [rmse(ThinPlateSplineCV(n_basis=k, criterion="gcv", random_state=s,
                                       centers=make(s, X)).fit(X, y).predict(G), truth)
                for s in range(states)]  # fmt: skip
        print(f"#   {name:<44} {spread(errs)}", flush=True)
    if data_seeds:
        print(f"# the same over data seeds 0..{data_seeds - 1} x random_state 0..{states - 1}")
        for name, make in (sets[0], sets[-1]):
            errs = []
            for d in range(data_seeds):
                Xd, yd = franke_data(n, seed=d)
                errs += [rmse(ThinPlateSplineCV(n_basis=k, criterion="gcv", random_state=s,
                                                centers=make(s, Xd)).fit(Xd, yd).predict(G),
                              truth) for s in range(states)]  # fmt: skip
            print(f"#   {name:<44} {spread(errs)}", flush=True)
    print(f"# load average at end: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--quick", action="store_true", help="N = 1e4 and 1e5 only")
    parser.add_argument("--criteria", nargs="+", default=["gcv", "reml"])
    parser.add_argument("--exact-n", type=int, default=5000)
    parser.add_argument("--gam-max", type=int, default=10_000)
    parser.add_argument("--verde-max", type=int, default=100_000)
    parser.add_argument("--no-peers", action="store_true")
    parser.add_argument("--no-mgcv", action="store_true", help="leave out the mgcv rows")
    parser.add_argument(
        "--verde-forces", type=int, nargs="+", default=[200, 400], help="verde force counts"
    )
    parser.add_argument(
        "--verde-cv-max", type=int, default=10_000, help="largest N for verde's SplineCV rows"
    )
    parser.add_argument(
        "--extra-ks", type=int, nargs="*", default=[], help="more skrbf rows with these n_basis"
    )
    parser.add_argument(
        "--centres", type=int, metavar="N", help="only the centre-choice table at N"
    )
    parser.add_argument(
        "--candidates", type=int, metavar="N", help="only the candidates-per-basis table at N"
    )
    parser.add_argument("--ks", type=int, nargs="+", default=[100, 120, 150])
    parser.add_argument("--mults", type=float, nargs="+", default=[2, 3, 4])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument(
        "--min-candidates", type=int, help="the candidates' floor for --candidates (default 200)"
    )
    parser.add_argument(
        "--row-cost", action="store_true", help="only the per-row cost of each step (one core)"
    )
    parser.add_argument(
        "--factor", type=int, metavar="N", help="only the data factor's CPU time, QR vs Gram"
    )
    parser.add_argument(
        "--parts", type=int, metavar="N", help="only the CPU time of each step of a GCV fit"
    )
    parser.add_argument(
        "--discretize",
        nargs="*",
        default=[],
        help="more skrbf rows with discretize= these (ints or 'auto'), recommended k",
    )
    parser.add_argument(
        "--bins", type=int, metavar="N", help="only the RMSE-against-bins table at N (--ks)"
    )
    parser.add_argument(
        "--bins-list", type=int, nargs="+", default=[25, 50, 75, 100, 150, 200, 300]
    )
    parser.add_argument(
        "--versus",
        nargs=2,
        metavar=("PEER", "N"),
        help="only skrbf against scipy or verde at N in one process, runs alternating",
    )
    parser.add_argument("--versus-k", type=int, help="n_basis of --versus (default: the rule)")
    parser.add_argument(
        "--versus-bins", default="auto", help="discretize of --versus ('none' for the rows)"
    )
    parser.add_argument("--repeats", type=int, default=5, help="rounds of --versus")
    parser.add_argument(
        "--versus-states", type=int, default=0,
        help="then the true RMSE over this many random_state (centres, verde's forces)",
    )  # fmt: skip
    parser.add_argument(
        "--versus-data-seeds", type=int, default=0,
        help="then the true RMSE over this many data sets x --versus-states seeds",
    )  # fmt: skip
    parser.add_argument(
        "--versus-cv-repeats", type=int, default=3,
        help="rounds of --versus with verde's SplineCV (36 fits each; 0: none)",
    )  # fmt: skip
    parser.add_argument("--parts-k", type=int, help="n_basis of --parts (default: the rule)")
    parser.add_argument(
        "--verde-parts", type=int, metavar="N",
        help="only verde's Spline.fit steps at N against skrbf's fit (--versus-k, --repeats)",
    )  # fmt: skip
    parser.add_argument(
        "--levers", type=int, metavar="N",
        help="only the levers tried on the --versus fit at N (--versus-k, --versus-states, "
        "--versus-data-seeds)",
    )  # fmt: skip
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        child_main(args.child)
        return
    if args.bins:
        print(f"# {' '.join([os.path.basename(sys.executable), *sys.argv])}")
        bins_table(args.bins, args.ks, args.bins_list, args.criteria, args.seeds)
        return
    if args.versus:
        peer, n = args.versus[0], int(args.versus[1])
        vb = args.versus_bins
        vb = None if vb == "none" else (vb if vb == "auto" else int(vb))
        print(f"# {' '.join([os.path.basename(sys.executable), *sys.argv])}")
        versus_table(n, peer, args.versus_k or recommended_k(n), vb, args.criteria, args.repeats,
                     args.versus_states, args.versus_cv_repeats,
                     args.versus_data_seeds)  # fmt: skip
        return
    if args.levers:
        print(f"# {' '.join([os.path.basename(sys.executable), *sys.argv])}")
        levers_table(args.levers, args.versus_k or recommended_k(args.levers),
                     args.versus_states or 6, args.versus_data_seeds)  # fmt: skip
        return
    if args.verde_parts:
        print(f"# {' '.join([os.path.basename(sys.executable), *sys.argv])}")
        verde_parts_table(args.verde_parts, args.versus_k or recommended_k(args.verde_parts),
                          args.repeats)  # fmt: skip
        return
    if args.parts:
        print(f"# {' '.join([os.path.basename(sys.executable), *sys.argv])}")
        print(f"# load average: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
        parts_table(args.parts, args.parts_k or recommended_k(args.parts))
        return
    if args.factor:
        print(f"# {' '.join([os.path.basename(sys.executable), *sys.argv])}")
        print(f"# load average: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
        factor_table(args.factor, recommended_k(args.factor))
        return
    if args.row_cost:
        print(f"# {' '.join([os.path.basename(sys.executable), *sys.argv])}")
        print(f"# load average: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
        row_cost()
        return
    if args.centres:
        print(f"# {' '.join([os.path.basename(sys.executable), *sys.argv])}")
        centres_table(args.centres)
        return
    if args.candidates:
        print(f"# {' '.join([os.path.basename(sys.executable), *sys.argv])}")
        candidates_table(args.candidates, args.ks, args.mults, args.seeds, args.min_candidates)
        return
    sizes = [10_000, 100_000] if args.quick else args.sizes
    from skrbf._tps_cv import CV_CRITERIA

    skipped = [c for c in args.criteria if c not in CV_CRITERIA and c != "reml"]
    criteria = [c for c in args.criteria if c in CV_CRITERIA or c == "reml"]
    have_r = shutil.which("Rscript") is not None
    try:
        import verde  # noqa: F401

        have_verde = True
    except ImportError:
        have_verde = False
    print(f"# {' '.join([os.path.basename(sys.executable), *sys.argv])}")
    print(f"# Franke + N(0, {NOISE}^2), true RMSE on a 100 x 100 grid; cpus={os.cpu_count()}")
    print(f"# load average at start: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    header = (
        f"{'N':>8} {'method':<34} {'time s':>8} {'ratio':>7} {'cpu s':>8} {'cpu ratio':>9} "
        f"{'true RMSE':>10} {'peak MB':>8}  notes"
    )
    rows = []

    def report(n, label, res, base):
        if "error" in res:
            print(f"{n:>8} {label:<34} failed: {res['error']}", flush=True)
            return
        ratio = res["time"] / base[0] if base else 1.0
        cratio = res["cpu"] / base[1] if base else 1.0
        print(
            f"{n:>8} {label:<34} {res['time']:8.2f} {ratio:7.2f} {res['cpu']:8.2f} "
            f"{cratio:9.2f} {res['rmse']:10.5f} {res['peak_mb']:8.0f}  {res.get('info', '')}"
            f"; load {os.getloadavg()[0]:.1f}",
            flush=True,
        )
        rows.append((n, label, res))

    print(header)
    if args.exact_n:
        n = args.exact_n
        k = recommended_k(n)
        low = measure({"kind": "skrbf", "n": n, "k": k, "criterion": "gcv"})
        ex = measure({"kind": "exact", "n": n})
        base = (low["time"], low["cpu"]) if "time" in low else None
        report(n, f"skrbf n_basis={k} GCV", low, base)
        report(n, "skrbf exact ThinPlateSplineCV GCV", ex, base)
        if "rmse" in low and "rmse" in ex:
            print(
                f"# N={n}: rank-reduced/exact true RMSE {low['rmse'] / ex['rmse']:.3f}, "
                f"exact/rank-reduced time {ex['time'] / low['time']:.1f}x"
            )
    for n in sizes:
        k = recommended_k(n)
        base = None
        for crit in criteria:
            res = measure({"kind": "skrbf", "n": n, "k": k, "criterion": crit})
            base = base or ((res["time"], res["cpu"]) if "time" in res else None)
            report(n, f"skrbf n_basis={k} {crit.upper()}", res, base)
        for kx in args.extra_ks:
            res = measure({"kind": "skrbf", "n": n, "k": kx, "criterion": criteria[0]})
            report(n, f"skrbf n_basis={kx} {criteria[0].upper()}", res, base)
        for b in args.discretize:
            b = b if b == "auto" else int(b)
            for crit in criteria:
                res = measure({"kind": "skrbf", "n": n, "k": k, "criterion": crit, "bins": b})
                report(n, f"skrbf k={k} discretize={b} {crit.upper()}", res, base)
        if args.no_peers:
            continue
        res = measure({"kind": "scipy", "n": n, "smoothings": [1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0]})
        report(n, "scipy RBF neighbors=50 (oracle s)", res, base)
        if have_verde and n <= args.verde_max:
            for nf in args.verde_forces:
                res = measure({"kind": "verde", "n": n, "k": nf, "dampings": VERDE_DAMPINGS})
                report(n, f"verde Spline {nf} forces (oracle)", res, base)
            if n <= args.verde_cv_max:
                for nf in args.verde_forces:
                    res = measure({"kind": "verde_cv", "n": n, "k": nf, "dampings": VERDE_DAMPINGS})
                    report(n, f"verde SplineCV {nf} forces", res, base)
        if have_r and not args.no_mgcv:
            res = measure({"kind": "bam", "n": n, "k": 100})
            report(n, "mgcv bam k=100 fREML discrete", res, base)
            if n <= args.gam_max:
                res = measure({"kind": "gam", "n": n, "k": 100})
                report(n, "mgcv gam k=100 REML", res, base)
    if skipped:
        print(f"# criteria not (yet) accepted by ThinPlateSplineCV, skipped: {skipped}")
    if not have_r:
        print("# mgcv: Rscript not found, skipped")
    if not have_verde:
        print("# verde: not installed, skipped")
    print(f"# load average at end: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    print("# ratio = time / time of the first skrbf row of the same N (below 1 is faster);")
    print("# cpu = CPU seconds of the fit (all threads; R: user + system), less load-sensitive")


if __name__ == "__main__":
    main()
