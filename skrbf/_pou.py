"""Partition-of-unity thin plate splines: local exact splines, blended.

For many points with fine detail: the domain is covered by overlapping
patches (:mod:`skrbf._core._patches`), an exact thin plate spline is fitted
on each, and the fits are blended with smooth, compactly supported weights
(:mod:`skrbf._core._blend`). The cost is linear in the number of samples.
"""

import warnings
from math import ceil
from numbers import Integral, Real
from typing import NamedTuple

import numpy as np
from joblib import effective_n_jobs
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils._param_validation import StrOptions
from sklearn.utils.parallel import Parallel, delayed
from sklearn.utils.validation import check_is_fitted, validate_data

from ._core._blend import (
    WEIGHT_FUNCTIONS,
    BlendAccumulator,
    blend,
    blended_criteria,
    normalize_weights,
)
from ._core._bootstrap import losses_per_column
from ._core._fit import (
    MAX_QUERY_RADIUS,
    Normalization,
    check_target_magnitude,
    check_unisolvent,
    normalize,
    rho_to_normalized,
    rho_to_user,
    unrepresentable_grid_error,
)
from ._core._kernel import (
    default_n_threads,
    n_polynomial_terms,
    ordered_map,
    single_blas_thread,
)
from ._core._memory import check_memory
from ._core._patches import (
    LocalFrames,
    PatchFits,
    PatchPath,
    build_cover,
    check_patches_unisolvent,
    covering_patches,
    evaluate_patches,
    evaluation_subset,
    local_frames,
    patch_block_bytes,
    patch_decompose,
    patch_fits,
    patch_path,
    patch_solve,
    query_weights,
)
from ._core._path import rho_grid_from_spectrum
from ._core._rho_cv import CRITERIA, DEFAULT_N_RHOS, best_index, rank_errors
from ._core._tolerances import RCOND_WARN
from ._dask import is_dask_array
from ._dask import predict as predict_dask
from ._input import LOSS_CONSTRAINT, NumberInterval, check_rhos, prepare_fit_input
from .exceptions import ConditioningWarning

__all__ = ["PartitionOfUnityTPSCV", "PartitionOfUnityTPSRegressor"]

#: Scratch budget of one task: patches per task so that the stacked kernel
#: matrices hold at most this many entries (fixed, so results do not depend
#: on ``n_jobs``).
_TASK_ENTRIES = 2**19
#: Queries per block of ``predict`` (bounded memory).
_QUERY_BLOCK = 2**16
#: Patches whose spectra give the default rho grid (spread over the data).
_GRID_PATCHES = 32
#: Largest store of every patch's spline at every rho of the grid (bytes).
_STORE_BYTES = 2**28

_COMMON_CONSTRAINTS = {
    "patch_size": [NumberInterval(Integral, 2, None, closed="left")],
    "overlap": [NumberInterval(Real, 1, None, closed="left")],
    "degree": [NumberInterval(Integral, 1, 2, closed="both")],
    "weight": [StrOptions(set(WEIGHT_FUNCTIONS))],
    "n_jobs": [Integral, None],
}


class _Model(NamedTuple):
    """Everything ``predict`` needs (patch coordinates, splines)."""

    norm: Normalization  # global: locations -> well-scaled coordinates
    centers: np.ndarray  # (P, d) patch centres, global normalised coordinates
    radii: np.ndarray  # (P,)
    frames: LocalFrames  # per patch, from global normalised coordinates
    members_local: np.ndarray  # (P, n, d)
    coef: np.ndarray  # (P, n, t)
    poly_coef: np.ndarray  # (P, m, t)
    degree: int
    weight: str


class _Prepared(NamedTuple):
    """Validated data, the cover and each patch's local problem."""

    inp: object  # FitInput
    norm: Normalization
    cover: object  # Cover
    frames: LocalFrames
    Xl: np.ndarray  # (P, n, d) members in patch coordinates
    yl: np.ndarray  # (P, n, t) members' weight-averaged targets
    dl: np.ndarray | None  # (P, n) sqrt of the members' weights, None if all 1
    W: np.ndarray  # (P, n) normalised blend weights at the members
    per_task: int  # patches per task (fixed: results independent of n_jobs)


class _Data(NamedTuple):
    """Validated input, normalised once."""

    inp: object  # FitInput
    norm: Normalization
    Xg: np.ndarray  # (G, d) distinct locations, normalised


def _gather(X, y, sample_weight):
    """The dask arrays among ``X``, ``y``, ``sample_weight`` computed (in one graph).

    The cover is a k-d tree of all distinct locations and each patch gathers
    its members' targets, so the data are brought to this process (on a
    ``distributed`` cluster the chunks are computed on the workers); the fit
    is then the in-memory one.
    """
    arrays = [X, y, sample_weight]
    lazy = [i for i, a in enumerate(arrays) if is_dask_array(a)]
    if lazy:
        import dask

        for i, value in zip(lazy, dask.compute(*(arrays[i] for i in lazy)), strict=True):
            arrays[i] = value
    return arrays


def _validate(est, X, y, sample_weight, patch_sizes):
    X, y, sample_weight = _gather(X, y, sample_weight)
    inp = prepare_fit_input(est, X, y, sample_weight)
    m = n_polynomial_terms(inp.X.shape[1], est.degree)
    small = [p for p in patch_sizes if p <= m]
    if small:
        raise ValueError(
            f"patch_size={small[0]} is too small: a degree-{est.degree} thin plate "
            f"spline in {inp.X.shape[1]} dimension(s) has {m} polynomial terms, so each "
            f"patch needs more than {m} points; use patch_size >= {m + 1} (a few times "
            "more is better)."
        )
    norm = normalize(inp.centers)
    Xg = norm.apply(inp.centers)
    check_unisolvent(Xg, est.degree)
    return _Data(inp, norm, Xg)


