"""Accuracy levers of LocalTPSSmoother, each chosen without the ground truth.

Runs variants of :class:`~skrbf.surface.LocalTPSSmoother` on the test
clouds of ``benchmarks/_surface_peers.py`` (the bunny at noise 0.25 / 0.5 /
1 / 2 h, the torus, the cap with a boundary and the sphere of uneven
density) and prints the surface-distance ratio, RMS distance (h),
vertex-distance ratio and wall time of each, with what the variant chose.

Variants (``--variants``, comma-separated):

- ``default``: ``LocalTPSSmoother(blend=False, random_state=0)``, the
  default before ``blend="bands"`` (the default since: the ``bands``
  variant);
- ``blend``: ``blend=True`` (partition-of-unity blending of every local fit
  over its members, rho and degree chosen by the blended output's exact
  leave-one-out error);
- ``kK`` / ``blend_kK`` (e.g. ``k100``, ``blend_k200``): the same with
  ``n_neighbors=K``;
- ``autok`` / ``blend_autok``: ``n_neighbors`` chosen from ``--ks`` by the
  smoother's own criterion (the last pass's ``pass_scores_``, world units;
  every fit evaluates the same points, so the scores are paired), no ground
  truth; the ratios of every candidate ``k`` are printed as well, for
  reference;
- ``blend_heldout``: ``blend=True``, ``n_neighbors`` chosen from ``--ks``
  by the error of held-out points (``neighbor_selection="held_out"``: 10%
  of the points left out of everything, a smoother with ``0.9 k``
  neighbors fitted to the rest for each ``k``, each held-out point's
  distance to the blended surface along a reference direction, the PCA
  normal of its ``max(ks)`` nearest kept points); printed per ``k``: that
  error, the same along the fits' common direction, and the kept points'
  ratio (ground truth, for reference); then the chosen size's fit to all
  points;
- ``blend_heldout_powers``: for each of ``--ks``, ``blend=True`` fitted to
  the kept points as in ``blend_heldout``, and its held-out error with the
  blending weights of each power of ``--heldout-powers`` (the same fits);
- ``gate``: ``LocalTPSSmoother(blend="auto")``: the first pass of
  ``blend=False`` estimates the noise; at most 0.75 point spacings, the
  cloud is smoothed by ``blend=True, blend_power="auto"`` with 30
  neighbors, above by ``blend=False``; printed: the branch and the gate's
  noise estimate over the spacing (``default`` and ``kK`` / ``blend_kK``
  print their CPU seconds too, for the comparison in one process);
- ``bands``: ``LocalTPSSmoother(blend="bands")``: the first pass of
  ``blend=False`` estimates the noise; at most 0.75 point spacings,
  ``blend=True, blend_power="auto"`` with 30 or 50 neighbors (the smaller
  blended criterion; when 50, also 100, kept if smaller still), above it
  and at most 1.1 spacings
  ``blend="held_out"``'s choice, above ``blend=False``; printed: the band,
  the gate's noise estimate over the spacing, the sizes' criteria or the
  held-out errors, the CPU seconds;
- ``held_out``: ``LocalTPSSmoother(blend="held_out")``: ``blend=False`` or
  ``blend=True`` with 30 neighbors, the one nearer 10% held-out points;
  printed: both held-out errors, the choice, the CPU seconds;
- ``blend_auto``: ``LocalTPSSmoother(blend=True, neighbor_sizes=ks,
  neighbor_selection="auto")``: the sizes compared by the criterion, and
  by held-out points when the chosen fit's noise estimate exceeds 0.75
  point spacings; printed: which comparison decided, every size's score,
  the noise estimate over the spacing;
- ``evidence_leverage``: ``blend="held_out"``'s two candidates fitted to
  the kept 90% (45 and 27 neighbours), their held-out mean squares, and
  each one's mean self-influence (leverage) ``H`` on its own output (the
  unblended: ``1 - sum(r e) / sum(e**2)`` of the fit residuals ``r`` and
  exact leave-one-out residuals ``e`` along the frame normals; the
  blended: ``sum_f W_f H_f`` over the fits that hold a point, at 600
  random points); printed with the leverage-corrected estimate of each
  output's mean square error, ``H**2 s2 + (1 - H)**2 (ms - s2)`` (in units
  of ``s2``, for ``s2`` 0.97 / 0.99 / 1.0 times the smaller held-out mean
  square);
- ``jetK`` (e.g. ``jet400``): not skrbf's smoother but the least-squares
  quadric ("jet") in the PCA frame of each point's ``K`` nearest
  neighbors, the point projected onto it: how the accuracy of a local
  fit grows with the neighborhood size on a smooth shape (a quadric costs
  ``O(K)`` per point, a local thin plate spline ``O(K**3)``);
- ``--blend-power P`` (or ``P1,P2,...``, or ``auto``): passed on as ``blend_power``, the
  power of the blending weights ``(1 - q**2)**P`` (several: the blended
  criterion chooses among them; ``w<P>`` in the printed choice);
- a suffix ``_w`` on a ``blend`` variant (``blend_w``, ``blend_k100_w``,
  ``blend_autok_w``): distance weights in every local fit,
  ``exp(-(q / --width)**2)`` with ``q`` a member's tangent-plane distance
  from the neighborhood's own point over the largest (a prototype: the
  smoother's fits are patched for the run, the blended criterion then
  chooses rho for the weighted fits).

Run (niced: the machine is shared):
``nice -n 10 python benchmarks/exp_surface_levers.py --clouds bunny:0.5,torus:1
--variants default,blend,blend_autok --ks 50,100,200``
"""

