"""A truth-known benchmark of the rho-selection criteria of ThinPlateSplineCV.

For data sets with known truth (the classic test functions of
:func:`skrbf.datasets.classic_function`: Franke's and Renka & Brown's F2-F6
in 2-D, a 1-D curve and the 3-D Franke function; Gaussian, Student-t and
gross-outlier noise as a fraction of the function's range; uniform and
clustered sites; many seeds) every setting of criterion x loss x size
scaling x selection rule chooses rho on ThinPlateSplineCV's default grid.
The score of a choice is the true RMSE of its fit (against the noise-free
function at 2,000 uniform points of the unit cube) divided by the oracle's:
the best true RMSE over a fine grid of 200 rhos (plus the default grid).

One ``ThinPlateSplineCV`` fit per loss and scaling gives every bootstrap
criterion (Eq. 7 ``bootstrap_loo``, ``632``, ``632plus``, ``split_mean``) and
exact ``loo``; one fit with ``criterion="gcv"`` (no bootstrap) gives GCV
and REML (when the estimator offers it; otherwise REML is computed by
:func:`skrbf._core._criteria.reml_criterion` from the same decomposition).
The oracle path and the per-point LOO losses come from one
eigendecomposition of the full data (``skrbf._core._path``).

Selection rules: ``min`` (the grid argmin) and ``1se`` (the largest rho whose
criterion is within one standard error of the minimum, the standard error
``std / sqrt(n)`` of the per-point errors at the minimum: the OOB mean loss
of each point for the bootstrap criteria, the LOO loss for ``loo``).

The spread of the chosen rho over bootstrap seeds is measured on the first
``--spread-datasets`` data sets of each size: the bootstrap fits are redone
with ``--spread-seeds`` random states, and the standard deviation of
``log10(rho)`` of the choice is averaged.

Run::

    python benchmarks/bench_selection.py --quick          # a few minutes
    python benchmarks/bench_selection.py --out sel.jsonl  # the full design
    python benchmarks/bench_selection.py --report sel.jsonl  # tables only

Results are appended one JSON line per data set (``--out``), so a partial
run can be reported.
"""

import argparse
import copy
import itertools
import json
import time
import warnings

import numpy as np

from skrbf import ThinPlateSplineCV
from skrbf._core import _criteria
from skrbf._core._kernel import polynomial_matrix, polynomial_powers, tps_kernel
from skrbf._core._linalg import project_vector
from skrbf._core._path import (
    decompose,
    path_coefficients,
    path_fit_criteria,
    path_polynomial,
    path_predict,
)
from skrbf._core._rho_cv import one_se_index
from skrbf.datasets import classic_function, make_classic

BOOT = ("bootstrap_loo", "632", "632plus", "split_mean")
COLUMN = {
    "bootstrap_loo": "bootstrap_loo_error",
    "632": "error_632",
    "632plus": "error_632plus",
    "split_mean": "split_mean_error",
    "loo": "loo_error",
    "gcv": "gcv",
    "reml": "reml",
}
FUNCTIONS_2D = ("franke", "cliff", "saddle", "gentle", "steep", "sphere")
DIM = {**dict.fromkeys(FUNCTIONS_2D, 2), "wahba_1d": 1, "franke_3d": 3}


def _design(quick, sizes, seeds=20):
    """Data-set descriptions (function, n, noise, kind, sites, seed)."""
    if quick:
        rows = []
        for fn, (kind, lvl), sites, seed in itertools.product(
            ("franke", "cliff", "wahba_1d", "franke_3d"),
            (("gaussian", 0.05), ("student_t", 0.1), ("outliers", 0.05)),
            ("uniform", "clustered"),
            range(4),
        ):
            rows.append((fn, 100, lvl, kind, sites, seed))
        for seed in range(3):
            rows.append(("franke", 500, 0.1, "gaussian", "uniform", seed))
        return rows
    rows = []
    noises = (
        ("gaussian", 0.01),
        ("gaussian", 0.05),
        ("gaussian", 0.2),
        ("student_t", 0.1),
        ("outliers", 0.05),
    )
    core_fns = ("franke", "cliff", "saddle", "wahba_1d", "franke_3d")
    for n in sizes:
        if n <= 100:
            # A core block first (all seeds), then the extended conditions, so
            # that a run cut short holds complete seeds of the core.
            core = list(itertools.product(core_fns, noises[1:], ("uniform",)))
            rest = [
                c
                for c in itertools.product(tuple(DIM), noises, ("uniform", "clustered"))
                if c not in core
            ]
            blocks = [core, rest]
        elif n <= 500:
            blocks = [
                list(
                    itertools.product(
                        ("franke", "cliff", "saddle", "franke_3d"),
                        (noises[1], noises[3], noises[4]),
                        ("uniform",),
                    )
                )
            ]
        else:
            # The N = 500 design, the 2-D functions with every noise kind first
            # (all seeds), then the 3-D Franke function.
            blocks = [
                list(
                    itertools.product(
                        ("franke", "cliff", "saddle"),
                        (noises[1], noises[3], noises[4]),
                        ("uniform",),
                    )
                ),
                list(
                    itertools.product(
                        ("franke_3d",), (noises[1], noises[3], noises[4]), ("uniform",)
                    )
                ),
            ]
        for block in blocks:
            for seed, (fn, (kind, lvl), sites) in itertools.product(range(seeds), block):
                rows.append((fn, n, lvl, kind, sites, seed))
    return rows


def _test_points(d):
    rng = np.random.RandomState(12345)
    return rng.uniform(size=(2000, d))