def _prepare(est, data, patch_size, undetermined=False):
    """The cover of ``patch_size`` and each patch's local problem.

    A patch whose points do not determine the polynomial is a ``ValueError``,
    or, with ``undetermined=True``, gives ``None``.
    """
    inp, norm, Xg = data
    cover = build_cover(Xg, patch_size, float(est.overlap), est.weight)
    Xm = np.take(Xg, cover.members, axis=0)
    frames = local_frames(Xm)
    Xl = (Xm - frames.shift[:, None, :]) / frames.scale[:, None, None]
    bad = check_patches_unisolvent(Xl, est.degree)
    if bad >= 0 and undetermined:
        return None
    if bad >= 0:
        raise ValueError(
            f"The {patch_size} points of patch {bad} (around "
            f"{norm.shift + norm.scale * cover.centers[bad]}) do not determine a "
            f"polynomial of degree {est.degree}: they lie (numerically) on a line or "
            "plane of lower dimension (as on survey lines, where a patch must reach "
            "beyond its own line). Increase patch_size"
            + (", use degree=1" if est.degree == 2 else "")
            + ' or use PartitionOfUnityTPSCV(patch_size="auto"), which grows the patches '
            "until each determines the polynomial."
        )
    G = inp.centers.shape[0]
    W, _ = normalize_weights(cover.members, cover.weights, G)
    yl = np.take(inp.y_centers, cover.members, axis=0)
    unit = bool(np.all(inp.w_centers == 1.0))
    dl = None if unit else np.sqrt(inp.w_centers[cover.members])
    n = cover.members.shape[1]
    per_task = max(1, _TASK_ENTRIES // (n * n))
    return _Prepared(inp, norm, cover, frames, Xl, yl, dl, W, per_task)


def _check_patch_memory(est, prep, patch_size, n_rhos, solve=False):
    """Raise a ``ValueError`` naming ``patch_size`` when the patch fits exceed the budget.

    The blocks computed at once (one per worker: joblib's with ``n_jobs``
    resolving to more than one, else skrbf's threads, as :func:`_parallel`
    runs them; at most every block) times one block's peak
    (:func:`~._core._patches.patch_block_bytes`: the decompositions along
    ``n_rhos`` rhos, or ``solve``: Cholesky solves), against
    :func:`~._core._memory.check_memory`'s budget, as the exact spline's.
    """
    P, n = prep.cover.members.shape
    per = min(prep.per_task, P)
    jobs = effective_n_jobs(est.n_jobs)
    at_once = min(ceil(P / per), default_n_threads() if jobs == 1 else jobs)
    m = n_polynomial_terms(prep.Xl.shape[2], est.degree)
    block = patch_block_bytes(
        per, n, m, prep.yl.shape[2], n_rhos, weighted=prep.dl is not None, solve=solve
    )
    G = prep.inp.centers.shape[0]
    if P == 1:
        layout = f"one patch of all {G} distinct points: the exact spline"
    else:
        layout = (
            f"{P} patches of {n} of the {G} distinct points, {at_once} block(s) of "
            f"{per} patch(es) at once"
        )
    check_memory(
        at_once * block,
        what=f"The partition-of-unity fit with patch_size={patch_size} ({layout})",
        hint=(
            "use a smaller patch_size"
            + (", fewer parallel blocks (n_jobs, threadpoolctl)" if at_once > 1 else "")
            + " or, for one global spline, ThinPlateSplineRegressor(n_basis=k)"
        ),
    )


class _Evaluation(NamedTuple):
    """One cover's criteria along its grid and its choice (CV)."""

    rhos: np.ndarray
    errors: dict
    dof: np.ndarray
    best: int  # grid index chosen (global choice)
    error: float  # the criterion of the chosen fit
    patch_rhos: np.ndarray  # (P,)
    coef: object  # (Pe, n, t) at the chosen rhos when stored, else None
    poly_coef: object
    rcond: object
    patches: np.ndarray  # (Pe,) the patches decomposed (those of coef)
    resolved: bool  # the choice is told apart from every rho far from it (see choice_resolved)
    per_patch_wins: bool  # "auto": the cross-fitted per-patch rhos beat the global one
    evidence: object  # (sample locations (n,), per-sample terms (n, R)) of the global choice


#: ``patch_size="auto"``: the first size (at least 3 times the number of
#: polynomial terms), the effective degrees of freedom a patch should carry,
#: the growth factor once a larger size has improved the criterion, the
#: largest size tried, the most sizes evaluated and the budget of the fit
#: (distinct locations times patch size squared, see :func:`auto_cap`).
AUTO_START = 100
AUTO_PATCH_DOF = 30.0
AUTO_GROWTH = 1.6
AUTO_MAX = 1000
AUTO_STEPS = 5
AUTO_BUDGET = 1e9


def auto_cap(n_locations):
    """The largest size ``patch_size="auto"`` tries for ``n_locations`` distinct points.

    A fit costs about ``overlap * n_locations * patch_size**2`` (kernel
    entries and Cholesky flops: ``overlap * n_locations / patch_size``
    systems of order ``patch_size``), so the sizes are capped at
    ``sqrt(AUTO_BUDGET / n_locations)`` (the cost of 100-point patches over
    10^5 points), at most :data:`AUTO_MAX` and at least :data:`AUTO_START`:
    small data sets may grow their patches towards the exact spline, large
    ones keep the cost of the first size (linear in ``N``).
    """
    return int(max(AUTO_START, min(AUTO_MAX, (AUTO_BUDGET / max(n_locations, 1)) ** 0.5)))


def _grown_size(size, dof_fraction, n_locations, n_evaluated):
    """The next size ``patch_size="auto"`` evaluates (``[]``: stop).

    Called after ``size`` (the ``n_evaluated``-th size) improved the
    criterion. A patch of ``size`` points whose blended fit spends
    ``dof_fraction`` effective degrees of freedom per point carries
    ``size * dof_fraction`` of them: few (heavy smoothing: a smooth surface
    or much noise) mean the patch is only a few of the smoother's
    bandwidths wide, so its spline is biased towards a local plane. The
    next size carries about :data:`AUTO_PATCH_DOF`; once a larger size has
    improved the criterion (``n_evaluated > 1``) it is also at least
    :data:`AUTO_GROWTH` times larger (the criterion, not the rule of thumb,
    decides when to stop). It is at most :func:`auto_cap` points, and all
    of them (one patch: the exact spline) when that is every location; it
    is tried only if at least 25% larger, and at most :data:`AUTO_STEPS`
    sizes are evaluated. The caller keeps the size with the best criterion
    and stops as soon as a larger one does not improve it.
    """
    if n_evaluated >= AUTO_STEPS or size >= n_locations or not dof_fraction > 0:
        return []
    target = ceil(AUTO_PATCH_DOF / dof_fraction)
    if n_evaluated > 1:
        target = max(target, ceil(AUTO_GROWTH * size))
    new = min(target, auto_cap(n_locations))
    if new >= n_locations:
        new = n_locations
    return [int(new)] if new >= 1.25 * size else []


#: ``n_select="auto"``: the first number of evaluation points, the most
#: (doubling in between, and at most a quarter of the distinct locations), how far
#: (a factor in rho) a rival of the chosen rho must be for the choice to be
#: unresolved, and the standard errors within which a rival's criterion
#: counts as indistinguishable.
SELECT_START = 2500
SELECT_MAX = 10000
SELECT_SPAN = 4.0
SELECT_Z = 2.0


#: ``rho_selection="auto"``: per-patch rhos need every patch's rho path, so
#: they are taken only where that is at most this many times the patches the
#: evaluation decomposed (every patch, or at least a third of them).
PER_PATCH_COST = 3.0


def choice_resolved(terms, rhos, best):
    """Whether the grid choice ``best`` is told apart from every rho far from it.

    ``terms`` ``(n, R)``: per-sample terms whose mean is the criterion at
    each rho (leave-one-out losses; for GCV the squared residuals scaled by
    ``(1 - dof / n)**-2``). A rho more than :data:`SELECT_SPAN` times
    larger or smaller than ``rhos[best]`` (every positive one when that is
    0) is a rival when its mean paired difference to the choice,
    ``mean(terms[:, j] - terms[:, best])``, is below :data:`SELECT_Z`
    standard errors of that mean: then the evaluation points cannot tell
    the two apart (a flat criterion, as on smooth data), and the choice is
    unresolved. Non-finite columns (GCV at ``rho = 0``) are no rivals.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf._pou import choice_resolved
    >>> rng = np.random.default_rng(0)
    >>> rhos = np.array([1e-3, 1e-2, 1e-1, 1.0])
    >>> base = rng.uniform(size=(400, 1))
    >>> sharp = base + np.array([0.5, 0.2, 0.0, 0.4])
    >>> flat = base + 0.01 * rng.standard_normal((400, 4))
    >>> choice_resolved(sharp, rhos, 2), choice_resolved(flat, rhos, 2)
    (True, False)
    """
    terms = np.asarray(terms, dtype=float)
    rhos = np.asarray(rhos, dtype=float)
    n = terms.shape[0]
    if n < 2:
        return True
    rho = rhos[best]
    far = (rhos > SELECT_SPAN * rho) | (rhos < rho / SELECT_SPAN) if rho > 0 else rhos > 0
    finite = np.isfinite(terms).all(axis=0)
    rivals = np.flatnonzero(far & finite)
    if rivals.size == 0:
        return True
    diff = _unit_scale(terms[:, rivals] - terms[:, [best]])
    mean = diff.mean(axis=0)
    se = diff.std(axis=0, ddof=1) / np.sqrt(n)
    return bool(np.all(mean > SELECT_Z * se))


def criterion_terms(criterion, loss, y, w, fitted, loo, dof, rhos):
    """Per-sample terms ``(n, R)`` whose mean over the samples is the criterion.

    ``"loo"``: each sample's leave-one-out loss; ``"gcv"``: its weighted
    squared residual over ``(1 - dof / n)**2`` (NaN at ``rho = 0``), whose
    mean is the blended GCV. ``y`` ``(n, t)``, ``w`` ``(n,)``, ``fitted`` and
    ``loo`` ``(n, R, t)``, ``dof`` and ``rhos`` ``(R,)``. Paired differences
    of these terms between two fits on the same samples tell whether one
    criterion is lower than the other by more than the samples' noise
    (:func:`choice_resolved`, :func:`significantly_lower`).
    """
    if criterion == "loo":
        return losses_per_column(loss, y, loo)
    resid = np.square(y[:, None, :] - fitted).mean(axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(rhos > 0, (1.0 - dof / y.shape[0]) ** -2, np.nan)
    return w[:, None] * resid * factor


def significantly_lower(terms, reference):
    """Whether the criterion of ``terms`` is below that of ``reference`` beyond noise.

    ``terms`` and ``reference`` ``(n,)``: per-sample criterion terms of two
    fits on the same samples (:func:`criterion_terms`). True when their mean
    paired difference ``mean(reference - terms)`` is more than
    :data:`SELECT_Z` standard errors of that mean above zero (the test of
    :func:`choice_resolved`).

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf._pou import significantly_lower
    >>> rng = np.random.default_rng(0)
    >>> ref = rng.uniform(size=500)
    >>> noise = 0.05 * rng.standard_normal(500)
    >>> significantly_lower(ref - 0.02 + noise, ref), significantly_lower(ref + noise, ref)
    (True, False)
    """
    diff = np.asarray(reference, dtype=float) - np.asarray(terms, dtype=float)
    diff = diff[np.isfinite(diff)]
    if diff.size < 2:
        return False
    diff = _unit_scale(diff)
    return bool(diff.mean() > SELECT_Z * diff.std(ddof=1) / np.sqrt(diff.size))


def _unit_scale(a):
    """``a`` over its largest magnitude (the z statistics are scale-free; no overflow)."""
    top = np.abs(a).max(initial=0.0)
    return a / top if top > 0 else a


def _chunks(patches, per_task):
    """Blocks of the patch indices ``patches``, one per task."""
    return [patches[s : s + per_task] for s in range(0, patches.size, per_task)]


def _local_rhos(rhos, prep):
    """Rhos ``(P, R)`` (units of ``X``, per patch) in each patch's own units.

    ``rho / (scale * scale_p)**2`` with ``scale`` the global and ``scale_p``
    the patch's length (:func:`~skrbf._core._fit.rho_to_normalized` for the
    global step), clipped to the largest double.
    """
    rho_g = rho_to_normalized(np.asarray(rhos, dtype=float), prep.norm.scale)
    with np.errstate(over="ignore"):
        out = rho_g / np.square(prep.frames.scale)[:, None]
    return np.minimum(out, np.finfo(float).max)


def _parallel(n_jobs, tasks):
    """Results of the ``(function, args)`` tasks, yielded in task order, whatever runs them.

    When joblib would run the blocks one after another (``n_jobs`` or the
    ``joblib.parallel_config`` in force resolve to one worker), they run on
    skrbf's own threads instead (:func:`~._core._kernel.ordered_map` on
    :func:`~._core._kernel.default_n_threads` threads: the process's CPUs,
    at most the BLAS thread limit in force), the way BLAS would use the
    cores: the kernels (numpy, scipy's ``pdist``) and the batched LAPACK
    calls release the GIL, and each block runs BLAS on one thread.
    Otherwise joblib's workers run them.
    """
    if effective_n_jobs(n_jobs) == 1:
        return ordered_map(_call, tasks, default_n_threads())
    return Parallel(n_jobs=n_jobs, return_as="generator")(delayed(f)(*a) for f, a in tasks)


def _call(task):
    func, args = task
    return func(*args)


def _task_path(Xl, yl, dl, rhos_n, degree, with_coef):
    with single_blas_thread():
        return patch_path(Xl, yl, dl, rhos_n, degree, with_coef=with_coef)


def _task_decompose(Xl, yl, dl, degree):
    with single_blas_thread():
        return patch_decompose(Xl, yl, dl, degree)


def _path_of(sp, yl, dl, rhos_n, degree, with_coef):
    """:func:`patch_path` of patches decomposed already (``sp``, one BLAS thread as the tasks)."""
    with single_blas_thread():
        return patch_path(None, yl, dl, rhos_n, degree, with_coef=with_coef, spectral=sp)


def _grid_patches(P):
    """Up to :data:`_GRID_PATCHES` of ``P`` patches, spread evenly over them (sorted)."""
    return np.unique(np.linspace(0, P - 1, min(P, _GRID_PATCHES)).round().astype(int))


def _rows(blocks, keep):
    """``(indices, arrays)`` blocks restricted to the indices in ``keep`` (sorted); empty dropped.

    ``arrays``: a (nested) named tuple of arrays with the patches along their
    first axis (``None`` fields stay ``None``).
    """

    def take(a, sel):
        if a is None:
            return None
        if isinstance(a, tuple):
            return type(a)(*(take(b, sel) for b in a))
        return a[sel]

    out = []
    for idx, arrays in blocks:
        sel = np.isin(idx, keep)
        if sel.all():
            out.append((idx, arrays))
        elif sel.any():
            out.append((idx[sel], take(arrays, sel)))
    return out


def _task_fit(Xl, yl, dl, rho_n, degree):
    with single_blas_thread():
        if np.all(rho_n > 0) and Xl.shape[1] > n_polynomial_terms(Xl.shape[2], degree):
            # Batched Cholesky solves of the projected systems (no condition
            # estimate: G + rho I with rho > 0). Not for patches of as many
            # points as polynomial terms (no kernel part to solve).
            coef, poly = patch_solve(Xl, yl, dl, rho_n, degree)
            return PatchFits(coef, poly, None, None)
        # Interpolation: the eigendecomposition, with condition numbers.
        return patch_fits(Xl, yl, dl, rho_n, degree)


def _index(j, ndim):
    """Per-patch grid indices ``(c,)`` shaped to pick axis 2 of a ``(c, n, R, ...)`` array."""
    return j.reshape((-1, 1, 1) + (1,) * (ndim - 3))


def _sub(a, idx):
    return None if a is None else a[idx]


def _path_tasks(est, prep, patches, rhos_n, with_coef, known=None):
    """The path of every patch in ``patches``: ``(indices, PatchPath)`` in a fixed order.

    The blocks are those of ``patches`` whatever ``known`` holds (``{patch:
    (PatchPath, row)}``: paths computed already), so the blend adds the same
    blocks in the same order: each patch's path does not depend on the
    patches it is stacked with, and a block's task solves only its patches
    not known.
    """
    known = known or {}
    chunks = _chunks(patches, prep.per_task)
    todo = [idx[~np.isin(idx, list(known))] if known else idx for idx in chunks]
    tasks = (
        (
            _task_path,
            (prep.Xl[idx], prep.yl[idx], _sub(prep.dl, idx), rhos_n[idx], est.degree, with_coef),
        )
        for idx in todo
        if idx.size
    )
    results = _parallel(est.n_jobs, tasks)
    for idx, rest in zip(chunks, todo, strict=True):
        res = next(results) if rest.size else None
        if rest.size < idx.size:  # some of the block known: its rows in block order
            where = {p: (res, r) for r, p in enumerate(rest.tolist())}
            rows = [known[p] if p in known else where[p] for p in idx.tolist()]
            res = PatchPath(
                *(
                    None if f is None else np.stack([getattr(a, name)[r] for a, r in rows])
                    for name, f in zip(PatchPath._fields, rows[0][0], strict=True)
                )
            )
        yield idx, res


def _warn_conditioning(rcond, stacklevel):
    """One :class:`ConditioningWarning` for the patch systems below ``RCOND_WARN``."""
    bad = rcond < RCOND_WARN
    if bad.any():
        warnings.warn(
            f"{int(bad.sum())} of {rcond.size} patch systems are "
            f"{'numerically singular' if np.any(rcond[bad] == 0) else 'ill-conditioned'} "
            f"(smallest rcond ~ {rcond.min():.1e}); where singular, a truncated "
            "eigendecomposition (minimum-norm solution) was used. Fitted values may be "
            "inaccurate. Use rho > 0, or merge near-duplicate points.",
            ConditioningWarning,
            stacklevel=stacklevel,
        )


def _model(est, prep, coef, poly):
    return _Model(
        prep.norm,
        prep.cover.centers,
        prep.cover.radii,
        prep.frames,
        prep.Xl,
        coef,
        poly,
        est.degree,
        est.weight,
    )


def _fit_model(est, prep, rho_per_patch, known=None):
    """Fit every patch at its rho (user units, ``(P,)``); warn if ill-conditioned.

    ``known``: ``(patches, coef, poly_coef)`` of patches already fitted at
    their rho (by the criteria's decompositions); the others are solved.
    """
    P, n = prep.Xl.shape[:2]
    rho_n = _local_rhos(np.asarray(rho_per_patch, dtype=float)[:, None], prep)[:, 0]
    todo = np.arange(P) if known is None else np.setdiff1d(np.arange(P), known[0])
    chunks = _chunks(todo, prep.per_task)
    tasks = (
        (_task_fit, (prep.Xl[idx], prep.yl[idx], _sub(prep.dl, idx), rho_n[idx], est.degree))
        for idx in chunks
    )
    m = n_polynomial_terms(prep.Xl.shape[2], est.degree)
    coef = np.empty((P, n, prep.yl.shape[2]))
    poly = np.empty((P, m, prep.yl.shape[2]))
    if known is not None:
        coef[known[0]], poly[known[0]] = known[1], known[2]
    rcond = []
    for idx, res in zip(chunks, _parallel(est.n_jobs, tasks), strict=True):
        coef[idx], poly[idx] = res.coef, res.poly_coef
        if res.rcond is not None:
            rcond.append(res.rcond)
    if rcond:
        _warn_conditioning(np.concatenate(rcond), stacklevel=5)
    return _model(est, prep, coef, poly)


def _predict(model, Xg):
    """Blended predictions ``(Q, t)`` at queries in global normalised coordinates."""
    Q = Xg.shape[0]
    out = np.empty((Q, model.coef.shape[-1]))
    for start in range(0, Q, _QUERY_BLOCK):
        xq = Xg[start : start + _QUERY_BLOCK]
        patch, query, w = query_weights(model.centers, model.radii, xq, model.weight)
        vals = evaluate_patches(
            model.members_local,
            model.coef,
            model.poly_coef,
            model.degree,
            model.frames,
            patch,
            np.take(xq, query, axis=0),
        )
        out[start : start + xq.shape[0]] = blend(query, w, vals, xq.shape[0])
    return out


def _n_targets(est):
    return None if est._y_1d else est._model.coef.shape[-1]


class _PoUBase(RegressorMixin, BaseEstimator):
    """Shared fitted-state handling and ``predict``."""

    def _set_common(self, prep, model):
        inp = prep.inp
        self._model = model
        self._y_1d = inp.y_1d
        scale = prep.norm.scale
        self.n_patches_ = int(model.centers.shape[0])
        self.patch_centers_ = prep.norm.shift + scale * model.centers
        self.patch_radii_ = scale * model.radii
        self.n_repair_patches_ = int(prep.cover.n_repair)

    def _queries(self, X):
        check_is_fitted(self, "_model")
        X = validate_data(self, X, reset=False, dtype=np.float64)
        with np.errstate(over="ignore", invalid="ignore"):
            Xg = self._model.norm.apply(X)
            radius = np.abs(Xg).max(axis=1) if Xg.size else np.zeros(X.shape[0])
        far = ~(radius <= MAX_QUERY_RADIUS)
        if np.any(far):
            i = int(np.flatnonzero(far)[0])
            raise ValueError(
                f"The prediction at query point {i} cannot be represented: it lies more "
                f"than {MAX_QUERY_RADIUS:.0e} training spans from the training centroid, "
                "where the kernel r^2 log r overflows a double."
            )
        return Xg

    def predict(self, X):
        """Predict with the blended surface.

        Parameters
        ----------
        X : array-like or dask array of shape (n_queries, n_features)
            Query points (anywhere: the surface is continuous everywhere).

        Returns
        -------
        ndarray or dask array of shape (n_queries,) or (n_queries, n_targets)
            The blended surface at ``X``; for a dask array, a dask array of
            the same row chunks (each chunk predicted by a task, nothing
            computed until asked).
        """
        if is_dask_array(X):
            return predict_dask(self, X, _n_targets, attributes="_model")
        Xg = self._queries(X)
        with np.errstate(over="ignore", invalid="ignore"):
            out = _predict(self._model, Xg)
        bad = ~np.isfinite(out).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"The prediction at query point {i} cannot be represented: it lies so far "
                "from the patches (in units of their radii) that the kernel r^2 log r "
                "overflows a double."
            )
        return out[:, 0] if self._y_1d else out

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.input_tags.sparse = False
        return tags


_PATCH_SIZE = """
    patch_size : int, default=100
        Number of (distinct) training points each patch's exact spline is
        fitted to. Every patch has this size; its weight's support is the
        ball around its centre through its farthest member. Smaller patches
        follow finer detail and cost less per point (``O(patch_size**2)``
        per sample); more than the number of distinct points gives one
        patch: the exact :class:`ThinPlateSplineRegressor`.
"""

_PATCH_SIZES = """
    patch_size : "auto", int or array-like of int, default="auto"
        Number of (distinct) training points each patch's exact spline is fitted to
        (see :class:`PartitionOfUnityTPSRegressor`). A list (tuple, 1-d array) gives
        candidates, in increasing order: each is evaluated along its whole rho path
        on the same evaluation points, and the pair ``(patch_size, rho)`` with the
        best criterion is chosen. Larger patches approach the global spline on
        smooth data (a size above the number of distinct points is the exact
        spline); smaller ones follow finer detail at less cost. ``"auto"``: start
        with 100 points (at least 3 times the polynomial's terms), grown 1.6 times
        at a time (up to every point) while some patch does not determine the
        polynomial (points on lines: survey lines, scan lines); while the last size
        improved the criterion, try the size at which a patch carries about 30
        effective degrees of freedom (the blended fit's per-point dof at its chosen
        rho, times the size), and after a larger size improved it at least 1.6 times
        the last size; only if at least 25% larger, at most ``sqrt(1e9 / G)`` points
        for ``G`` distinct locations (a bounded cost: 100 at ``G >= 10**5``) and
        1000 (or every point: the exact spline), five sizes at most, none whose
        patch fits exceed the memory budget (see ``fit``); keep the best. Heavy
        smoothing (smooth data, much noise) so gets larger patches where they are
        affordable, fine detail stays at 100.
"""

_SHARED_PARAMETERS = """
    overlap : float, default=2.5
        About how many patches each point belongs to (``>= 1``): the k-d
        tree's cells hold at most ``ceil(patch_size / overlap)`` points, one
        patch per cell. More overlap blends more fits (smoother transitions,
        less variance) at proportionally more cost.
    degree : {1, 2}, default=1
        Degree of each patch spline's polynomial part.
    weight : {"quartic", "wendland"}, default="quartic"
        The patch weight ``phi(q)`` of the distance ``q`` from the patch
        centre over its radius: ``(1 - q**2)**2`` (C^1 at the rim) or
        Wendland's C^2 ``(1 - q)**4 (4 q + 1)``.
    n_jobs : int, default=None
        joblib workers over blocks of patches. ``None`` means 1 unless in a
        ``joblib.parallel_config`` context; ``-1`` means all processors.
        When that is one worker, the blocks run on skrbf's own threads, as
        BLAS does: one per CPU, at most the BLAS thread limit in force
        (``threadpoolctl.threadpool_limits(1)`` keeps them on one). The
        blocks are fixed and their results added in order, so results are
        identical for every ``n_jobs``, and under joblib's Dask backend (the
        blocks then run as tasks on the cluster's workers).
"""


_SHARED_ATTRIBUTES = """
    n_patches_ : int
        Number of patches.
    patch_centers_ : ndarray of shape (n_patches, n_features)
        Patch centres (units of ``X``).
    patch_radii_ : ndarray of shape (n_patches,)
        Radii of the patches' weight supports (``inf``: one patch).
    n_repair_patches_ : int
        Patches added (centred on a training point) because no cell's patch
        held that point well inside its support.
    n_features_in_ : int
        Number of features seen during fit.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of features seen during fit; only defined when ``X`` has
        feature names that are all strings.
"""


_NOTES = """
    The data are normalised once (shift and one scale); distinct locations
    (exact duplicates merged, weights summed, targets weight-averaged) are
    split by a k-d tree into cells adapted to the density; each cell's
    patch is its ``patch_size`` nearest locations, fitted as an exact thin
    plate spline in its own shifted and scaled coordinates, with ``rho`` in
    the units of ``X`` (so one ``rho`` means one smoothing functional
    everywhere). The blended surface is
    ``s(x) = sum_p W_p(x) s_p(x)`` with ``W_p = w_p / sum_q w_q`` and
    ``w_p(x) = phi(|x - c_p| / r_p)``: as smooth as the weights and the
    patch splines wherever some patch holds ``x`` at ``q**2 <= 0.81``
    (every training point, by construction); elsewhere (outside the data)
    the supports are dilated just enough that some weight is positive, so
    the surface is continuous everywhere. Patches are decomposed in stacks
    of equal size (batched LAPACK), in blocks of bounded memory, under
    joblib. Cost: about ``overlap * N / patch_size`` patch systems of order
    ``patch_size``, i.e. linear in ``N``; ``predict`` evaluates about
    ``overlap`` patches per query.
"""


class PartitionOfUnityTPSRegressor(_PoUBase):
    __doc__ = (
        """Partition-of-unity thin plate spline smoother for a fixed rho.

    Overlapping patches adapted to the data density each get an exact thin
    plate spline (the smoother of :class:`ThinPlateSplineRegressor`) of
    their points; the patch splines are blended with smooth, compactly
    supported weights into one continuous surface. For large ``N`` with
    detail finer than a global rank-reduced basis can follow; cost linear
    in ``N``. :class:`PartitionOfUnityTPSCV` chooses ``rho``.

    Read more in the :ref:`User Guide <local_n>`.

    Parameters
    ----------
    rho : float, default=0.0
        Smoothing parameter of every patch, ``>= 0``, in the units of
        :class:`ThinPlateSplineRegressor` (length squared). ``0``
        interpolates: each patch does, so the blend does too.
"""
        + _PATCH_SIZE
        + _SHARED_PARAMETERS
        + """
    Attributes
    ----------"""
        + _SHARED_ATTRIBUTES
        + """
    See Also
    --------
    PartitionOfUnityTPSCV : Chooses rho by criteria of the blended surface.
    ThinPlateSplineRegressor : The exact (global) spline.

    Notes
    -----"""
        + _NOTES
        + """
    Examples
    --------
    >>> import numpy as np
    >>> from skrbf import PartitionOfUnityTPSRegressor, ThinPlateSplineRegressor
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(size=(2000, 2))
    >>> y = np.sin(8 * X[:, 0]) * np.cos(6 * X[:, 1])
    >>> pou = PartitionOfUnityTPSRegressor(rho=1e-6, patch_size=60).fit(X, y)
    >>> pou.n_patches_ > 50
    True
    >>> Xt = rng.uniform(0.1, 0.9, size=(5, 2))
    >>> err = pou.predict(Xt) - np.sin(8 * Xt[:, 0]) * np.cos(6 * Xt[:, 1])
    >>> bool(np.abs(err).max() < 1e-2)
    True

    With one patch holding every point it is the exact spline:

    >>> one = PartitionOfUnityTPSRegressor(rho=1e-3, patch_size=50).fit(X[:40], y[:40])
    >>> tps = ThinPlateSplineRegressor(rho=1e-3).fit(X[:40], y[:40])
    >>> bool(np.allclose(one.predict(Xt), tps.predict(Xt), rtol=1e-9, atol=1e-12))
    True
    """
    )

    _parameter_constraints: dict = {
        "rho": [NumberInterval(Real, 0, None, closed="left")],
        **_COMMON_CONSTRAINTS,
    }

    def __init__(
        self, rho=0.0, *, patch_size=100, overlap=2.5, degree=1, weight="quartic", n_jobs=None
    ):
        self.rho = rho
        self.patch_size = patch_size
        self.overlap = overlap
        self.degree = degree
        self.weight = weight
        self.n_jobs = n_jobs

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, sample_weight=None):
        """Fit every patch spline and the blend.

        Parameters
        ----------
        X : array-like or dask array of shape (n_samples, n_features)
            Training points. Dask arrays (here and for ``y`` and
            ``sample_weight``) are computed and gathered to this process:
            the cover needs every location.
        y : array-like of shape (n_samples,) or (n_samples, n_targets)
            Targets.
        sample_weight : array-like of shape (n_samples,), default=None
            Non-negative weights (zero-weight samples are ignored).

        Returns
        -------
        self : PartitionOfUnityTPSRegressor
            The fitted smoother.

        Raises
        ------
        ValueError
            For bad input (as :class:`ThinPlateSplineRegressor`), a
            ``patch_size`` not above the number of polynomial terms, a
            patch whose points do not determine the polynomial, or patch
            fits beyond the memory budget (:ref:`memory_budget`, as the
            exact spline's; one patch of every point is the exact spline),
            before they are allocated.
        """
        data = _validate(self, X, y, sample_weight, [self.patch_size])
        prep = _prepare(self, data, self.patch_size)
        P, n = prep.cover.members.shape
        solve = self.rho > 0 and n > n_polynomial_terms(prep.Xl.shape[2], self.degree)
        _check_patch_memory(self, prep, self.patch_size, 1, solve=solve)
        model = _fit_model(self, prep, np.full(P, float(self.rho)))
        self._set_common(prep, model)
        return self