import argparse
import contextlib
import time

import numpy as np
from _surface_peers import cloud_from_spec
from scipy.spatial import cKDTree

from skrbf._core._fit import group_sums
from skrbf._core._multi import make_problems
from skrbf._core._path import decompose, path_fit_criteria
from skrbf._core._spacing import mean_nn_distance
from skrbf.surface import LocalTPSSmoother, _local
from skrbf.surface._frames import local_frames, local_rows, to_local, to_world
from skrbf.surface._held_out import (
    HELD_OUT_FRACTION,
    held_out_error,
    held_out_split,
    reference_directions,
)

#: Width of the distance weights of the ``_w`` variants (``--width``).
WIDTH = [0.6]


def _distance_weights(uv):
    """``exp(-(q / WIDTH)**2)`` ``(P, k)`` of the tangent-plane positions ``uv`` ``(P, k, 2)``."""
    r = np.linalg.norm(uv - uv[:, :1], axis=-1)
    q = r / r.max(axis=1, keepdims=True)
    return np.exp(-((q / WIDTH[0]) ** 2))


def _weighted_path_fits(local, degree, rhos):
    """:func:`skrbf.surface._local._path_fits` with the distance weights in every fit."""
    P, k = local.shape[:2]
    fitted = np.empty((P, k, rhos.size))
    loo = np.empty((P, k, rhos.size))
    wts = _distance_weights(local[:, :, :2])
    problems = make_problems(local[:, :, :2], local[:, :, 2], degree)
    trivial = [p for p in range(P) if problems[p][0].trivial]
    if trivial:
        K = np.stack([problems[p][0].K for p in trivial])
        Pm = np.stack([problems[p][0].P for p in trivial])
        y = np.stack([problems[p][0].y for p in trivial])
        rho_n = rhos[None, :] / np.square([problems[p][1] for p in trivial])[:, None]
        pf = path_fit_criteria(decompose(K, Pm, y, np.sqrt(wts[trivial])), y, rho_n)
        fitted[trivial] = pf.fitted[..., 0]
        loo[trivial] = pf.loo[..., 0]
    for p in (p for p in range(P) if not problems[p][0].trivial):
        data, scale = problems[p]
        wg, yg = group_sums(data.group_of, data.w * wts[p], data.y, data.K.shape[0])
        pf = path_fit_criteria(decompose(data.K, data.P, yg, np.sqrt(wg)), yg, rhos / scale**2)
        fitted[p] = pf.fitted[data.group_of, :, 0]
        loo[p] = pf.loo[data.group_of, :, 0]
    return fitted, loo


@contextlib.contextmanager
def _weighted_fits():
    """The smoother's blended selection and final fits with distance weights, for a run."""
    original = _local._path_fits, _local.stacked_fits

    def stacked(Xn, y, rho, degree, **kwargs):
        return original[1](Xn, y, rho, degree, d=np.sqrt(_distance_weights(Xn)), **kwargs)

    _local._path_fits, _local.stacked_fits = _weighted_path_fits, stacked
    try:
        yield
    finally:
        _local._path_fits, _local.stacked_fits = original