def _one_se(values, per_point, rhos):
    """Largest rho within one standard error of the minimum (ThinPlateSplineCV's rule)."""
    return one_se_index(values, per_point, rhos, "1se")


def _dataset(desc):
    """The data set ``desc`` names: sites, noisy values, test points, truth, row keys."""
    fn, n, lvl, kind, sites, seed = desc
    X, y = make_classic(fn, n, noise=lvl, noise_kind=kind, sites=sites, random_state=seed)
    d = X.shape[1]
    Xt = _test_points(d)
    ft = classic_function(fn, Xt)
    out = {"function": fn, "n": n, "noise": lvl, "kind": kind, "sites": sites, "seed": seed}
    return X, y, Xt, ft, out


def run_dataset(desc, n_bootstraps, spread_seeds=0):
    X, y, Xt, ft, out = _dataset(desc)
    seed = out["seed"]
    choice, times = {}, {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        cvg = ThinPlateSplineCV(criterion="gcv", refit=False).fit(X, y)
        times["no_bootstrap"] = time.perf_counter() - t0
        rhos = cvg.rhos_
        res = cvg.cv_results_
        choice["gcv|squared|-|min"] = int(np.nanargmin(res["gcv"]))
        has_reml = "reml" in res
        if has_reml:
            choice["reml|-|-|min"] = int(np.nanargmin(res["reml"]))
        # Grid refinement (bounded Brent search on log rho), no bootstrap.
        refined = {}
        for crit, loss in (("gcv", "squared"), ("loo", "squared"), ("reml", "squared")):
            if crit == "reml" and not has_reml:
                continue
            t0 = time.perf_counter()
            cvr = ThinPlateSplineCV(criterion=crit, loss=loss, refine=True, refit=False)
            cvr.fit(X, y)
            times[f"refine|{crit}"] = time.perf_counter() - t0
            refined[f"{crit}|{'-' if crit == 'reml' else loss}|-|refine"] = cvr.rho_
        boot_pe = {}
        for loss, scaled in itertools.product(("absolute", "squared"), (True, False)):
            t0 = time.perf_counter()
            cv = ThinPlateSplineCV(
                criterion="bootstrap_loo",
                loss=loss,
                scale_rho_by_size=scaled,
                n_bootstraps=n_bootstraps,
                random_state=seed,
                refit=False,
            ).fit(X, y)
            times[f"boot|{loss}|{scaled}"] = time.perf_counter() - t0
            tag = "scaled" if scaled else "unscaled"
            for crit in BOOT:
                v = cv.cv_results_[COLUMN[crit]]
                choice[f"{crit}|{loss}|{tag}|min"] = int(np.nanargmin(v))
            v = cv.cv_results_["bootstrap_loo_error"]
            choice[f"bootstrap_loo|{loss}|{tag}|1se"] = _one_se(v, cv.point_errors_, rhos)
            boot_pe[(loss, scaled)] = cv.cv_results_["loo_error"]
    _finish(out, X, y, rhos, choice, refined, boot_pe, Xt, ft, res if has_reml else None)
    out["time"] = times
    if spread_seeds:
        out["spread"] = _spread(X, y, rhos, n_bootstraps, spread_seeds, seed)
    return out


def _finish(out, X, y, rhos, choice, refined, boot_pe, Xt, ft, res, shared=None):
    """LOO choices and 1-SE, REML check, the oracle and the ratios (shared by both modes).

    ``shared`` is the ``(Spectral, Kq)`` of a group of data sets with the same
    sites (:func:`_oracle_base`); ``None`` decomposes this data set's own.
    """
    n, d = X.shape
    has_reml = res is not None
    # One decomposition of the full data: oracle path, LOO per point, REML.
    P = polynomial_matrix(X, polynomial_powers(d, 1))
    y2 = y[:, None]
    if shared is None:
        sp = decompose(tps_kernel(X), P, y2)
        Kq = tps_kernel(Xt, X)
    else:
        sp, Kq = _with_target(shared[0], y2), shared[1]
    pf = path_fit_criteria(sp, y2, rhos)
    for loss in ("absolute", "squared"):
        e = (y2[:, None, :] - pf.loo)[:, :, 0]
        per_point = np.abs(e) if loss == "absolute" else e * e
        v = per_point.mean(axis=0)
        # The estimator's column chooses; the per-point losses (this
        # decomposition, unnormalized coordinates) give the 1-SE rule. They
        # agree to rounding except where the system is ill-conditioned.
        est = boot_pe[(loss, True)]
        with np.errstate(invalid="ignore", divide="ignore"):
            gap = np.abs(v - est) / np.abs(est)
        out.setdefault("loo_check_max_rel_gap", {})[loss] = float(np.nanmax(gap[rhos > 0]))
        choice[f"loo|{loss}|-|min"] = int(np.nanargmin(est))
        choice[f"loo|{loss}|-|1se"] = _one_se(v, per_point, rhos)
    reml = _criteria.reml_criterion(sp.ev, sp.beta, rhos, n_samples=n, n_null=P.shape[1])[:, 0]
    if has_reml:
        # Same function, normalized vs unnormalized coordinates: equal to
        # rounding, which grows with the conditioning of the kernel (1-D).
        gap = np.abs(res["reml"] - reml) / np.maximum(np.abs(reml), 1.0)
        out["reml_check_max_rel_gap"] = float(np.nanmax(np.where(np.isfinite(reml), gap, 0)))
    else:
        choice["reml|-|-|min"] = int(np.nanargmin(reml))
    positive = rhos[rhos > 0]
    extra = np.array(list(refined.values()))
    fine = np.concatenate(
        [[0.0], np.geomspace(positive.min() / 10, positive.max(), 200), extra, rhos]
    )
    c = path_coefficients(sp, fine)
    a = path_polynomial(sp, c)
    F = path_predict(sp, c, a, Kq, polynomial_matrix(Xt, polynomial_powers(d, 1)))[..., 0]
    rmse = np.sqrt(np.mean((F - ft[:, None]) ** 2, axis=0))
    oracle = float(rmse.min())
    grid_rmse = rmse[-rhos.size :]
    out["oracle_rmse"] = oracle
    out["ratio"] = {k: float(grid_rmse[j] / oracle) for k, j in choice.items()}
    out["log10_rho"] = {k: float(np.log10(max(rhos[j], 1e-300))) for k, j in choice.items()}
    extra_rmse = rmse[-rhos.size - extra.size : -rhos.size]
    for (k, r), e in zip(refined.items(), extra_rmse, strict=True):
        out["ratio"][k] = float(e / oracle)
        out["log10_rho"][k] = float(np.log10(max(r, 1e-300)))
    out["log10_rho_oracle"] = float(np.log10(max(fine[int(np.argmin(rmse))], 1e-300)))


def _shared_bootstrap(path, rhos, splits):
    """Out-of-bag pieces of every split for both losses and both scalings.

    One tridiagonal reduction per split serves the unscaled rhos and the
    size-scaled ones (``rho * len(train) / N``, the expression
    ``bootstrap_paths`` uses): the library's ``bootstrap_path`` is called per
    split with both sets of rhos, and a loss callable records the
    predictions so that both losses come from the same fits.
    """
    from skrbf._core._bootstrap import resolve_loss
    from skrbf._core._path import bootstrap_path

    n = path.data.y.shape[0]
    rhos_n = path.to_normalized_units(rhos)
    R = rhos.size
    pieces = {(loss, sc): [] for loss in ("absolute", "squared") for sc in (True, False)}
    for train, test in splits:
        both = np.concatenate([rhos_n, rhos_n * (len(train) / n)])
        records = []

        def record(y_true, y_pred, records=records):
            records.append(np.array(y_pred, dtype=float))
            return np.abs(y_true - y_pred)

        ((test_b, _),) = bootstrap_path(path.data, [(train, test)], both, record)
        assert len(records) == 2 * R, "one loss call per rho column"
        F = np.stack(records, axis=1)  # (q, 2R) for one target, else (q, 2R, t)
        F = F[:, :, None] if F.ndim == 2 else F
        yq = path.data.y[test_b]
        for loss in ("absolute", "squared"):
            # per target (losses_per_column's mean over a single target is itself)
            L = resolve_loss(loss)(yq[:, None, :], F)
            pieces[(loss, False)].append((test_b, L[:, :R]))
            pieces[(loss, True)].append((test_b, L[:, R:]))
    return pieces


def _with_target(sp, yt):
    """``sp`` (unit weights) with the rotated data of target ``yt`` ``(n, 1)``.

    The same operations as ``_path._decompose`` on the target alone, so the
    result is bit-identical to decomposing it by itself.
    """
    h1, b2 = project_vector(sp.ns, yt)
    return sp._replace(beta=np.swapaxes(sp.V, -1, -2) @ b2, h1=h1)


def _path_for_target(path, y2):
    """A view of ``RhoPath`` ``path`` (distinct sites, unit weights) for target ``y2``.

    Shares the all-data decomposition; the target's parts are computed as
    ``RhoPath.__init__`` computes them, so every criterion is bit-identical
    to ``RhoPath(X, y2, w, degree)``.
    """
    from skrbf._core._fit import group_sums

    assert path.data.trivial, "the grouped mode needs distinct sites and unit weights"
    view = copy.copy(path)
    view.data = path.data._replace(y=y2)
    G = path._wg.size
    view._yg = group_sums(path.data.group_of, path.data.w, y2, G)[1][path._idx]
    view.spectral = _with_target(path.spectral, view._yg)
    return view


def run_dataset_shared(desc, n_bootstraps):
    """:func:`run_group_shared` for one data set."""
    return run_group_shared([desc], n_bootstraps)[0]


def _group_key(desc):
    """Data sets with equal keys have the same sites (make_classic draws them first)."""
    fn, n, _, _, sites, seed = desc
    return (DIM[fn], n, sites, seed)


def run_group_shared(descs, n_bootstraps):
    """:func:`run_dataset_shared` for data sets with the same sites, sharing the work.

    ``make_classic`` draws the sites first, so the data sets of one seed, N,
    dimension and site kind have the same ``X`` (checked), and the
    bootstrap splits (drawn from ``X`` and the seed) are the same too: one
    all-data decomposition, one reduction per bootstrap split (all targets
    at once) and one oracle decomposition serve the group. Each data set's
    criteria come from its own target (``_path_for_target``); its
    bootstrap losses from its column of the multi-target fits.
    """
    from functools import partial

    from skrbf._core._bootstrap import draw_bootstrap
    from skrbf._core._path import polynomial_accept
    from skrbf._core._rho_cv import DEFAULT_N_RHOS, RhoPath, best_index, path_result
    from skrbf._tps_cv import _refine

    data = [_dataset(desc) for desc in descs]
    X, Xt = data[0][0], data[0][2]
    for other in data[1:]:
        if not (np.array_equal(other[0], X) and np.array_equal(other[2], Xt)):
            raise ValueError(f"not the same sites: {descs[0]} and {other[4]}")
    n, seed = data[0][4]["n"], data[0][4]["seed"]
    t_start = time.perf_counter()
    Y = np.column_stack([dset[1] for dset in data])
    w = np.ones(n)
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        group_path = RhoPath(X, Y, w, 1)
        rhos = group_path.default_grid(DEFAULT_N_RHOS)
        splits = draw_bootstrap(
            n,
            n_bootstraps,
            np.random.RandomState(seed),
            accept=polynomial_accept(X, 1, w),
            degree=1,
        )
        group_pieces = _shared_bootstrap(group_path, rhos, splits)
        base = _oracle_base(X, Xt)
        for t, (_, y, _, ft, out) in enumerate(data):
            choice, refined = {}, {}
            path = _path_for_target(group_path, y[:, None])
            closed = {loss: path.evaluate(rhos, loss=loss) for loss in ("absolute", "squared")}
            res = closed["squared"].errors
            choice["gcv|squared|-|min"] = int(np.nanargmin(res["gcv"]))
            choice["reml|-|-|min"] = int(np.nanargmin(res["reml"]))
            for crit, column in (("gcv", "gcv"), ("loo", "loo_error"), ("reml", "reml")):
                values = res[column]
                j = best_index(values, crit)
                evaluate = partial(path.evaluate, loss="squared", splits=None, size_scaling=True)
                rho, _ = _refine(evaluate, rhos, j, column, float(rhos[j]), float(values[j]))
                refined[f"{crit}|{'-' if crit == 'reml' else 'squared'}|-|refine"] = rho
            boot_pe = {}
            for (loss, scaled), pc in group_pieces.items():
                cl = closed[loss]
                errors = {k: v for k, v in cl.errors.items()}
                pc_t = [(test, L[:, :, t]) for test, L in pc]
                r = path_result(
                    rhos, errors, effective_dof=cl.effective_dof, fitted_values=cl.fitted_values,
                    rcond=cl.rcond, n_samples=n, splits=splits, pieces=pc_t, size_scaling=scaled,
                )  # fmt: skip
                tag = "scaled" if scaled else "unscaled"
                for crit in BOOT:
                    choice[f"{crit}|{loss}|{tag}|min"] = int(np.nanargmin(r.errors[COLUMN[crit]]))
                v = r.errors["bootstrap_loo_error"]
                choice[f"bootstrap_loo|{loss}|{tag}|1se"] = _one_se(v, r.point_errors, rhos)
                boot_pe[(loss, scaled)] = r.errors["loo_error"]
            _finish(out, X, y, rhos, choice, refined, boot_pe, Xt, ft, res, shared=base)
            rows.append(out)
    elapsed = time.perf_counter() - t_start
    for out in rows:
        out["time_shared"] = elapsed / len(rows)
        if len(rows) > 1:
            out["group_size"] = len(rows)
    return rows


def _oracle_base(X, Xt):
    """The oracle's decomposition of ``X`` (no target yet) and the query kernel."""
    P = polynomial_matrix(X, polynomial_powers(X.shape[1], 1))
    sp = decompose(tps_kernel(X), P, np.zeros((X.shape[0], 1)))
    return sp, tps_kernel(Xt, X)


def _spread(X, y, rhos, n_bootstraps, n_seeds, seed):
    """Std of log10(chosen rho) over bootstrap random states, per setting."""
    picks = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for loss, scaled, b in itertools.product(
            ("absolute", "squared"), (True, False), (n_bootstraps, 4 * n_bootstraps)
        ):
            if b != n_bootstraps and not (loss == "squared" and scaled):
                continue
            tag = "scaled" if scaled else "unscaled"
            for s in range(n_seeds):
                cv = ThinPlateSplineCV(
                    criterion="bootstrap_loo",
                    loss=loss,
                    scale_rho_by_size=scaled,
                    n_bootstraps=b,
                    random_state=1000 * (seed + 1) + s,
                    refit=False,
                ).fit(X, y)
                v = cv.cv_results_["bootstrap_loo_error"]
                for rule, j in (
                    ("min", int(np.nanargmin(v))),
                    ("1se", _one_se(v, cv.point_errors_, rhos)),
                ):
                    key = f"bootstrap_loo|{loss}|{tag}|{rule}|B={b}"
                    picks.setdefault(key, []).append(np.log10(max(rhos[j], 1e-300)))
    return {k: float(np.std(v)) for k, v in picks.items()}


#: ThinPlateSplineCV's default (since this benchmark's evidence) and the previous one
DEFAULT = "bootstrap_loo|squared|scaled|min"
ABSOLUTE = "bootstrap_loo|absolute|scaled|min"


def _unique(rows):
    """One row per data set (a data set run twice counts once: the last row)."""
    unique = {}
    for r in rows:
        unique[(r["function"], r["n"], r["noise"], r["kind"], r["sites"], r["seed"])] = r
    return list(unique.values())


def _paired(rows, a, b):
    """Mean of ``ratio[a] - ratio[b]`` over the data sets with both, 1.96 SE, n."""
    d = np.array(
        [r["ratio"][a] - r["ratio"][b] for r in rows if a in r["ratio"] and b in r["ratio"]]
    )
    half = 1.96 * d.std(ddof=1) / np.sqrt(d.size) if d.size > 1 else np.nan
    return (float(d.mean()) if d.size else np.nan), float(half), int(d.size)


def _stats(rows):
    """Mean and 95th percentile per setting, over settings every row has."""
    settings = sorted({k for r in rows for k in r["ratio"]})
    out = {}
    for s in settings:
        v = [r["ratio"][s] for r in rows if s in r["ratio"]]
        if len(v) == len(rows):
            out[s] = (float(np.mean(v)), float(np.percentile(v, 95)))
    return out


def apply_rule(rows, bound=1.05):
    """The issue's rule: the best mean among the settings with p95 <= ``bound``.

    Returns ``(best, eligible, stats)``; when no setting is eligible,
    ``best`` is the best mean over all settings and ``eligible`` is empty.
    """
    stats = _stats(rows)
    eligible = sorted(s for s, (_, q) in stats.items() if q <= bound)
    pool = eligible or list(stats)
    best = min(pool, key=lambda s: stats[s][0])
    return best, eligible, stats


def _subsets(rows):
    """The subsets the rule and the paired differences are reported on."""
    out = [("all", rows)]
    for n in sorted({r["n"] for r in rows}):
        sub = [r for r in rows if r["n"] == n]
        out.append((f"N={n}", sub))
        for key in ("sites", "kind"):
            values = sorted({r[key] for r in sub})
            if len(values) > 1:
                out += [(f"N={n}, {v}", [r for r in sub if r[key] == v]) for v in values]
    for k in sorted({r["kind"] for r in rows}):
        out.append((f"all N, {k}", [r for r in rows if r["kind"] == k]))
    return out


def _grid_ratio(sp, rhos, Kq, Xt, ft):
    """True RMSE on the grid ``rhos`` over the oracle's (the fine grid plus ``rhos``)."""
    positive = rhos[rhos > 0]
    fine = np.concatenate([[0.0], np.geomspace(positive.min() / 10, positive.max(), 200), rhos])
    c = path_coefficients(sp, fine)
    a = path_polynomial(sp, c)
    Pq = polynomial_matrix(Xt, polynomial_powers(Xt.shape[1], 1))
    F = path_predict(sp, c, a, Kq, Pq)[..., 0]
    rmse = np.sqrt(np.mean((F - ft[:, None]) ** 2, axis=0))
    return rmse[-rhos.size :] / rmse.min()


def spread_group(descs, n_bootstraps, n_seeds):
    """The spread of the bootstrap choices over random states, for a group of data sets.

    As :func:`_spread` (bootstrap random states ``1000 * (seed + 1) + s``,
    ``s < n_seeds``, with ``n_bootstraps`` and ``4 * n_bootstraps`` sets), for
    Eq. 7 with both losses and scalings and both rules, with the work shared
    as in :func:`run_group_shared`. Per setting: ``spread`` the std of
    ``log10(rho)`` of the choice, ``spread_ratio`` the mean of the chosen
    fit's true RMSE over the oracle's and ``spread_ratio_range`` the mean over
    random states of ``max - min`` of that ratio (the oracle here: the fine
    grid plus the default grid, without ``refine``'s points); ``spread_steps``
    the std of the chosen grid index (in grid steps; unlike ``log10(rho)``
    finite when some random states choose ``rho = 0``), and the chosen
    indices themselves (``spread_index``).
    """
    from skrbf._core._bootstrap import OOBAccumulator, draw_bootstrap
    from skrbf._core._path import polynomial_accept
    from skrbf._core._rho_cv import DEFAULT_N_RHOS, RhoPath

    data = [_dataset(desc) for desc in descs]
    X, Xt = data[0][0], data[0][2]
    for other in data[1:]:
        if not (np.array_equal(other[0], X) and np.array_equal(other[2], Xt)):
            raise ValueError(f"not the same sites: {descs[0]} and {other[4]}")
    n, seed = data[0][4]["n"], data[0][4]["seed"]
    Y = np.column_stack([dset[1] for dset in data])
    w = np.ones(n)
    T = len(data)
    picks = [{} for _ in range(T)]
    ratios = [{} for _ in range(T)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        group_path = RhoPath(X, Y, w, 1)
        rhos = group_path.default_grid(DEFAULT_N_RHOS)
        R = rhos.size
        sp, Kq = _oracle_base(X, Xt)
        grid = [
            _grid_ratio(_with_target(sp, y[:, None]), rhos, Kq, Xt, ft) for _, y, _, ft, _ in data
        ]
        for b in (n_bootstraps, 4 * n_bootstraps):
            for s in range(n_seeds):
                splits = draw_bootstrap(
                    n,
                    b,
                    np.random.RandomState(1000 * (seed + 1) + s),
                    accept=polynomial_accept(X, 1, w),
                    degree=1,
                )
                pieces = _shared_bootstrap(group_path, rhos, splits)
                for (loss, scaled), pc in pieces.items():
                    tag = "scaled" if scaled else "unscaled"
                    for t in range(T):
                        acc = OOBAccumulator(n, R)
                        for test, L in pc:
                            acc.add(test, L[:, :, t])
                        v = acc.bootstrap_loo_error()
                        for rule, j in (
                            ("min", int(np.nanargmin(v))),
                            ("1se", _one_se(v, acc.point_errors(), rhos)),
                        ):
                            key = f"bootstrap_loo|{loss}|{tag}|{rule}|B={b}"
                            picks[t].setdefault(key, []).append(j)
                            ratios[t].setdefault(key, []).append(float(grid[t][j]))
    rows = []
    for t, (_, _, _, _, out) in enumerate(data):
        # std of log10(rho) as _spread (rho = 0 counted as 1e-300), and of the grid index
        out["spread"] = {
            k: float(np.std(np.log10(np.maximum(rhos[v], 1e-300)))) for k, v in picks[t].items()
        }
        out["spread_index"] = {k: [int(j) for j in v] for k, v in picks[t].items()}
        out["spread_steps"] = {k: float(np.std(v)) for k, v in picks[t].items()}
        out["spread_ratio"] = {k: float(np.mean(v)) for k, v in ratios[t].items()}
        out["spread_ratio_range"] = {k: float(np.ptp(v)) for k, v in ratios[t].items()}
        out["spread_seeds"] = n_seeds
        rows.append(out)
    return rows


def report(rows, file=None):
    """Print the tables: mean and 95th percentile of the ratio, and time."""

    def p(*a):
        print(*a, file=file)

    spread = [r for r in rows if "spread" in r]
    rows = _unique([r for r in rows if "ratio" in r])
    sizes = sorted({r["n"] for r in rows})
    settings = sorted({k for r in rows for k in r["ratio"]})
    p(
        f"data sets: {len(rows)} "
        + ", ".join(f"N={n}: {sum(r['n'] == n for r in rows)}" for n in sizes)
    )
    p()
    p("True RMSE of the chosen fit / oracle RMSE (mean, 95th percentile) per N")
    head = f"{'criterion|loss|scaling|rule':<36}" + "".join(f"{'N=' + str(n):>16}" for n in sizes)
    p(head + f"{'all: mean':>11}{'p95':>8}{'n':>6}")
    summary = {}
    for s in settings:
        line = f"{s:<36}"
        allv = []
        for n in sizes:
            v = np.array([r["ratio"][s] for r in rows if r["n"] == n and s in r["ratio"]])
            allv.append(v)
            line += f"{v.mean():>9.3f} {np.percentile(v, 95):>6.3f}" if v.size else " " * 16
        a = np.concatenate(allv)
        summary[s] = (a.mean(), np.percentile(a, 95))
        p(line + f"{a.mean():>11.3f}{np.percentile(a, 95):>8.3f}{a.size:>6}")
    p()
    p("By noise kind (all N): mean ratio")
    kinds = sorted({r["kind"] for r in rows})
    p(f"{'criterion|loss|scaling|rule':<36}" + "".join(f"{k:>12}" for k in kinds))
    for s in settings:
        line = f"{s:<36}"
        for k in kinds:
            v = [r["ratio"][s] for r in rows if r["kind"] == k and s in r["ratio"]]
            line += f"{np.mean(v):>12.3f}" if v else " " * 12
        p(line)
    p()
    p("Mean fit time [s] (one ThinPlateSplineCV fit; all bootstrap criteria of one")
    p("loss/scaling share a fit, GCV/LOO/REML share the no-bootstrap fit)")
    p("(plain fits only: the --shared rows time the shared work as 'shared', the")
    p("plain fits only on the data sets --verify ran them)")
    for r in rows:
        if "time_shared" in r:
            r.setdefault("time", {})["shared"] = r["time_shared"]
    tkeys = sorted({k for r in rows for k in r.get("time", {})})
    p(f"{'fit':<28}" + "".join(f"{'N=' + str(n):>10}" for n in sizes))
    for k in tkeys:
        line = f"{k:<28}"
        for n in sizes:
            v = [r["time"][k] for r in rows if r["n"] == n and k in r.get("time", {})]
            line += f"{np.mean(v):>10.3f}" if v else " " * 10
        p(line)
    if spread:
        spread_report(spread, file=file)
    p()
    counts = {s: sum(s in r["ratio"] for r in rows) for s in settings}
    common = [s for s in settings if counts[s] == len(rows)]
    best_mean = min(common, key=lambda s: summary[s][0])
    p(f"Paired difference of the mean ratio to the best-mean setting ({best_mean}),")
    p("over the data sets both have; +- is 1.96 standard errors of the paired mean")
    for s in sorted(settings, key=lambda s: summary[s][0]):
        pairs = np.array([(r["ratio"][s], r["ratio"][best_mean]) for r in rows if s in r["ratio"]])
        diff = pairs[:, 0] - pairs[:, 1]
        half = 1.96 * diff.std(ddof=1) / np.sqrt(diff.size) if diff.size > 1 else np.nan
        p(f"{s:<36}{diff.mean():>+9.4f} +- {half:.4f}   (n = {diff.size})")
    p()
    p("The rule of issue 13: the best mean among the settings with p95 <= 1.05;")
    p("when none has it, the best mean over all settings. Paired differences to the")
    p("chosen setting: mean of the per-data-set difference of the ratio, +- 1.96 SE")
    for name, sub in [("all", rows)] + [
        (f"N={n}", [r for r in rows if r["n"] == n]) for n in sizes
    ]:
        best, ok, stats = apply_rule(sub)
        head = f"  {name} ({len(sub)} data sets): "
        if ok:
            m, q = stats[best]
            p(head + f"{len(ok)} eligible; best {best} (mean {m:.3f}, p95 {q:.3f})")
            p(f"    eligible: {', '.join(ok)}")
        else:
            low = min(stats, key=lambda s: stats[s][1])
            p(head + f"none eligible (lowest p95 {stats[low][1]:.3f}, {low});")
            p(f"    best mean {best} (mean {stats[best][0]:.3f}, p95 {stats[best][1]:.3f})")
        shown = sorted(stats, key=lambda s: stats[s][0])[:8]
        shown += [s for s in (DEFAULT, ABSOLUTE) if s not in shown]
        for s in shown:
            if s == best:
                continue
            m, h, k = _paired(sub, s, best)
            tag = {DEFAULT: "  (the default)", ABSOLUTE: "  (the previous default)"}.get(s, "")
            p(f"    {s:<36} mean {stats[s][0]:.3f} p95 {stats[s][1]:.3f}  {m:+.4f} +- {h:.4f}{tag}")
    p()
    p(f"Eq. 7 with the absolute loss ({ABSOLUTE}, the previous default) against")
    p(f"the squared loss ({DEFAULT}, the default): mean / p95 of each, and the")
    p("paired mean of absolute - squared, +- 1.96 SE")
    for name, sub in _subsets(rows):
        st = _stats(sub)
        if ABSOLUTE not in st or DEFAULT not in st:
            continue
        m, h, k = _paired(sub, ABSOLUTE, DEFAULT)
        p(
            f"  {name:<24} ({k:>4}) {st[ABSOLUTE][0]:.3f} / {st[ABSOLUTE][1]:.3f}   "
            f"{st[DEFAULT][0]:.3f} / {st[DEFAULT][1]:.3f}   {m:+.4f} +- {h:.4f}"
        )
    return summary


def spread_report(spread, file=None):
    """The spread of the chosen rho over bootstrap random states (rows with ``spread``)."""

    def p(*a):
        print(*a, file=file)

    # a data set measured twice counts once (the last, e.g. --spread-only rows)
    spread = list({(r["function"], r["n"], r["noise"], r["kind"], r["sites"], r["seed"]): r
                   for r in spread}.values())  # fmt: skip
    spread = [r for r in spread if "spread_steps" in r]
    if not spread:
        return
    sizes = sorted({r["n"] for r in spread})
    p()
    p("Spread of the chosen rho over bootstrap random states, per N: mean over the data")
    p("sets of the std of the chosen grid index (in grid steps) [share of data sets")
    p("where the choice moved]; mean ratio over the random states; mean range")
    p("(max - min) of the ratio over the random states")
    p("(" + ", ".join(f"N={n}: {sum(r['n'] == n for r in spread)} data sets" for n in sizes) + ")")
    for k in sorted({k for r in spread for k in r["spread_steps"]}):
        line = f"{k:<44}"
        for n in sizes:
            sub = [r for r in spread if r["n"] == n and k in r["spread_steps"]]
            if not sub:
                continue
            v = np.array([r["spread_steps"][k] for r in sub])
            line += f"  N={n}: {v.mean():.3f} [{np.mean(v > 0):.2f}]"
            if all("spread_ratio" in r for r in sub):
                m = np.mean([r["spread_ratio"][k] for r in sub])
                g = np.mean([r["spread_ratio_range"][k] for r in sub])
                line += f" {m:.3f} {g:.3f}"
        p(line)


def report_rst(rows, file=None):
    """The tables of the user guide as RST csv-tables.

    The ratio per N (mean, p95), then the ratio per noise kind over all N
    and at the largest N (mean, p95); settings sorted by their mean over all
    data sets.
    """
    rows = _unique([r for r in rows if "ratio" in r])
    sizes = sorted({r["n"] for r in rows})
    settings = sorted({k for r in rows for k in r["ratio"]})
    common = [s for s in settings if all(s in r["ratio"] for r in rows)]
    order = sorted(common, key=lambda s: np.mean([r["ratio"][s] for r in rows]))

    def table(groups):
        head = ["criterion", "loss", "scaling", "rule"]
        for name, _ in groups:
            head += [f"{name} mean", f"{name} p95"]
        print(".. csv-table::", file=file)
        print("   :header: " + ", ".join(f'"{h}"' for h in head), file=file)
        print("", file=file)
        for s in order:
            cells = [f'"{c}"' for c in s.split("|")]
            for _, sub in groups:
                v = np.array([r["ratio"][s] for r in sub])
                cells += [f"{v.mean():.3f}", f"{np.percentile(v, 95):.3f}"]
            print("   " + ", ".join(cells), file=file)
        print("", file=file)

    table([(f"N={n}", [r for r in rows if r["n"] == n]) for n in sizes])
    kinds = sorted({r["kind"] for r in rows})
    for label, sub in (
        ("all N", rows),
        (f"N={sizes[-1]}", [r for r in rows if r["n"] == sizes[-1]]),
    ):
        groups = [(k, [r for r in sub if r["kind"] == k]) for k in kinds]
        groups = [(k, g) for k, g in groups if g]
        print(f".. {label}: " + ", ".join(f"{k} {len(g)}" for k, g in groups), file=file)
        print("", file=file)
        table(groups)


def plot(rows, path):
    """Box plots of the ratio for the main settings (matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _unique([r for r in rows if "ratio" in r])
    main_settings = [
        "bootstrap_loo|absolute|scaled|min",
        "bootstrap_loo|absolute|unscaled|min",
        "bootstrap_loo|squared|scaled|min",
        "split_mean|squared|scaled|min",
        "loo|squared|-|min",
        "reml|-|-|min",
        "gcv|squared|-|min",
        "632plus|absolute|scaled|min",
        "632|absolute|scaled|min",
        "bootstrap_loo|absolute|scaled|1se",
    ]
    sizes = sorted({r["n"] for r in rows})
    fig, axes = plt.subplots(1, len(sizes), figsize=(4.5 * len(sizes), 4.5), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, n in zip(axes, sizes, strict=True):
        data = [
            [r["ratio"][s] for r in rows if r["n"] == n and s in r["ratio"]] for s in main_settings
        ]
        ax.boxplot(data, orientation="horizontal", whis=(5, 95), showfliers=False)
        ax.set_yticks(range(1, len(main_settings) + 1), main_settings, fontsize=7)
        ax.axvline(1.05, color="grey", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_xticks([1.0, 1.2, 1.5, 2.0, 3.0, 5.0], ["1", "1.2", "1.5", "2", "3", "5"])
        ax.minorticks_off()
        ax.set_title(f"N = {n} ({sum(r['n'] == n for r in rows)} data sets)")
        ax.set_xlabel("true RMSE / oracle (whiskers: 5-95%; dashed: 1.05)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _by_groups(design, run, args):
    """``run(descs)`` per group of data sets with the same sites; rows appended to --out."""
    groups = {}
    for desc in design:
        groups.setdefault(_group_key(desc), []).append(desc)
    rows, done, t0 = [], 0, time.perf_counter()
    for descs in groups.values():
        group_rows = run(descs)
        done += len(group_rows)
        rows += group_rows
        if args.out:
            with open(args.out, "a") as fh:
                fh.write("".join(json.dumps(row) + "\n" for row in group_rows))
        print(f"[{done}/{len(design)} data sets, {time.perf_counter() - t0:.0f} s]", flush=True)
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a few minutes")
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 500, 2000])
    parser.add_argument("--seeds", type=int, default=20, help="data-set seeds (full mode)")
    parser.add_argument("--functions", nargs="+", default=None, help="restrict the design")
    parser.add_argument("--n-bootstraps", type=int, default=50)
    parser.add_argument(
        "--spread-datasets",
        type=int,
        default=None,
        help="data sets per N (<= 500) with the seed spread (5; quick 2)",
    )
    parser.add_argument("--spread-seeds", type=int, default=5)
    parser.add_argument("--out", default=None, help="append JSON lines here")
    parser.add_argument(
        "--report", nargs="+", default=None, help="only print tables of these files"
    )
    parser.add_argument("--rst", action="store_true", help="with --report: an RST table")
    parser.add_argument("--plot", default=None, help="with --report: write box plots (PNG)")
    parser.add_argument("--skip", type=int, default=0, help="skip the first data sets")
    parser.add_argument(
        "--shared",
        action="store_true",
        help="share the fits' work (run_dataset_shared; no fit times, no spread)",
    )
    parser.add_argument(
        "--verify",
        type=int,
        default=1,
        help="with --shared: also run the plain fits on this many data sets and compare",
    )
    parser.add_argument(
        "--spread-only",
        action="store_true",
        help="only the spread over --spread-seeds bootstrap random states, every data set "
        "of the design (shared work; rows without ratios)",
    )
    parser.add_argument("--seed-start", type=int, default=0, help="first data-set seed")
    parser.add_argument("--only-n", type=int, nargs="+", default=None, help="keep these N")
    parser.add_argument(
        "--exclude", nargs="+", default=None, help="JSON-lines files whose data sets to skip"
    )
    args = parser.parse_args(argv)
    if args.report:
        rows = []
        for path in args.report:
            with open(path) as fh:
                rows += [json.loads(line) for line in fh if line.strip()]
        if not any("ratio" in r for r in rows):
            spread_report(rows)
            return
        if args.plot:
            plot(rows, args.plot)
        if args.rst:
            report_rst(rows)
        else:
            report(rows)
        return
    design = _design(args.quick, args.sizes, args.seed_start + args.seeds)
    design = [r for r in design if r[5] >= args.seed_start]
    if args.functions:
        design = [r for r in design if r[0] in args.functions]
    if args.only_n:
        design = [r for r in design if r[1] in args.only_n]
    if args.exclude:
        have = set()
        for path in args.exclude:
            with open(path) as fh:
                for line in fh:
                    if line.strip():
                        r = json.loads(line)
                        have.add(
                            (r["function"], r["n"], r["noise"], r["kind"], r["sites"], r["seed"])
                        )
        design = [r for r in design if r not in have]
    if args.spread_datasets is None:
        args.spread_datasets = 2 if args.quick else 5
    design = design[args.skip :]
    rows, spread_done = [], {}
    t0 = time.perf_counter()
    if args.spread_only:
        rows = _by_groups(
            design, lambda descs: spread_group(descs, args.n_bootstraps, args.spread_seeds), args
        )
        spread_report(rows)
        return
    if args.shared:
        # Data sets with the same sites (same seed, N, dimension and site kind)
        # share their decompositions and bootstrap reductions.
        verified = [0]

        def shared(descs):
            group_rows = run_group_shared(descs, args.n_bootstraps)
            for desc, row in zip(descs, group_rows, strict=True):
                if verified[0] < args.verify:
                    plain = run_dataset(desc, args.n_bootstraps)
                    bad = [k for k in plain["ratio"] if plain["ratio"][k] != row["ratio"].get(k)]
                    row["verified"] = {"settings": len(plain["ratio"]), "mismatch": bad}
                    row["time"] = plain["time"]
                    print(f"# verify {desc}: {len(bad)} mismatches {bad}", flush=True)
                verified[0] += 1
            return group_rows

        report(_by_groups(design, shared, args))
        return
    for i, desc in enumerate(design):
        n = desc[1]
        do_spread = spread_done.get(n, 0) < args.spread_datasets and n <= 500
        if do_spread:
            spread_done[n] = spread_done.get(n, 0) + 1
        row = run_dataset(desc, args.n_bootstraps, args.spread_seeds if do_spread else 0)
        rows.append(row)
        if args.out:
            with open(args.out, "a") as fh:
                fh.write(json.dumps(row) + "\n")
        if (i + 1) % 20 == 0 or n >= 1000:
            print(
                f"[{i + 1}/{len(design)} data sets, {time.perf_counter() - t0:.0f} s]", flush=True
            )
    report(rows)


if __name__ == "__main__":
    main()