class PartitionOfUnityTPSCV(_PoUBase):
    __doc__ = (
        """Partition-of-unity thin plate spline with rho chosen over a path.

    The surface of :class:`PartitionOfUnityTPSRegressor`; ``rho`` is chosen
    over a whole grid by a criterion *of the blended surface*, from one
    eigendecomposition per patch (every rho of the grid at matrix-vector
    cost):

    - ``"loo"``: exact leave-one-out error of the blended smoother,
      ``mean_i loss(y_i, sum_p W_p(x_i) loo_p(i))`` with ``loo_p(i)`` patch
      ``p``'s exact leave-one-out prediction (Rippa's rule). With the patch
      geometry held fixed this is exactly the blended surface refitted
      without point ``i`` (a distinct location is left out with all its
      copies);
    - ``"gcv"``: generalized cross-validation of the blended smoother, its
      hat matrix ``H = sum_p W_p H_p`` entering through
      ``trace(H) = sum_i sum_p W_p(x_i) H_p[i, i]``.

    The training error is reported too (``cv_results_``). REML and the
    bootstrap criteria of :class:`ThinPlateSplineCV` are not offered: they
    need one decomposition of all the data.

    Read more in the :ref:`User Guide <local_n>`.

    Parameters
    ----------
    rhos : array-like of float, int or None, default=None
        The grid (``>= 0``, units of ``X``). ``None`` or an int ``R``: 30
        (or ``R``) values, 0 and then log-spaced from a tenth of the
        smallest to 100 times the largest eigenvalue of the projected
        weighted kernel matrices (``D K D`` with ``D`` the square roots of the
        members' weights) of up to 32 patches spread over the data: scale-free
        in ``X`` and in ``sample_weight``, as :class:`ThinPlateSplineCV`'s
        (weights ``c * w`` give the grid, the chosen rhos, times ``c`` and the
        same surface).
"""
        + _PATCH_SIZES
        + _SHARED_PARAMETERS
        + """
    criterion : {"loo", "gcv"}, default="loo"
        The criterion of the blended surface that chooses rho.
    loss : {"absolute", "squared"} or callable, default="squared"
        Per-sample loss of the leave-one-out and training errors (GCV is
        squared by definition); the default is :class:`ThinPlateSplineCV`'s,
        and matches a choice for the smallest mean squared error.
    rho_selection : {"auto", "global", "per_patch"}, default="auto"
        ``"global"``: one rho for the data, by the blended criterion.
        ``"per_patch"``: each patch takes the grid rho minimising its own
        criterion (``"loo"``: its leave-one-out losses weighted by the blend
        weights of its members; ``"gcv"``: its own GCV); ``cv_results_``
        then still holds the global curves and ``best_error_`` is the
        blended criterion of the per-patch fit (biased low: the patches chose
        on those losses). ``"auto"`` (``criterion="loo"``; with ``"gcv"`` it
        is ``"global"``): ``"global"``, unless the per-patch choice wins an
        honest comparison for the chosen patch size: each patch chooses
        twice, on the leave-one-out losses of its members of either fold
        (even or odd index of the distinct location), each point gets the
        blended leave-one-out prediction at the rhos its own fold did not
        choose, and these losses must be below the global choice's by more
        than 2 standard errors of the mean paired difference, on the
        evaluation points and then, when those are a subset, again on
        every point (every patch decomposed, as ``"per_patch"``). That
        costs up to every point's evaluation, so it is tried only where the
        evaluation points' patches are at least a third of all (small data
        sets, about ``N <= 1.5e4`` with the defaults). Detail or noise that
        varies over the domain so gets per-patch rhos, one smooth surface
        keeps one rho.
    n_select : "auto", int or None, default="auto"
        Evaluate the criteria on at least this many training points (all
        when fewer, or ``None``): runs of 16 neighbouring k-d tree cells,
        one in each of equal segments of the tree order at offsets that vary
        from segment to segment (the fewest runs that hold ``n_select``
        points), with every patch that weighs them, so the blended
        criteria there are exact; only those patches are decomposed, and the
        final fit solves every patch once at the chosen rho. It bounds the
        cost of the choice; ``"per_patch"`` always evaluates every patch.
        ``"auto"``: start with 2500 points; while the chosen rho cannot be
        told apart from a grid rho more than 4 times larger or smaller (its
        mean paired difference of per-point leave-one-out losses, or GCV
        terms, below 2 standard errors: a flat criterion, as on smooth
        data), evaluate the chosen patch size again on twice as many
        points, up to 10,000 and at most a quarter of the distinct locations,
        and choose rho by the mean of the per-point terms of every evaluation
        so far (each point once; the criteria are exact at each).
        ``cv_results_`` are those of the last evaluation (then of the chosen
        patch size only); ``best_error_`` is the pooled mean.

    Attributes
    ----------
    rho_ : float
        The chosen rho (``"global"``), or the median of ``patch_rhos_``.
    patch_rhos_ : ndarray of shape (n_patches,)
        Each patch's rho.
    rhos_ : ndarray of shape (n_rhos,)
        The grid searched for the chosen patch size (units of ``X``).
    patch_size_ : int
        The chosen patch size.
    rho_selection_ : {"global", "per_patch"}
        How rho was chosen (``rho_selection="auto"`` decides from the data).
    cv_results_ : dict of ndarray
        Per candidate ``(patch_size, rho)`` of the last evaluation (see
        ``n_select``): ``param_patch_size``,
        ``param_rho``, ``params``, ``loo_error``, ``gcv`` (NaN at
        ``rho = 0``), ``training_error``, ``effective_dof`` (trace of the
        blended hat matrix) and ``rank_<column>`` of the criteria. When
        ``n_select="auto"`` evaluated more points, the column of
        ``criterion`` is its mean over every point evaluated (what rho was
        chosen by, so its rank is 1 at ``best_index_``); the other columns
        are the last evaluation's.
    best_index_ : int
        Index of the chosen candidate in ``cv_results_`` (``"global"``).
    best_error_ : float
        The criterion of the blended surface that was fitted.
    best_score_ : float
        ``-best_error_``.
    n_select_ : int
        Number of distinct training points the criteria were evaluated on
        (in the last evaluation)."""
        + _SHARED_ATTRIBUTES
        + """
    See Also
    --------
    PartitionOfUnityTPSRegressor : The smoother for a fixed rho.
    ThinPlateSplineCV : The exact (global) spline with rho chosen; with
        ``n_basis`` the global rank-reduced one.

    Notes
    -----"""
        + _NOTES
        + """
    Examples
    --------
    >>> import numpy as np
    >>> from skrbf import PartitionOfUnityTPSCV
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(size=(3000, 2))
    >>> f = lambda X: np.sin(8 * X[:, 0]) * np.cos(6 * X[:, 1])
    >>> y = f(X) + 0.05 * rng.standard_normal(3000)
    >>> cv = PartitionOfUnityTPSCV(patch_size=60, criterion="gcv").fit(X, y)
    >>> bool(cv.rho_ > 0), cv.cv_results_["gcv"].shape
    (True, (30,))
    >>> Xt = rng.uniform(0.1, 0.9, size=(200, 2))
    >>> bool(np.sqrt(np.mean((cv.predict(Xt) - f(Xt)) ** 2)) < 0.03)
    True
    """
    )

    _parameter_constraints: dict = {
        "rhos": [None, NumberInterval(Integral, 2, None, closed="left"), "array-like"],
        **_COMMON_CONSTRAINTS,
        "patch_size": [
            StrOptions({"auto"}),
            NumberInterval(Integral, 2, None, closed="left"),
            "array-like",
        ],
        "criterion": [StrOptions({"loo", "gcv"})],
        "loss": LOSS_CONSTRAINT,
        "rho_selection": [StrOptions({"auto", "global", "per_patch"})],
        "n_select": [None, StrOptions({"auto"}), NumberInterval(Integral, 1, None, closed="left")],
    }

    def __init__(
        self,
        rhos=None,
        *,
        patch_size="auto",
        overlap=2.5,
        degree=1,
        weight="quartic",
        criterion="loo",
        loss="squared",
        rho_selection="auto",
        n_select="auto",
        n_jobs=None,
    ):
        self.rhos = rhos
        self.patch_size = patch_size
        self.overlap = overlap
        self.degree = degree
        self.weight = weight
        self.criterion = criterion
        self.loss = loss
        self.rho_selection = rho_selection
        self.n_select = n_select
        self.n_jobs = n_jobs

    def _n_grid(self):
        """The number of rhos of the grid."""
        user = self._user_grid()
        if user is not None:
            return user.size
        return DEFAULT_N_RHOS if self.rhos is None else int(self.rhos)

    def _user_grid(self):
        """The grid given as an array (``None``: the default grid, from spectra)."""
        if self.rhos is not None and not isinstance(self.rhos, Integral):
            return check_rhos(self.rhos)
        return None

    def _first_grid(self, prep, patches):
        """The grid of a cover's first evaluation, and the decompositions it took.

        The default grid comes from the spectra of the :func:`_grid_patches`'
        weighted systems (the members' weights, as
        :class:`ThinPlateSplineCV`'s grid comes from the weighted all-data
        spectrum: a uniform weight scale ``c`` scales the grid by ``c``), the
        same whatever the evaluation points. They are the patches' full
        decompositions (those the evaluation would make): the ones among its
        ``patches`` are returned, as ``(indices, Spectral)`` blocks, for it
        to reuse (on small data sets, or large patches, that is most of the
        grid's cost).
        """
        user = self._user_grid()
        if user is not None:
            return user, []
        pick = _grid_patches(prep.Xl.shape[0])
        chunks = _chunks(pick, prep.per_task)
        tasks = (
            (_task_decompose, (prep.Xl[idx], prep.yl[idx], _sub(prep.dl, idx), self.degree))
            for idx in chunks
        )
        blocks = list(zip(chunks, _parallel(self.n_jobs, tasks), strict=True))
        grid = self._grid(prep, pick, np.concatenate([sp.ev for _, sp in blocks]))
        return grid, _rows(blocks, patches)

    def _grid(self, prep, pick, ev):
        """The default grid from the spectra ``ev`` (``(len(pick), n - m)``) of patches ``pick``."""
        n_rhos = self._n_grid()
        scale = prep.norm.scale * prep.frames.scale[pick]
        ev_user = np.stack([rho_to_user(e, s) for e, s in zip(ev, scale, strict=True)])
        if ev_user.size == 0:  # as many points as polynomial terms: nothing to smooth
            return rho_grid_from_spectrum(ev_user.reshape(-1), n_rhos)
        top = ev_user.max()
        positive = ev_user[ev_user > top * 1e-12]
        low = positive.min() if positive.size else top * 1e-12
        if not (np.isfinite(top) and low > 0):
            raise unrepresentable_grid_error(prep.norm.scale)
        # rho_grid_from_spectrum's span for the pooled spectrum of the patches.
        return rho_grid_from_spectrum(np.array([low, top]), n_rhos)

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, sample_weight=None):
        """Evaluate the blended criteria along the rho path, choose rho, fit.

        Parameters
        ----------
        X : array-like or dask array of shape (n_samples, n_features)
            Training points. Dask arrays (here and for ``y`` and
            ``sample_weight``) are computed and gathered to this process:
            the cover needs every location.
        y : array-like of shape (n_samples,) or (n_samples, n_targets)
            Targets.
        sample_weight : array-like of shape (n_samples,), default=None
            Non-negative weights (zero-weight samples are ignored).

        Returns
        -------
        self : PartitionOfUnityTPSCV
            The fitted smoother.

        Raises
        ------
        ValueError
            For bad input, a bad grid, a ``patch_size`` not above the number
            of polynomial terms, a patch whose points do not determine the
            polynomial, a given ``patch_size`` whose patch fits exceed the
            memory budget (:ref:`memory_budget`; ``"auto"`` does not try a
            grown size beyond it), a criterion undefined on every grid rho
            (GCV on the grid ``[0]``), or, for the criteria that square residuals
            (``"gcv"``, ``loss="squared"``), a largest ``|y|`` above about
            ``1e150`` or below about ``1e-150`` (they would over- or
            underflow; ``loss="absolute"`` works at any scale).
        """
        sizes = self._patch_sizes()
        data = _validate(self, X, y, sample_weight, [] if sizes == "auto" else sizes)
        if self.criterion == "gcv" or (isinstance(self.loss, str) and self.loss == "squared"):
            # These criteria square residuals of the size of y (the absolute
            # leave-one-out error works at any scale).
            check_target_magnitude(np.abs(data.inp.y).max(initial=0.0))
        mode = self.rho_selection
        if mode == "auto" and self.criterion != "loo":
            mode = "global"  # the test compares leave-one-out losses
        auto_select = isinstance(self.n_select, str)  # "auto"
        n_select = SELECT_START if auto_select else self.n_select
        preps, grids = {}, {}  # the cover and the grid of each size, made once
        prior = None
        grow = sizes == "auto"  # (not self.patch_size: an array would compare elementwise)
        while True:
            rows, best, locs, everything = self._search(
                data, sizes, n_select, preps, grids, grow, mode, prior
            )
            if (
                not auto_select
                or everything
                or best[1].resolved
                or 2 * n_select > min(SELECT_MAX, data.inp.centers.shape[0] / 4)
            ):
                break
            # The subset cannot tell the chosen rho from one far from it: twice
            # the points, for the chosen patch size only.
            n_select *= 2
            sizes, grow = [best[3]], False
            prior = best[1].evidence  # pooled with the next evaluation's points
        prep, ev, best_index_, best_size = best
        per_patch = mode == "per_patch"
        if mode == "auto" and ev.per_patch_wins:
            # The cross-fitted per-patch choices beat the global rho on the
            # evaluation points: every patch's own choice, on every point, where
            # the test is made again (a subset's verdict is confirmed by all).
            G = data.inp.centers.shape[0]
            full = self._evaluate(prep, ev.rhos, np.arange(G), True, "per_patch", test=True)
            if everything or full.per_patch_wins:
                ev, rows, best_index_ = full, [(best_size, full)], full.best
                locs, per_patch = np.arange(G), True
        if ev.coef is not None and ev.patches.size == prep.Xl.shape[0]:
            _warn_conditioning(ev.rcond, stacklevel=4)
            model = _model(self, prep, ev.coef, ev.poly_coef)
        else:
            # The patches the criteria decomposed are fitted already.
            known = None if ev.coef is None else (ev.patches, ev.coef, ev.poly_coef)
            model = _fit_model(self, prep, ev.patch_rhos, known)
        results = {
            "param_patch_size": np.ma.MaskedArray(
                np.concatenate([np.full(e.rhos.size, s) for s, e in rows]).astype(object),
                mask=False,
            ),
            "param_rho": np.ma.MaskedArray(
                np.concatenate([e.rhos for _, e in rows]).astype(object), mask=False
            ),
            "params": [{"patch_size": int(s), "rho": float(r)} for s, e in rows for r in e.rhos],
        }
        for col in rows[0][1].errors:
            v = np.concatenate([e.errors[col] for _, e in rows])
            results[col] = v
            results[f"rank_{col}"] = rank_errors(v)
        results["effective_dof"] = np.concatenate([e.dof for _, e in rows])
        self._set_common(prep, model)
        self.rhos_ = ev.rhos
        self.cv_results_ = results
        self.best_index_ = int(best_index_)
        self.patch_size_ = int(best_size)
        self.patch_rhos_ = ev.patch_rhos
        self.rho_ = float(np.median(ev.patch_rhos)) if per_patch else float(ev.rhos[ev.best])
        self.rho_selection_ = "per_patch" if per_patch else "global"
        self.best_error_ = float(ev.error)
        self.best_score_ = -float(ev.error)
        self.n_select_ = int(locs.size)
        return self

    def _search(self, data, sizes, n_select, preps, grids, grow, mode, prior=None):
        """The criteria of every patch size on one set of evaluation points; the best.

        ``preps`` and ``grids`` hold each size's cover and rho grid once made
        (a later evaluation of the size, on more points, reuses both).
        """
        G = data.inp.centers.shape[0]
        per_patch = mode == "per_patch"
        locs = everything = None  # evaluation locations: one set for every patch size
        rows, best, offset = [], None, 0
        if sizes == "auto":
            m = n_polynomial_terms(data.inp.X.shape[1], self.degree)
            sizes = [max(AUTO_START, 3 * m)]
        sizes = list(sizes)
        while sizes:
            size = sizes.pop(0)
            if size not in preps:
                # "auto": a first size some patch of which does not determine
                # the polynomial grows (AUTO_GROWTH times, at most every
                # point: the exact spline); a grown one is not tried.
                prep = _prepare(self, data, size, undetermined=grow)
                if prep is None and not rows:
                    sizes = [min(ceil(AUTO_GROWTH * size), G)]
                    continue
                if prep is None:
                    break
                try:
                    _check_patch_memory(self, prep, size, self._n_grid())
                except ValueError:
                    if not rows or not grow:
                        raise
                    break  # "auto": a grown size beyond the memory budget is not tried
                preps[size] = prep
            prep = preps[size]
            if locs is None:
                sub = None if per_patch else evaluation_subset(prep.cover, prep.W, n_select)
                locs = np.arange(G) if sub is None else sub.locations
                everything = sub is None
            ev = self._evaluate(prep, grids.get(size), locs, everything, mode, prior=prior)
            grids[size] = ev.rhos
            rows.append((size, ev))
            # The lower criterion wins (a larger size whose gain is within the
            # noise of a subset is often right on smooth data: see local_n).
            improved = best is None or ev.error < best[1].error
            if improved:
                best = (prep, ev, offset + ev.best, size)
            offset += ev.rhos.size
            if grow and improved:
                sizes = _grown_size(size, ev.dof[ev.best] / locs.size, G, len(rows))
        return rows, best, locs, everything

    def _patch_sizes(self):
        sizes = self.patch_size
        if isinstance(sizes, str) and sizes == "auto":
            return "auto"
        if isinstance(sizes, Integral):
            return [int(sizes)]
        # Any array-like (list, tuple, 0-d or 1-d ndarray): its elements
        # (numpy integers as Python ones); more dimensions are an error.
        sizes = np.asarray(sizes, dtype=object)
        sizes = sizes.reshape(-1).tolist() if sizes.ndim <= 1 else []
        if not sizes or not all(
            isinstance(p, Integral) and not isinstance(p, bool) and p >= 2 for p in sizes
        ):
            raise ValueError(
                'patch_size must be "auto", an int >= 2 or a non-empty list of them; '
                f"got {self.patch_size!r}."
            )
        return sorted(set(int(p) for p in sizes))

    def _evaluate(self, prep, rhos, locs, everything, mode, test=None, prior=None):
        """The blended criteria of one cover along ``rhos`` at ``locs``; the choice.

        ``rhos`` ``None``: the cover's first evaluation, which makes the grid
        (:meth:`_first_grid`). ``mode``: ``"global"``, ``"per_patch"`` or
        ``"auto"`` (global). ``test`` (default: ``mode == "auto"``): also
        compare the cross-fitted per-patch fit with the global choice
        (:func:`significantly_lower`). ``prior``: the ``evidence`` of earlier
        evaluations on other points of the same cover and grid
        (``n_select="auto"``), pooled with these points' terms
        for the global choice.
        """
        inp = prep.inp
        G = inp.centers.shape[0]
        P, n = prep.cover.members.shape
        m = n_polynomial_terms(prep.Xl.shape[2], self.degree)
        per_patch = mode == "per_patch"
        test = mode == "auto" if test is None else test
        patches = np.arange(P) if everything else covering_patches(prep.cover, prep.W, locs)
        first = []  # (indices, Spectral): patches decomposed for the grid, reused
        if rhos is None:
            rhos, first = self._first_grid(prep, patches)
        R, t = rhos.size, inp.y.shape[1]
        # The per-patch alternative only where its cost is bounded (PER_PATCH_COST).
        test = test and PER_PATCH_COST * patches.size >= P
        # Keep the decomposed patches' splines at every rho when that fits the
        # budget (without a subset, no second pass is needed then).
        store = 8 * patches.size * (n + m) * R * t <= _STORE_BYTES
        rhos_n = _local_rhos(np.broadcast_to(rhos, (P, R)), prep)
        # Blended values at the evaluation locations only: location locs[k] is
        # row k of the accumulators, every other member goes to a scratch row S.
        S = locs.size
        slot = np.full(G, S)
        slot[locs] = np.arange(S)
        acc = [BlendAccumulator(S + 1, (R, t)) for _ in range(2)] + [BlendAccumulator(S + 1, (R,))]
        # The per-patch fit: each patch's values at its own rho.
        own = [BlendAccumulator(S + 1, (1, t)) for _ in range(2)] + [BlendAccumulator(S + 1, (1,))]
        # The cross-fitted per-patch fit ("auto"): each patch's leave-one-out
        # predictions at the rho its members of one fold choose, for the points
        # of the other fold (fold: parity of the distinct location's index).
        fold = np.arange(G + 1) % 2 == 1
        cross = [BlendAccumulator(S + 1, (1, t)) for _ in range(2)]
        choice, coefs, polys, rconds = [], [], [], []
        known = {}  # patch -> (PatchPath, row): the grid's patches, decomposed already
        for idx, sp in first:
            res = _path_of(sp, prep.yl[idx], None, rhos_n[idx], self.degree, store)
            known.update((p, (res, r)) for r, p in enumerate(idx.tolist()))
        for idx, res in _path_tasks(self, prep, patches, rhos_n, store, known):
            rows, W = slot[prep.cover.members[idx]], prep.W[idx]
            values = (res.fitted, res.loo, res.hat)
            for a, v in zip(acc, values, strict=True):
                a.add(rows, W, v)
            if per_patch:
                (j,) = self._patch_choice(prep, idx, res, rhos)
                choice.append(j)
                for a, v in zip(own, values, strict=True):
                    a.add(rows, W, np.take_along_axis(v, _index(j, v.ndim), axis=2))
            if test:
                odd = fold[prep.cover.members[idx]]
                folds = self._patch_choice(prep, idx, res, rhos, (~odd, odd))
                for a, j in zip(cross, folds, strict=True):
                    a.add(rows, W, np.take_along_axis(res.loo, _index(j, 4), axis=2))
            if store:
                coefs.append(res.coef)
                polys.append(res.poly_coef)
                rconds.append(res.rcond)
        samples = slice(None) if everything else np.flatnonzero(np.isin(inp.group_of, locs))
        g = slot[inp.group_of[samples]]

        def criteria(accs, grid):
            # fit checked the magnitude of y for the criteria that square
            # residuals; with the absolute loss at |y| beyond ~1e150 only the
            # reported (unchosen) GCV column over- or underflows.
            with np.errstate(over="ignore", under="ignore"):
                return blended_criteria(
                    inp.y[samples],
                    inp.w[samples],
                    accs[0].out[g],
                    accs[1].out[g],
                    accs[2].out[:S].sum(axis=0),
                    grid,
                    self.loss,
                )

        errors = criteria(acc, rhos)
        column = CRITERIA[self.criterion].column
        best = best_index(errors[column], self.criterion)
        y_s, w_s = inp.y[samples], inp.w[samples]

        def terms(accs, grid):
            # Per-sample terms whose mean is the criterion at each rho of grid.
            return criterion_terms(
                self.criterion,
                self.loss,
                y_s,
                w_s,
                accs[0].out[g],
                accs[1].out[g],
                accs[2].out[:S].sum(axis=0),
                grid,
            )

        resolved = True
        all_terms = terms(acc, rhos) if test or not (per_patch or everything) else None
        evidence = None if all_terms is None else (inp.group_of[samples], all_terms)
        if per_patch:
            j = np.concatenate(choice)
            # GCV's "rho > 0" test: the per-patch fit interpolates only if every patch does.
            own_grid = np.array([rhos[j].max()])
            error = float(criteria(own, own_grid)[column][0])
        else:
            if not everything and prior is not None:
                # The points of the earlier subsets, not among these: their
                # per-point terms join these (the criteria there are exact too).
                old = ~np.isin(prior[0], inp.group_of[samples])
                evidence = (
                    np.concatenate([prior[0][old], inp.group_of[samples]]),
                    np.concatenate([prior[1][old], all_terms]),
                )
                with np.errstate(invalid="ignore"):
                    pooled = evidence[1].mean(axis=0)
                best = best_index(pooled, self.criterion)
                error = float(pooled[best])
                # cv_results_ shows the criterion rho was chosen by (rank 1 at best_index_)
                errors = {**errors, column: pooled}
            else:
                error = float(errors[column][best])
            j = np.full(P, best)
            if not everything:
                resolved = choice_resolved(evidence[1], rhos, best)
        per_patch_wins = False
        if test:
            # Points of the odd fold see the even fold's choices and vice versa.
            odd = fold[inp.group_of[samples]]
            cross_loo = np.where(odd[:, None, None], cross[0].out[g], cross[1].out[g])
            cross_terms = losses_per_column(self.loss, y_s, cross_loo)[:, 0]
            per_patch_wins = significantly_lower(cross_terms, all_terms[:, best])
        coef = poly = rcond = None
        if store:
            jp = j[patches]

            def pick(blocks):
                return np.take_along_axis(np.concatenate(blocks), _index(jp, 4), axis=2)[:, :, 0]

            coef, poly = pick(coefs), pick(polys)
            rcond = np.concatenate(rconds)[np.arange(patches.size), jp]
        return _Evaluation(
            rhos,
            errors,
            acc[2].out[:S].sum(axis=0),
            best,
            error,
            rhos[j],
            coef,
            poly,
            rcond,
            patches,
            resolved,
            per_patch_wins,
            evidence,
        )

    def _patch_choice(self, prep, sl, res, rhos, folds=(None,)):
        """Grid index per patch of ``sl`` by its own criterion, one per fold.

        ``folds``: ``None`` (every member) or ``(c, n)`` bool masks, the
        criterion of those members only (leave-one-out; the cross-fitted test
        of ``rho_selection="auto"``; a patch with no member in the fold uses
        every member).
        """
        fitted, loo, hat = res.fitted, res.loo, res.hat
        yl = prep.yl[sl]  # (c, n, t)
        wl = np.ones(yl.shape[:2]) if prep.dl is None else prep.dl[sl] ** 2
        c, n = yl.shape[:2]
        if self.criterion == "loo":
            wt = prep.cover.weights[sl] * wl
            L = losses_per_column(
                self.loss, yl.reshape(c * n, -1), loo.reshape((c * n,) + loo.shape[2:])
            ).reshape(c, n, -1)
            out = []
            for members in folds:
                wf = wt
                if members is not None:
                    fold = wt * members
                    wf = np.where(fold.sum(axis=1, keepdims=True) > 0, fold, wt)
                score = np.einsum("cn,cnr->cr", wf, L) / wf.sum(axis=1, keepdims=True)
                out.append(np.argmin(np.where(np.isnan(score), np.inf, score), axis=1))
            return out
        else:
            resid = yl[:, :, None, :] - fitted
            rss = np.einsum("cn,cnrt->cr", wl, resid * resid) / yl.shape[2]
            trace = hat.sum(axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                score = np.where(rhos[None, :] > 0, n * rss / (n - trace) ** 2, np.nan)
        return [np.argmin(np.where(np.isnan(score), np.inf, score), axis=1)]