def _spec(variant):
    """``(blend, k or "auto", weighted)`` of a variant name."""
    weighted = variant.endswith("_w")
    if weighted:
        if not variant.startswith("blend"):
            raise ValueError(f"distance weights (_w) are prototyped for blend only: {variant!r}")
        variant = variant[:-2]
    return (*_spec_unweighted(variant), weighted)


def _spec_unweighted(variant):
    blend = variant.startswith("blend")
    rest = variant[len("blend") :].lstrip("_") if blend else variant
    if rest in ("", "default"):
        return blend, 50
    if rest == "autok":
        return blend, "auto"
    if rest.startswith("k") and rest[1:].isdigit():
        return blend, int(rest[1:])
    raise ValueError(f"unknown variant {variant!r}")


def _fit(cloud, blend, k, extra, weighted=False, cpu=None):
    """``(smoother, smoothed, wall s)``; the CPU seconds appended to ``cpu`` if given."""
    smoother = LocalTPSSmoother(n_neighbors=k, blend=blend, random_state=0, **extra)
    t0, c0 = time.perf_counter(), time.process_time()
    with _weighted_fits() if weighted else contextlib.nullcontext():
        out = smoother.fit_transform(cloud.noisy)
    if cpu is not None:
        cpu.append(time.process_time() - c0)
    return smoother, out, time.perf_counter() - t0


def _describe(smoother):
    """What the smoother chose, and its mean own-fit leave-one-out residual.

    ``own LOO``: the mean exact leave-one-out residual of every point in its
    own fit (world units), the single projection's counterpart of the
    blended criterion.
    """
    deg = "/".join(map(str, np.unique(smoother.degree_)))
    own = np.mean(np.abs(smoother._pass.heights.loo)) * smoother._unit
    k = getattr(smoother, "n_neighbors_", smoother.n_neighbors)
    power = f"w{smoother.blend_power_:g} " if smoother.blend_ else ""
    return (
        f"k{k} d{deg} p{smoother.n_passes_} {power}"
        f"r{np.median(smoother.rho_):.3g} score {smoother.pass_scores_[-1]:.4g} own LOO {own:.4g}"
        f" pass scores {' '.join(f'{v:.4g}' for v in smoother.pass_scores_)}"
    )


def _line(cloud, name, m, dt, detail):
    return (
        f"{cloud:<24} {name:<16} {m['surface']:7.3f} {m['rms_h']:7.3f} {m['vertex']:7.3f} "
        f"{dt:8.1f}  {detail}"
    )


def run_held_out(cloud, ks, extra, out=print):
    """``blend_heldout``: each size's held-out error, then the chosen size on all points."""
    X = cloud.noisy
    held = held_out_split(X.shape[0], HELD_OUT_FRACTION, 0)
    ref = reference_directions(X[~held], X[held], max(ks))
    base = cloud.surface_distance(X[~held]).mean()
    scores = []
    for k in ks:
        kk = max(4, round(k * (1 - HELD_OUT_FRACTION)))
        t0 = time.perf_counter()
        sm = LocalTPSSmoother(n_neighbors=kk, blend=True, random_state=0, **extra).fit(X[~held])
        score = held_out_error(sm, X[held], ref)
        scores.append(score)
        common = held_out_error(sm, X[held])
        kept = cloud.surface_distance(sm.smoothed_points_).mean() / base
        out(
            f"{cloud.name:<24}   (blend_heldout k={k}: {kk} of the kept points) held-out "
            f"{score:.6g} (common direction {common:.6g}), kept ratio {kept:.3f} "
            f"({time.perf_counter() - t0:.0f} s) {_describe(sm)}",
            flush=True,
        )
    best = ks[int(np.argmin(scores))]
    smoother, pts, dt = _fit(cloud, True, best, extra)
    out(_line(cloud.name, "blend_heldout", cloud.metrics(pts), dt, _describe(smoother)), flush=True)


def run_held_out_powers(cloud, ks, extra, out=print):
    """``blend_heldout_powers``: one fit per size, its held-out error blended with each power.

    The smoother (``blend_power`` from ``extra``, default 2) is fitted to
    the kept points with ``0.9 k`` neighbors; its held-out error is then
    computed with the blending weights of each power of ``POWERS`` (the
    same fits, rho and frames: only the weights at the held-out points
    change).
    """
    X = cloud.noisy
    held = held_out_split(X.shape[0], HELD_OUT_FRACTION, 0)
    ref = reference_directions(X[~held], X[held], max(ks))
    for k in ks:
        kk = max(4, round(k * (1 - HELD_OUT_FRACTION)))
        t0 = time.perf_counter()
        sm = LocalTPSSmoother(n_neighbors=kk, blend=True, random_state=0, **extra).fit(X[~held])
        fitted_power = sm.blend_power_
        scores = []
        for p in POWERS:
            sm.blend_power_ = p  # held_out_error blends with the fitted smoother's power
            scores.append(f"{p:g}: {held_out_error(sm, X[held], ref):.6g}")
        sm.blend_power_ = fitted_power
        out(
            f"{cloud.name:<24}   (blend_heldout_powers k={k}: {kk} of the kept points, fitted "
            f"with power {fitted_power:g}) held-out by power {', '.join(scores)} "
            f"({time.perf_counter() - t0:.0f} s) {_describe(sm)}",
            flush=True,
        )


#: The powers compared by ``blend_heldout_powers`` (``--heldout-powers``).
POWERS = [2.0, 1.0, 0.5]


def run_auto(cloud, ks, extra, out=print):
    """``blend_auto``: ``neighbor_selection="auto"`` over ``ks``; what decided, the scores."""
    smoother = LocalTPSSmoother(
        blend=True, neighbor_sizes=ks, neighbor_selection="auto", random_state=0, **extra
    )
    t0 = time.perf_counter()
    pts = smoother.fit_transform(cloud.noisy)
    dt = time.perf_counter() - t0
    spacing = mean_nn_distance(cloud.noisy)
    scores = " ".join(f"{k}: {v:.6g}" for k, v in smoother.neighbor_scores_.items())
    detail = (
        f"k{smoother.n_neighbors_} by {smoother.neighbor_selection_} ({scores}), noise estimate"
        f" / spacing {smoother.noise_estimate_ / spacing:.3f}, {_describe(smoother)}"
    )
    out(_line(cloud.name, "blend_auto", cloud.metrics(pts), dt, detail), flush=True)


def _along(moves_fn, X, held, ref):
    """Mean ``|(f(x) - x) . r|`` of the held-out points: the move along the reference."""
    return float(np.abs(np.einsum("ij,ij->i", moves_fn(X[held]) - X[held], ref)).mean())


def run_evidence(cloud, extra, out=print):
    """``evidence``: the unblended default and the blended candidate, judged without truth.

    Both candidates (``LocalTPSSmoother()`` and ``blend=True, blend_power="auto",
    n_neighbors=30``) are fitted to all points (their truth ratio, for reference, and
    their own criteria: the unblended own-fit LOO and pass score, the blended LOO) and to
    the kept 90% (held-out errors: along the reference directions on the blended surface
    of the fits, and for the unblended one also through ``transform``).
    """
    X = cloud.noisy
    spacing = mean_nn_distance(X)
    held = held_out_split(X.shape[0], HELD_OUT_FRACTION, 0)
    ref = reference_directions(X[~held], X[held], 50)
    cands = {
        "plain": dict(n_neighbors=50),
        "blend30": dict(n_neighbors=30, blend=True, blend_power="auto"),
    }
    cells = []
    for name, params in cands.items():
        t0, c0 = time.perf_counter(), time.process_time()
        sm = LocalTPSSmoother(random_state=0, **params, **extra).fit(X)
        cpu = time.process_time() - c0
        m = cloud.metrics(sm.smoothed_points_)
        own = np.mean(np.abs(sm._pass.heights.loo)) * sm._unit
        kk = max(4, round(params["n_neighbors"] * (1 - HELD_OUT_FRACTION)))
        c1 = time.process_time()
        sub = LocalTPSSmoother(random_state=0, **{**params, "n_neighbors": kk}, **extra)
        sub.fit(X[~held])
        ho = held_out_error(sub, X[held], ref)
        ho_common = held_out_error(sub, X[held])
        ho_tr = _along(sub.transform, X, held, ref)
        cpu_ho = time.process_time() - c1
        cells.append(
            f"{name}: ratio {m['surface']:.3f} cpu {cpu:.1f}+{cpu_ho:.1f}s score "
            f"{sm.pass_scores_[-1]:.5g} ownLOO {own:.5g} noise/sp "
            f"{sm.noise_estimate_ / spacing:.3f} p{sm.n_passes_} held {ho:.5g} "
            f"common {ho_common:.5g} transform {ho_tr:.5g}"
        )
        print(f"  {cloud.name} {cells[-1]} ({time.perf_counter() - t0:.0f} s)", flush=True)
    out(f"{cloud.name:<24} evidence  " + " | ".join(cells), flush=True)


def run_evidence_held(cloud, extra, out=print):
    """``evidence_held``: the held-out distances of ``blend="held_out"``'s two candidates.

    The same fits as ``LocalTPSSmoother(blend="held_out")`` makes to the kept points
    (:func:`skrbf.surface._blend_choice.blend_held_out_lengths`); printed: each
    candidate's mean and root-mean-square distance over the points both cover, and the
    paired mean of the squared differences (unblended minus blended) over its standard
    error.
    """
    from skrbf.surface._blend_choice import blend_held_out_lengths, clipped_rms

    t0, c0 = time.perf_counter(), time.process_time()
    lengths, both = blend_held_out_lengths(LocalTPSSmoother(random_state=0, **extra), cloud.noisy)
    a, b = lengths[False][both], lengths[True][both]
    clipped = clipped_rms({False: a, True: b})
    diff = a**2 - b**2
    z = diff.mean() / (diff.std(ddof=1) / np.sqrt(diff.size))
    detail = (
        f"mean {a.mean():.6g} / {b.mean():.6g}, rms {np.sqrt(np.mean(a**2)):.6g} / "
        f"{np.sqrt(np.mean(b**2)):.6g}, clipped rms {clipped[False]:.6g} / "
        f"{clipped[True]:.6g} (unblended / blended), paired z {z:.2f}, "
        f"{both.sum()} points, cpu {time.process_time() - c0:.1f}s"
    )
    out(f"{cloud.name:<24} evidence_held {time.perf_counter() - t0:6.1f}s  {detail}", flush=True)


def own_fit_held_out(sub, query, direction):
    """Held-out distances of ``query`` to an unblended smoother's *own-fit* projection.

    What ``blend=False`` would do with a point it had not seen: the ``k`` nearest
    frame points of the kept pass (``sub._pass.frame_points``, the previous pass's
    smoothed cloud after the first) around the point, their PCA frame, the fit of the
    kept data in it at the chosen rho and degree, and the point's move along the frame
    normal onto that fit, measured along ``direction`` (planar crossing ``t / (n . r)``,
    ``|n . r|`` at least 0.1). World units.
    """
    from skrbf._core._multi import stacked_fits
    from skrbf.surface._local import _heights_at

    kept, unit = sub._pass, sub._unit
    F, D, q = kept.frame_points, sub._data_scaled, np.asarray(query) / unit
    k = kept.frames.neighborhoods.k
    _, idx = cKDTree(F).query(q, k=k)
    origin, basis, radius = local_frames(F, idx)
    L = to_local(D, idx, origin, basis, radius)
    x = to_local(q, np.arange(q.shape[0])[:, None], origin, basis, radius)[:, 0]
    rho = np.full(q.shape[0], kept.selection.rho[0])
    deg = int(kept.selection.degree[0])
    _, lam, a = stacked_fits(L[:, :, :2], L[:, :, 2], rho, deg)
    poly = np.zeros((q.shape[0], 6))
    poly[:, : a.shape[1]] = a
    s = _heights_at(L, lam, poly, np.full(q.shape[0], deg), x[:, None, :2])[:, 0]
    t = (s - x[:, 2]) * radius
    cos = np.abs(np.einsum("ij,ij->i", basis[:, 2], direction))
    return np.abs(t) / np.maximum(cos, 0.1) * unit


def _unblended_leverage(sm, X):
    """Mean self-influence of each point on its own projection (``blend=False``)."""
    e = sm._pass.heights.loo * sm._unit
    r = np.einsum("ij,ij->i", X - sm.smoothed_points_, sm.frame_normals_)
    return float(1.0 - np.sum(r * e) / np.sum(e * e))


def _blended_leverage(sm, m=600, seed=0):
    """Mean self-influence of ``m`` random points on their blended output (``blend=True``)."""
    fr, D, sel = sm._pass.frames, sm._data_scaled, sm._pass.selection
    n = fr.radius.size
    ev = np.zeros(n, dtype=bool)
    ev[np.random.default_rng(seed).choice(n, min(m, n), replace=False)] = True
    fits = np.flatnonzero(ev[fr.neighborhoods.rows(np.arange(n))].any(axis=1))
    total = np.zeros(n)
    for start in range(0, fits.size, 2000):
        idx, L = local_rows(fr, D, fits[start : start + 2000])
        fit, loo = _local._path_fits(L, int(sel.degree[0]), np.array([sel.rho[0]]))
        y = L[:, :, 2]
        H = 1.0 - (y - fit[..., 0]) / (y - loo[..., 0])
        W = _local._blend_weights(L, sm.blend_power_) / fr.blend_total[idx]
        total += np.bincount(idx.ravel(), weights=(W * H).ravel(), minlength=n)
    return float(total[ev].mean())


def run_evidence_leverage(cloud, extra, out=print):
    """``evidence_leverage``: held-out mean squares corrected by each candidate's leverage."""
    from skrbf.surface._held_out import held_out_lengths

    X = cloud.noisy
    held = held_out_split(X.shape[0], HELD_OUT_FRACTION, 0)
    ref = reference_directions(X[~held], X[held], 50)
    cands = {
        "plain45": dict(n_neighbors=45),
        "blend27": dict(n_neighbors=27, blend=True, blend_power="auto"),
    }
    res, cells = {}, []
    for name, params in cands.items():
        sm = LocalTPSSmoother(random_state=0, **params, **extra).fit(X[~held])
        lengths, covered = held_out_lengths(sm, X[held], ref)
        lev = _blended_leverage(sm) if sm.blend_ else _unblended_leverage(sm, X[~held])
        kept = cloud.surface_distance(sm.smoothed_points_).mean()
        kept /= cloud.surface_distance(X[~held]).mean()
        res[name] = (lengths, covered, lev)
        cells.append(f"{name} leverage {lev:.4f} kept ratio {kept:.3f}")
    both = res["plain45"][1] & res["blend27"][1]
    ms = {key: float(np.mean(v[0][both] ** 2)) for key, v in res.items()}
    for f in (0.97, 0.99, 1.0):
        s2 = f * min(ms.values())
        corr = {key: res[key][2] ** 2 * s2 + (1 - res[key][2]) ** 2 * (ms[key] - s2) for key in ms}
        cells.append(
            f"s2 {f:g}: "
            + " ".join(f"{key} ms {ms[key] / s2:.4f} corrected {corr[key] / s2:.4f}" for key in ms)
        )
    out(f"{cloud.name:<24} evidence_leverage  " + " | ".join(cells), flush=True)


def run_evidence_own(cloud, extra, out=print):
    """``evidence_own``: held-out rms of each candidate by its own kind of output.

    ``blend=False`` (45 neighbours on the kept 90%): :func:`own_fit_held_out`;
    ``blend=True, blend_power="auto"`` (27): the blended surface
    (:func:`skrbf.surface._held_out.held_out_lengths`), both along the same reference
    directions as ``blend="held_out"``.
    """
    from skrbf.surface._held_out import held_out_lengths

    X = cloud.noisy
    t0 = time.perf_counter()
    held = held_out_split(X.shape[0], HELD_OUT_FRACTION, 0)
    ref = reference_directions(X[~held], X[held], 50)
    plain = LocalTPSSmoother(45, random_state=0, **extra).fit(X[~held])
    a = own_fit_held_out(plain, X[held], ref)
    a_blend, cov_a = held_out_lengths(plain, X[held], ref)
    blended = LocalTPSSmoother(27, blend=True, blend_power="auto", random_state=0, **extra)
    b, cov = held_out_lengths(blended.fit(X[~held]), X[held], ref)
    both = cov & cov_a
    a, a_blend, b = a[both], a_blend[both], b[both]

    def rms(v):
        return np.sqrt(np.mean(v**2))

    diff = a**2 - b**2
    z = diff.mean() / (diff.std(ddof=1) / np.sqrt(diff.size))
    out(
        f"{cloud.name:<24} evidence_own {time.perf_counter() - t0:6.1f}s  rms own-fit "
        f"{rms(a):.6g} (its blended surface {rms(a_blend):.6g}) / blended {rms(b):.6g}, "
        f"paired z {z:.2f}",
        flush=True,
    )


def run_evidence_sizes(cloud, ks, extra, out=print):
    """``evidence_sizes``: held-out rms distances of ``blend=False`` (50) and ``blend=True,
    blend_power="auto"`` with each of ``--ks``, on the same held-out points and directions."""
    from skrbf.surface._blend_choice import blend_held_out_lengths

    cands = {"plain50": {"blend": False}}
    for k in ks:
        cands[f"blend{k}"] = {"blend": True, "blend_power": "auto", "n_neighbors": k}
    t0 = time.perf_counter()
    lengths, both = blend_held_out_lengths(
        LocalTPSSmoother(random_state=0, **extra), cloud.noisy, candidates=cands
    )
    cells = " ".join(f"{key} {np.sqrt(np.mean(v[both] ** 2)):.6g}" for key, v in lengths.items())
    dt = time.perf_counter() - t0
    out(f"{cloud.name:<24} evidence_sizes {dt:6.1f}s  rms {cells}", flush=True)


def jet_smooth(points, k, chunk=2000):
    """Each point projected onto the least-squares quadric of its ``k`` nearest (PCA frame)."""
    _, idx_all = cKDTree(points).query(points, k=k)
    out = np.empty_like(points)
    for start in range(0, points.shape[0], chunk):
        idx = idx_all[start : start + chunk]
        origin, basis, radius = local_frames(points, idx)
        L = to_local(points, idx, origin, basis, radius)
        u, v = L[..., 0], L[..., 1]
        P = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)
        Pt = np.swapaxes(P, 1, 2)
        coef = np.linalg.solve(Pt @ P, Pt @ L[..., 2:3])[..., 0]
        own = L[:, 0].copy()
        own[:, 2] = np.einsum("pm,pm->p", P[:, 0], coef)
        out[start : start + chunk] = to_world(own[:, None], origin, basis, radius)[:, 0]
    return out


def run_variant(cloud, variant, ks, extra, out=print):
    if variant.startswith("jet") and variant[3:].isdigit():
        t0 = time.perf_counter()
        pts = jet_smooth(cloud.noisy, int(variant[3:]))
        dt = time.perf_counter() - t0
        out(_line(cloud.name, variant, cloud.metrics(pts), dt, "least-squares quadric"), flush=True)
        return
    if variant == "blend_heldout":
        run_held_out(cloud, ks, extra, out)
        return
    if variant == "blend_heldout_powers":
        run_held_out_powers(cloud, ks, extra, out)
        return
    if variant == "blend_auto":
        run_auto(cloud, ks, extra, out)
        return
    if variant == "evidence_leverage":
        run_evidence_leverage(cloud, extra, out)
        return
    if variant == "evidence_own":
        run_evidence_own(cloud, extra, out)
        return
    if variant == "evidence_sizes":
        run_evidence_sizes(cloud, ks, extra, out)
        return
    if variant == "evidence_held":
        run_evidence_held(cloud, extra, out)
        return
    if variant == "evidence":
        run_evidence(cloud, extra, out)
        return
    if variant == "bands":  # blend="bands": the first pass's noise estimate picks a band
        cpu = []
        smoother, pts, dt = _fit(cloud, "bands", 50, extra, cpu=cpu)
        spacing = mean_nn_distance(cloud.noisy)
        scores = getattr(smoother, "neighbor_scores_", None) or getattr(
            smoother, "blend_scores_", {}
        )
        cells = " ".join(f"{key}: {value:.6g}" for key, value in scores.items())
        detail = (
            f"cpu {cpu[0]:.1f}s band {smoother.blend_band_} ({cells}) blend_={smoother.blend_}"
            f" gate noise {smoother.gate_noise_estimate_ / spacing:.3f} spacings"
            f" {_describe(smoother)}"
        )
        out(_line(cloud.name, variant, cloud.metrics(pts), dt, detail), flush=True)
        return
    if variant == "held_out":  # blend="held_out": the candidate nearer held-out points
        cpu = []
        smoother, pts, dt = _fit(cloud, "held_out", 50, extra, cpu=cpu)
        cells = " ".join(f"{key}: {value:.6g}" for key, value in smoother.blend_scores_.items())
        detail = f"cpu {cpu[0]:.1f}s ({cells}) blend_={smoother.blend_} {_describe(smoother)}"
        out(_line(cloud.name, variant, cloud.metrics(pts), dt, detail), flush=True)
        return
    if variant == "gate":  # blend="auto": the first pass's noise estimate decides
        cpu = []
        smoother, pts, dt = _fit(cloud, "auto", 50, extra, cpu=cpu)
        spacing = mean_nn_distance(cloud.noisy)
        detail = (
            f"cpu {cpu[0]:.1f}s blend_={smoother.blend_} gate noise "
            f"{smoother.gate_noise_estimate_ / spacing:.3f} spacings {_describe(smoother)}"
        )
        out(_line(cloud.name, variant, cloud.metrics(pts), dt, detail), flush=True)
        return
    blend, k, weighted = _spec(variant)
    if k != "auto":
        cpu = []
        smoother, pts, dt = _fit(cloud, blend, k, extra, weighted, cpu=cpu)
        detail = f"cpu {cpu[0]:.1f}s {_describe(smoother)}"
        out(_line(cloud.name, variant, cloud.metrics(pts), dt, detail), flush=True)
        return
    best, total = None, 0.0
    for kk in ks:
        smoother, pts, dt = _fit(cloud, blend, kk, extra, weighted)
        total += dt
        score = float(smoother.pass_scores_[-1])
        out(
            _line(cloud.name, f"  ({variant} k={kk})", cloud.metrics(pts), dt, _describe(smoother)),
            flush=True,
        )
        if best is None or score < best[0]:
            best = (score, smoother, pts)
    out(_line(cloud.name, variant, cloud.metrics(best[2]), total, _describe(best[1])), flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clouds", default="bunny:0.25,bunny:0.5,bunny:1,bunny:2,torus:1,cap:1")
    parser.add_argument("--variants", default="default,blend")
    parser.add_argument("--ks", default="30,50,100,200")
    parser.add_argument("--shape-points", type=int, default=20000)
    parser.add_argument("--width", type=float, default=0.6, help="of the _w distance weights")
    parser.add_argument(
        "--blend-power", default=None, help="passed on (blend_power; comma-separated: candidates)"
    )
    parser.add_argument(
        "--heldout-powers", default="2,1,0.5", help="of the blend_heldout_powers variant"
    )
    parser.add_argument("--degree", default=None, help="passed on (1, 2, auto)")
    parser.add_argument("--n-passes", default=None, help="passed on (1, 2, auto)")
    args = parser.parse_args(argv)
    ks = [int(k) for k in args.ks.split(",")]
    WIDTH[0] = args.width
    POWERS[:] = [float(p) for p in args.heldout_powers.split(",")]
    extra = {}
    if args.degree is not None:
        extra["degree"] = args.degree if args.degree == "auto" else int(args.degree)
    if args.blend_power is not None:
        if args.blend_power == "auto":
            extra["blend_power"] = "auto"
        else:
            powers = tuple(float(p) for p in args.blend_power.split(","))
            extra["blend_power"] = powers[0] if len(powers) == 1 else powers
    if args.n_passes is not None:
        extra["n_passes"] = args.n_passes if args.n_passes == "auto" else int(args.n_passes)
    print(
        f"{'cloud':<24} {'variant':<16} {'surface':>7} {'rms/h':>7} {'vertex':>7} "
        f"{'time s':>8}  chosen"
    )
    for spec in args.clouds.split(","):
        cloud = cloud_from_spec(spec, args.shape_points)
        for variant in args.variants.split(","):
            run_variant(cloud, variant, ks, extra)
    print("(surface: mean distance to the clean surface, smoothed / noisy; rms/h in units of h;")
    print(" vertex: mean distance to each point's clean position, smoothed / noisy)")


if __name__ == "__main__":
    main()
