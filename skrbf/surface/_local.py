"""Local thin plate spline smoothing of 3-D point clouds.

The smoother is three units, each with a typed result:

- frames (:func:`~._frames.build_frames` -> :class:`~._frames.Frames`):
  neighborhoods, oriented PCA frames and the data in them;
- selection (:func:`_select_pooled`, :func:`_select_local` ->
  :class:`_Selection`): the criterion curves and the chosen ``(degree,
  rho)`` of every point;
- fitting (:func:`_fit_heights` -> :class:`_Heights`): each point's height
  field at its choice and the smoothed point.

:class:`LocalTPSSmoother` runs them pass by pass (:class:`_Pass`) and sets
its fitted attributes from the kept pass at the end of ``fit``.
"""

import contextlib
import contextvars
import itertools
import time
from functools import partial
from numbers import Integral, Real
from typing import NamedTuple

import numpy as np
from joblib import effective_n_jobs
from scipy.spatial import cKDTree
from sklearn.base import (
    BaseEstimator,
    OneToOneFeatureMixin,
    TransformerMixin,
    _fit_context,
    clone,
)
from sklearn.utils import check_array, check_random_state
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import _check_feature_names, check_is_fitted

from .._core._blend import BlendAccumulator, member_weights
from .._core._fit import group_sums
from .._core._kernel import (
    default_n_threads,
    ordered_map,
    polynomial_matrix,
    polynomial_powers,
    run_chunks,
    single_blas_thread,
    tps_from_sqdist,
)
from .._core._multi import (
    SELECT_BLOCK,
    make_problems,
    make_problems_degrees,
    many_path_errors,
    stacked_fits,
)
from .._core._path import decompose, draw_determined_bootstrap, path_fit_criteria
from .._core._rho_cv import CRITERIA, best_index
from .._core._spacing import mean_nn_distance
from .._input import check_rhos
from ._blend_bands import fit_band
from ._blend_choice import fit_blend_held_out
from ._blend_power import (
    auto_blend_power,
    blend_power_weights,
    check_blend_powers,
    with_blend_totals,
)
from ._frames import (
    FRAME_CHUNK,
    Frames,
    build_frames,
    frame_blend_totals,
    local_rows,
    to_local,
    to_world,
)
from ._held_out import HELD_OUT_FRACTION, fit_neighbor_sizes_held_out
from ._neighbor_sizes import check_neighbor_sizes, fit_neighbor_sizes
from ._size_choice import fit_neighbor_sizes_auto

__all__ = ["LocalTPSSmoother"]

#: ``n_passes="auto"`` refines the frames once when the estimated noise
#: standard deviation exceeds this many mean nearest-neighbor distances.
_AUTO_NOISE_TO_SPACING = 0.75
#: ``refine="auto"`` smooths the passes before the last by blended PCA planes
#: (``"planes"``) when the estimated noise standard deviation exceeds this
#: many mean nearest-neighbor distances, and by the pass's fits below.
_PLANES_NOISE_TO_SPACING = 1.1

#: ``blend="auto"``'s blended branch (below ``_AUTO_NOISE_TO_SPACING``) fits
#: this fraction of ``n_neighbors`` (30 of the default 50): each point's
#: blended estimate combines fits reaching up to twice their radius from it.
_AUTO_BLEND_NEIGHBOR_FRACTION = 0.6
#: The fewest neighbors a local fit may have: leaving one of them out must
#: leave more points than a plane's 3 coefficients, else every criterion is
#: the same at every rho (the plane through the rest) and rho is arbitrary.
MIN_NEIGHBORS = 5
#: ... with the blending weights' power chosen by ``blend_power="auto"``.
_AUTO_BLEND_POWER = "auto"


def _auto_blend_neighbors(n_neighbors):
    """The neighborhood size of ``blend="auto"``'s blended branch (at least ``MIN_NEIGHBORS``)."""
    return max(MIN_NEIGHBORS, int(np.rint(_AUTO_BLEND_NEIGHBOR_FRACTION * n_neighbors)))


#: Default rho grid, in units of the neighborhood radius squared.
DEFAULT_RHOS = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 22)])
#: The criteria of the core table (:data:`skrbf._core._rho_cv.CRITERIA`) that
#: the batched neighborhood engine computes.
SMOOTHER_CRITERIA = ("bootstrap_loo", "loo", "gcv")


# ---------------------------------------------------------------- the units
def _power_of_two_scale(X):
    """``1.0``, or a power of two bringing an extreme extent of ``X`` to about 1.

    Squared coordinates (PCA covariances, radii) underflow for extents
    below ~1e-150 and overflow above ~1e150; outside ``[1e-100, 1e100]``
    the cloud is divided by a power of two, which is exact, and the results
    multiplied back.
    """
    extent = float(np.ptp(X, axis=0).max())
    if extent == 0.0 or 1e-100 <= extent <= 1e100:
        return 1.0
    return float(2.0 ** np.round(np.log2(extent)))


def _distinct_points(X):
    """Distinct rows of ``X`` in order of first occurrence.

    Returns ``(Xd, row_of, first)``: ``Xd = X[first]`` and ``X == Xd[row_of]``
    row by row. Without duplicates ``Xd`` is ``X`` and both maps are the
    identity. (A stable lexicographic sort of the rows: equal rows end up
    adjacent, the first occurrence first.)
    """
    n = X.shape[0]
    order = np.lexsort(X.T[::-1])
    Xs = X[order]
    new = np.ones(n, dtype=bool)
    new[1:] = np.any(Xs[1:] != Xs[:-1], axis=1)
    if new.all():
        return X, np.arange(n), np.arange(n)
    group = np.cumsum(new) - 1  # sorted row -> its group
    first_of_group = order[new]  # stable sort: the group's first occurrence
    rank = np.empty(first_of_group.size, dtype=np.intp)
    by_first = np.argsort(first_of_group)
    rank[by_first] = np.arange(first_of_group.size)
    row_of = np.empty(n, dtype=np.intp)
    row_of[order] = rank[group]
    first = first_of_group[by_first]
    return X[first], row_of, first


class _Settings(NamedTuple):
    """What the selection needs from the estimator's parameters."""

    degrees: tuple
    criterion: str
    n_bootstraps: int
    n_select: int | None
    scale_rho_by_size: bool
    chunk_size: int
    n_jobs: int
    log: object  # callable(str)
    blend_powers: tuple = (2.0,)


class _Selection(NamedTuple):
    """The ``(degree, rho)`` choice of one pass.

    ``rho`` ``(n,)`` and ``degree`` ``(n,)`` per point (pooled: all equal);
    ``score``: the pass's criterion in world units; ``curves`` and
    ``training_curves``: ``{degree: (R,)}`` mean criterion and training
    error over the neighborhoods that were scored; ``point_curves``: ``(n,
    n_degrees, R)`` per-point criterion curves (local selection) or
    ``None`` (pooled); ``blend_power``: the power of the blending weights
    chosen with the blended criterion (otherwise 2, unused);
    ``blend_alternatives``: ``{power: ((score, degree, rho), curves,
    training_curves)}``, the best of each candidate power (blended
    selection only).
    """

    rho: np.ndarray
    degree: np.ndarray
    score: float
    curves: dict
    training_curves: dict
    point_curves: np.ndarray | None
    blend_power: float = 2.0
    blend_alternatives: dict | None = None


class _Heights(NamedTuple):
    """The height fields' results at the chosen ``(degree, rho)``.

    ``smoothed`` ``(n, 3)``: the smoothed points; ``normals`` ``(n, 3)``:
    the normalized mean of the unit normals at the point of every fit it
    belongs to (from their gradients, each on the side of its frame
    normal); ``loo`` ``(n,)``: the exact leave-one-out residual of each
    point's height in its own fit (world units, along the frame normal);
    ``neighbor`` ``(n,)``: its height over the fit of its nearest neighbor
    (:func:`_neighbor_residuals`). The fits themselves are not kept (they
    are ``O(n_neighbors)`` per point): :func:`_refit` computes those of
    any rows again, the same. ``normals``, ``loo`` and ``neighbor`` are
    ``None`` for a pass that only feeds the next pass's frames.
    """

    smoothed: np.ndarray
    normals: np.ndarray | None
    loo: np.ndarray | None
    neighbor: np.ndarray | None


#: The first pass's frames of a smoother whose fit hands over to other fits
#: of the same points (``blend="auto"`` and ``"bands"``' branches), as
#: ``(frame points, frames)``: a fit in the branch whose first pass has the
#: same frame points and ``n_neighbors`` takes them (:func:`_first_frames`).
_GATE_FRAMES = contextvars.ContextVar("_GATE_FRAMES", default=None)


def _first_frames(points, k, member_weights):
    """``build_frames(points, points, k, member_weights=member_weights)``.

    Or, when :data:`_GATE_FRAMES` holds frames of the same points and ``k``
    (a branch of ``blend="auto"``/``"bands"`` fitting the points the gate's
    first pass framed), those frames with the blend totals of
    ``member_weights`` (:func:`~._frames.frame_blend_totals`, the totals
    ``build_frames`` gives): the same frames, one k-d tree query, PCA and
    orientation fewer.
    """
    gate = _GATE_FRAMES.get()
    if gate is not None:
        gate_points, frames = gate
        same = frames.neighborhoods.k == k and gate_points.shape == points.shape
        if same and np.array_equal(gate_points, points):
            if member_weights is None:
                return frames
            return frames._replace(blend_total=frame_blend_totals(frames, points, member_weights))
    return build_frames(points, points, k, member_weights=member_weights)


class _Pass(NamedTuple):
    """One pass: frames from ``frame_points``, the selection and the fits."""

    frame_points: np.ndarray
    frames: Frames
    selection: _Selection
    heights: _Heights


def _criterion_curves(source, rows, degree, rhos, rng, settings):
    """Criterion and training-error curves ``(P, R)`` of the neighborhoods ``rows``.

    ``source(rows)`` gives their data in their frames, ``(p, k, 3)``
    (:func:`_local_source`); they are taken ``chunk_size`` at a time.
    """
    column = CRITERIA[settings.criterion].column
    crit, train = [], []
    for start in range(0, rows.size, settings.chunk_size):
        chunk = source(rows[start : start + settings.chunk_size])
        problems, scales = zip(*make_problems(chunk[:, :, :2], chunk[:, :, 2], degree), strict=True)
        rho_n = rhos[None, :] / np.square(scales)[:, None]
        splits = None
        if settings.criterion == "bootstrap_loo":
            # a set whose distinct points cannot determine the polynomial is
            # redrawn (deterministically, from rng)
            splits = [draw_determined_bootstrap(d, settings.n_bootstraps, rng) for d in problems]
        res = many_path_errors(
            problems,
            rho_n,
            splits=splits,
            size_scaling=settings.scale_rho_by_size,
            n_jobs=settings.n_jobs,
            columns=(column, "training_error"),
        )
        crit.append(res[column])
        train.append(res["training_error"])
        settings.log(f"criterion curves: {start + len(chunk)}/{rows.size} neighborhoods")
    return np.vstack(crit), np.vstack(train)


def _criterion_curves_degrees(source, rows, rhos, rng, settings):
    """``{degree: (criterion, training)}`` curves ``(P, R)`` of ``rows`` for every degree.

    With ``criterion="bootstrap_loo"`` :func:`_criterion_curves` degree by
    degree (its bootstrap draws follow that order). The other criteria draw
    nothing: the neighborhoods go in blocks of ``SELECT_BLOCK`` on threads
    (:func:`~skrbf._core._kernel.default_n_threads`), each block's data,
    normalization and kernel made once for all degrees
    (:func:`~skrbf._core._multi.make_problems_degrees`): the same values as
    :func:`_criterion_curves` (every problem is solved on its own).
    """
    degrees = settings.degrees
    if settings.criterion == "bootstrap_loo":
        return {d: _criterion_curves(source, rows, d, rhos, rng, settings) for d in degrees}
    column = CRITERIA[settings.criterion].column
    crit = {d: np.empty((rows.size, rhos.size)) for d in degrees}
    train = {d: np.empty((rows.size, rhos.size)) for d in degrees}

    def work(start):
        block = slice(start, start + SELECT_BLOCK)
        chunk = source(rows[block])
        by_degree = make_problems_degrees(chunk[:, :, :2], chunk[:, :, 2], degrees)
        for deg, made in by_degree.items():
            problems, scales = zip(*made, strict=True)
            rho_n = rhos[None, :] / np.square(scales)[:, None]
            res = many_path_errors(problems, rho_n, columns=(column, "training_error"), n_threads=1)
            crit[deg][block] = res[column]
            train[deg][block] = res["training_error"]

    run_chunks(work, list(range(0, rows.size, SELECT_BLOCK)))
    settings.log(f"criterion curves: {rows.size} neighborhoods, degrees {degrees}")
    return {d: (crit[d], train[d]) for d in degrees}


def _local_source(frames, data_points):
    """``rows -> (p, k, 3)``: the data of neighborhoods ``rows`` in their frames."""
    return lambda rows: local_rows(frames, data_points, rows)[1]


def _world_power(criterion):
    """Criteria scale with the radius (squared for GCV) in world units."""
    return 2 if criterion == "gcv" else 1


def _to_world(values, unit, criterion):
    """Criterion values back in world units (``unit`` the power-of-two rescaling).

    GCV is a squared length: for coordinates of extent near the float range
    its world-unit value may not be representable, which gets a
    ``ValueError`` rather than an overflow or a silent ``inf``.
    """
    values = np.asarray(values, dtype=float)
    if unit == 1.0:
        return values
    with np.errstate(over="ignore"):
        out = values
        for _ in range(_world_power(criterion)):
            out = out * unit
    if np.any(np.isinf(out) & np.isfinite(values)):
        raise ValueError(
            f"criterion={criterion!r} values are squared lengths, and for points whose "
            f"coordinates span about {unit:.1e} they exceed the float64 range. Use "
            "criterion='loo' or 'bootstrap_loo', or rescale the points."
        )
    return out


def _mean_defined(values):
    """Column means over the defined (non-NaN) entries; NaN where none is.

    GCV is undefined at rho = 0, so such columns stay NaN.
    """
    defined = ~np.isnan(values)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(defined, values, 0.0).sum(axis=0) / defined.sum(axis=0)


#: A pass's pooled choice whose only use is its score (the noise estimate of
#: a first pass that blended planes follow) is first made on every
#: ``_EARLY_STEP``-th neighborhood of its sample (when that subset has at
#: least ``_EARLY_MIN``), and the rest are scored only when it is needed.
_EARLY_STEP = 4
_EARLY_MIN = 200
#: ... needed unless the subset's noise estimate exceeds the thresholds that
#: make the choice unused by this factor (the mean over 250 neighborhoods is
#: a few percent from that over 1,000).
_EARLY_MARGIN = 1.15


#: A degree whose criterion on that first part (every ``_EARLY_STEP``-th
#: sampled neighborhood) is worse than the best degree's at its best rho by
#: more than this many standard errors of the paired per-neighborhood
#: differences, at every rho of the grid, is not scored on the rest of the
#: sample (:func:`_screened_degrees`): it could only win the pooled choice if
#: the other three quarters of the sample disagreed with the first by as much.
_DEGREE_SCREEN_Z = 4.0


def _screened_degrees(crit, rows, degrees):
    """The degrees still to be scored after the neighborhoods ``rows``.

    ``crit`` ``{degree: (size, R)}``: world-unit criterion curves, computed
    at ``rows``. The best degree ``b`` (smallest mean at its best rho
    ``j_b``) is kept; another degree ``d`` is dropped when for every rho
    ``j`` the paired differences ``crit[d][:, j] - crit[b][:, j_b]`` over
    ``rows`` have a mean above ``_DEGREE_SCREEN_Z`` standard errors. Kept
    whenever a curve has an undefined (NaN) entry at ``rows``.
    """
    if len(degrees) < 2 or rows.size < 2:
        return degrees
    curves = {d: crit[d][rows] for d in degrees}
    if any(np.isnan(c).any() for c in curves.values()):
        return degrees
    means = {d: c.mean(axis=0) for d, c in curves.items()}
    best = min(degrees, key=lambda d: means[d].min())
    ref = curves[best][:, int(np.argmin(means[best]))]
    keep = []
    for d in degrees:
        diff = curves[d] - ref[:, None]
        se = diff.std(axis=0, ddof=1) / np.sqrt(rows.size)
        if d == best or not np.all(diff.mean(axis=0) > _DEGREE_SCREEN_Z * se):
            keep.append(d)
    return tuple(keep)


def _select_pooled(frames, data_points, rhos, rng, settings, stop=None):
    """One ``(degree, rho)`` for the cloud: the smallest mean criterion.

    The curves of ``n_select`` randomly chosen neighborhoods are averaged.
    Criteria are compared in world units: each neighborhood's error
    (computed in radius-scaled coordinates) is multiplied by its radius
    (squared for GCV), so that neighborhoods count by their physical error
    and passes with different frames are comparable.

    Unless ``criterion="bootstrap_loo"`` (its draws follow the order) or the
    sample has fewer than ``_EARLY_STEP * _EARLY_MIN`` neighborhoods, the
    curves of every ``_EARLY_STEP``-th sampled neighborhood are computed
    first. Then ``stop(score) -> bool`` (or ``None``): if it holds for
    their choice's score, that choice is returned. Otherwise the other
    neighborhoods are scored for the degrees that :func:`_screened_degrees`
    keeps, and the choice is made among those on the whole sample (the
    curves of a dropped degree are those of the first part and do not
    compete), which gives the same choice as scoring every degree on all
    of them unless a dropped degree would have won (each neighborhood's
    curve is computed on its own).
    """
    radius = frames.radius
    n = radius.size
    size = n if settings.n_select is None else min(settings.n_select, n)
    sample = np.sort(rng.choice(n, size=size, replace=False))
    scale = radius[sample, None] ** _world_power(settings.criterion)
    source = _local_source(frames, data_points)
    parts = [np.arange(size)]
    split = settings.criterion != "bootstrap_loo" and size >= _EARLY_STEP * _EARLY_MIN
    if split and (stop is not None or len(settings.degrees) > 1):
        first = np.zeros(size, dtype=bool)
        first[::_EARLY_STEP] = True
        parts = [np.flatnonzero(first), np.flatnonzero(~first)]
    crit = {d: np.empty((size, rhos.size)) for d in settings.degrees}
    train = {d: np.empty((size, rhos.size)) for d in settings.degrees}
    degrees = settings.degrees
    done = {}  # degree -> the rows its curves were computed at
    for i, part in enumerate(parts):
        curves_of = _criterion_curves_degrees(
            source, sample[part], rhos, rng, settings._replace(degrees=degrees)
        )
        for deg in degrees:
            crit[deg][part], train[deg][part] = curves_of[deg]
            done[deg] = part if i == 0 else np.arange(size)
        curves, training = {}, {}
        best = (np.inf, None, None)
        for deg in settings.degrees:
            rows = done[deg]
            curves[deg] = mean = _mean_defined(crit[deg][rows] * scale[rows])
            training[deg] = (train[deg][rows] * radius[sample[rows], None]).mean(axis=0)
            if deg not in degrees:
                # dropped after the first part: its curve is of the first part
                # only, not comparable with the full sample's; not chosen
                continue
            j = best_index(mean, settings.criterion)
            if mean[j] < best[0]:
                best = (float(mean[j]), deg, float(rhos[j]))
        if i + 1 < len(parts):
            if stop is not None and stop(best[0]):
                label = f"pooled choice of {part.size} neighborhoods (enough)"
                return _pooled_selection(best, n, curves, training, settings, label)
            world = {d: crit[d] * scale for d in degrees}
            degrees = _screened_degrees(world, part, degrees)
            if degrees != settings.degrees:
                settings.log(
                    f"degrees {degrees} scored on the rest of the sample (the others worse "
                    f"on {part.size} neighborhoods)"
                )
    return _pooled_selection(best, n, curves, training, settings, "pooled choice")


def _pooled_selection(best, n, curves, training, settings, label):
    """One ``(degree, rho)`` for all ``n`` points from ``best = (score, degree, rho)``."""
    settings.log(f"{label}: degree {best[1]}, rho {best[2]:g}")
    rho = np.full(n, best[2])
    degree = np.full(n, best[1], dtype=int)
    return _Selection(rho, degree, best[0], curves, training, None)


def _select_local(frames, data_points, rhos, rng, settings):
    """Each neighborhood its own ``(degree, rho)``: its smallest criterion."""
    radius = frames.radius
    n = radius.size
    power = _world_power(settings.criterion)
    source, rows = _local_source(frames, data_points), np.arange(n)
    curves_of = _criterion_curves_degrees(source, rows, rhos, rng, settings)
    crit, train = zip(*(curves_of[deg] for deg in settings.degrees), strict=True)
    point_curves = np.stack(crit, 1) * radius[:, None, None] ** power
    filled = np.where(np.isnan(point_curves), np.inf, point_curves).reshape(n, -1)
    flat = np.argmin(filled, axis=1)
    deg_idx, rho_idx = np.divmod(flat, rhos.size)
    degree = np.asarray(settings.degrees, dtype=int)[deg_idx]
    score = float(filled[np.arange(n), flat].mean())
    curves = {d: _mean_defined(point_curves[:, j]) for j, d in enumerate(settings.degrees)}
    training = {
        d: (t * radius[:, None]).mean(axis=0) for d, t in zip(settings.degrees, train, strict=True)
    }
    return _Selection(rhos[rho_idx], degree, score, curves, training, point_curves)


class _FitMemo:
    """The kept pass's fits that :meth:`LocalTPSSmoother._fits` has made.

    ``done`` ``(n,)`` marks the neighborhoods whose ``coef`` ``(n, k)`` and
    ``poly`` ``(n, 6)`` rows hold their fits (all ``None`` until the first
    call). A fit's memo, not its state: filling it (in ``transform``)
    changes no result, and the fitted smoother's attributes stay the same
    objects.
    """

    __slots__ = ("coef", "done", "poly")

    def __init__(self):
        self.done = self.coef = self.poly = None


def _fit_chunks(selection, chunk_size, rows=None):
    """The chunks of rows fitted together: ``chunk_size`` rows of one degree each.

    ``rows``: only these (sorted) rows; ``None``: all.
    """
    degree = selection.degree if rows is None else selection.degree[rows]
    for deg in np.unique(degree):
        sel = np.flatnonzero(degree == deg)
        if rows is not None:
            sel = rows[sel]
        for start in range(0, sel.size, chunk_size):
            yield int(deg), sel[start : start + chunk_size]


#: Rows per thread task of the local fits: a chunk of ``chunk_size`` rows is
#: fitted in tasks of at most this many (so that the two cores stay busy to
#: the end of a pass), and what is summed over a chunk is summed over its
#: tasks' results put together in order: the same bits as one task.
_FIT_TASK = 512


def _fit_tasks(chunks):
    """``(chunk number, degree, rows)`` tasks of at most ``_FIT_TASK`` rows of each chunk."""
    for c, (deg, part) in enumerate(chunks):
        for start in range(0, part.size, _FIT_TASK):
            yield c, deg, part[start : start + _FIT_TASK]


def _by_chunk(results):
    """Group ``(chunk number, result)`` pairs (in chunk order) into lists per chunk."""
    group, current = [], None
    for c, result in results:
        if group and c != current:
            yield group
            group = []
        current = c
        group.append(result)
    if group:
        yield group


def _joined(parts):
    """``None``, or the tuples of arrays ``parts`` concatenated field by field (axis 0)."""
    parts = [p for p in parts if p is not None]
    if not parts:
        return None
    return tuple(np.concatenate(field) for field in zip(*parts, strict=True))


#: ``refine="subset"`` fits a subset of the neighborhoods such that every
#: point is among the nearest ``_COVER_FRACTION`` of the members of a fitted
#: one (:func:`_cover_members`: 32 of the default 50). Measured on the bunny
#: (0.75 and 1 h) and the torus, cap and uneven sphere (1.5 and 2 h) against
#: 4, 8, 12, 16, 24 and 50 of 50: from 4 to 32 every cloud got at least as
#: accurate (fewer fits, each point moved onto a fit reaching further), the
#: bunny the most (1 h: 0.3240 to 0.3193), with 6.7% of the neighborhoods
#: fitted instead of 39%; all 50 was worse on the bunny (0.3217).
_COVER_FRACTION = 0.64


def _cover_members(k):
    """How many nearest members of a fitted neighborhood of ``k`` it covers (at least 1)."""
    return max(1, int(np.rint(_COVER_FRACTION * k)))


def _covering_subset(neighborhoods, m):
    """``(fitted, cover)``: points whose fits cover all, and who covers each.

    Greedy in index order: a point not yet among the ``m`` nearest members
    (itself first) of a fitted neighborhood is fitted. ``fitted``: sorted
    rows; ``cover`` ``(n,)``: the fitted point among whose ``m`` nearest
    each other point is (the first such), ``-1`` for the fitted ones.
    """
    n = len(neighborhoods)
    cover = np.full(n, -1, dtype=np.intp)
    covered = bytearray(n)  # one byte per point (a Python loop: fast indexing)
    is_fitted = bytearray(n)
    for start in range(0, n, FRAME_CHUNK):
        near = neighborhoods.rows(np.arange(start, min(start + FRAME_CHUNK, n)))[:, :m]
        by = np.full(near.shape, -1, dtype=np.intp)  # the chunk's assignments
        for r in range(near.shape[0]):
            if covered[start + r]:
                continue
            is_fitted[start + r] = 1
            for c, j in enumerate(near[r].tolist()):  # only fitted rows' members as ints
                if not covered[j]:
                    covered[j] = 1
                    by[r, c] = j
        rows, cols = np.nonzero(by >= 0)
        cover[by[rows, cols]] = start + rows
    fitted = np.flatnonzero(np.frombuffer(is_fitted, dtype=np.uint8))
    cover[fitted] = -1
    return fitted, cover


def _subset_heights(frames, selection, data_points, chunk_size, *, n_threads=None):
    """The cloud smoothed by the fits of a covering subset, for the next pass's frames.

    :func:`_covering_subset` (:func:`_cover_members`) chooses the fitted
    neighborhoods; each of them projects its own point as in
    :func:`_fit_heights`, every other point is projected along the normal
    of the fitted neighborhood that covers it onto that fit (its height
    over it, :func:`_neighbor_residuals`). What ``refine="subset"`` uses for
    a pass that only feeds the next pass's frames; chunks on threads, each
    point written by one chunk, so the result does not depend on them.
    Returns :class:`_Heights` with only ``smoothed``.
    """
    n = frames.radius.size
    nb = frames.neighborhoods
    fitted, cover = _covering_subset(nb, _cover_members(nb.k))
    smoothed = np.empty((n, 3))
    height = np.zeros(n)
    by_cover = _rows_by_nearest(cover)

    def work(task):
        _, deg, part = task
        _, L = local_rows(frames, data_points, part)
        fitted_h, lam, a = stacked_fits(
            L[:, :, :2], L[:, :, 2], selection.rho[part], deg, n_threads=1
        )
        center = L[:, 0, :].copy()
        center[:, 2] = fitted_h[:, 0]
        smoothed[part] = to_world(
            center[:, None, :], frames.origin[part], frames.basis[part], frames.radius[part]
        )[:, 0, :]
        # the points each fit covers: their heights over it, in its frame
        _neighbor_residuals(frames, data_points, part, L, lam, a, deg, by_cover, height)

    n_threads = default_n_threads() if n_threads is None else n_threads
    with single_blas_thread():
        tasks = list(_fit_tasks(_fit_chunks(selection, chunk_size, fitted)))
        run_chunks(work, tasks, n_threads)
    other = np.flatnonzero(cover >= 0)
    smoothed[other] = data_points[other] - height[other, None] * frames.basis[cover[other], 2]
    return _Heights(smoothed, None, None, None)


def _fit_heights(
    frames,
    selection,
    data_points,
    chunk_size,
    *,
    blend=False,
    full=True,
    normals=True,
    n_threads=None,
    blend_power=2.0,
    memo=None,
):
    """Every point's height field at its ``(degree, rho)``; the smoothed points.

    Each point is projected onto its own height field, or, with ``blend``,
    the estimates of every fit at its members are blended (the moves along
    the fit's frame normal, with partition-of-unity weights
    :func:`_blend_weights` of ``blend_power``, normalized by
    ``frames.blend_total``). The fits
    go ``chunk_size`` neighborhoods at a time (in tasks of at most
    ``_FIT_TASK``) and only their per-point results are kept.
    ``full=False`` computes only what the next pass needs, the smoothed
    points; ``normals=False`` (with ``full``) all but the normals (no
    gradients: what the outlier scores need; the other results are the
    same bits). The tasks run on ``n_threads`` threads (``None``:
    :func:`~skrbf._core._kernel.default_n_threads`); what several chunks
    add to (blended moves, normals) is added chunk by chunk in chunk order,
    so the results do not depend on the threads. ``memo`` (with ``full``):
    a :class:`_FitMemo` of these frames that gets every fit's ``(coef,
    poly)``, so that :meth:`LocalTPSSmoother._fits` need not fit them again
    (:func:`_refit`'s values to rounding: here each system is solved
    together with its leave-one-out column).
    """
    n = frames.radius.size
    if memo is not None:
        memo.done = np.ones(n, dtype=bool)
        memo.coef = np.empty((n, frames.neighborhoods.k))
        memo.poly = np.zeros((n, 6))
    smoothed = data_points.copy() if blend else np.empty((n, 3))
    loo = np.empty(n) if full else None
    gradients = full and normals
    normal_sum = np.zeros((n, 3)) if gradients else None
    neighbor = np.empty(n) if full else None
    by_nearest = _rows_by_nearest(frames.nearest) if full else None
    acc = BlendAccumulator(n, (3,)) if blend else None

    def work(task):
        # rows of this task only; returns what is summed over chunks
        c, deg, part = task
        idx, L = local_rows(frames, data_points, part)
        out = stacked_fits(
            L[:, :, :2],
            L[:, :, 2],
            selection.rho[part],
            deg,
            return_loo=full,
            return_gradient=gradients,
            n_threads=1,
        )
        fitted = out[0]
        moves = task_normals = None
        if blend:
            W = _blend_weights(L, blend_power) / frames.blend_total[idx]
            move = (fitted - L[:, :, 2]) * frames.radius[part, None]  # (c, k)
            moves = (idx, W, move[:, :, None] * frames.basis[part, None, 2, :])
        else:
            center = L[:, 0, :].copy()
            center[:, 2] = fitted[:, 0]
            smoothed[part] = to_world(
                center[:, None, :], frames.origin[part], frames.basis[part], frames.radius[part]
            )[:, 0, :]
        if full:
            _, lam, a, e = out[:4]
            loo[part] = e * frames.radius[part]
            if memo is not None:  # each row written by its own task
                memo.coef[part], memo.poly[part, : a.shape[1]] = lam, a
            if gradients:
                task_normals = (idx, _gradient_normals(frames.basis[part], out[4]))  # (p, k, 3)
            # each point has one nearest neighbor: the rows written are the chunk's own
            _neighbor_residuals(frames, data_points, part, L, lam, a, deg, by_nearest, neighbor)
        return c, (moves, task_normals)

    n_threads = default_n_threads() if n_threads is None else n_threads
    with single_blas_thread():
        tasks = _fit_tasks(_fit_chunks(selection, chunk_size))
        for parts in _by_chunk(ordered_map(work, tasks, n_threads)):
            # the chunk's tasks together: the sums of the whole chunk at once
            moves = _joined(m for m, _ in parts)
            chunk_normals = _joined(nm for _, nm in parts)
            if moves is not None:
                acc.add(*moves)
            if chunk_normals is not None:
                idx, member_normals = chunk_normals
                for c in range(3):
                    normal_sum[:, c] += np.bincount(
                        idx.reshape(-1), weights=member_normals[..., c].reshape(-1), minlength=n
                    )
    if blend:
        smoothed += acc.out
    unit_normals = None
    if gradients:
        unit_normals = normal_sum / np.linalg.norm(normal_sum, axis=1, keepdims=True)
    return _Heights(smoothed, unit_normals, loo, neighbor)


def _plane_heights(frames, data_points, chunk_size, *, n_threads=None):
    """The cloud smoothed by its blended PCA planes, for the next pass's frames.

    Every neighborhood's plane is its frame's tangent plane (through the
    centroid, normal ``e3``): each member of the neighborhood is projected
    onto it along ``e3``, and each point gets the partition-of-unity mean of
    the projections of every neighborhood it belongs to (the weights of
    :func:`_blend_weights`; its own neighborhood weighs 1 at it, so every
    point is covered). No fit is made: what ``refine="planes"`` uses
    instead of :func:`_fit_heights` for a pass that only feeds the next
    pass's frames. Chunks of ``chunk_size`` neighborhoods run on
    ``n_threads`` threads (``None``: :func:`~skrbf._core._kernel.default_n_threads`)
    and are added in chunk order, so the result does not depend on the
    threads. Returns :class:`_Heights` with only ``smoothed``.
    """
    n = frames.radius.size
    acc = BlendAccumulator(n, (4,))  # the weighted moves (3) and the weight totals

    def work(start):
        rows = np.arange(start, min(start + chunk_size, n))
        idx, L = local_rows(frames, data_points, rows)
        values = np.empty(L.shape[:2] + (4,))
        move = L[:, :, 2] * -frames.radius[rows, None]  # onto the plane w = 0
        values[..., :3] = move[..., None] * frames.basis[rows, None, 2, :]
        values[..., 3] = 1.0
        # the chunk's sums on the worker thread (pure); added in chunk order
        return BlendAccumulator.partial(idx, _blend_weights(L), values)

    n_threads = default_n_threads() if n_threads is None else n_threads
    with single_blas_thread():
        for part in ordered_map(work, range(0, n, chunk_size), n_threads):
            acc.add_partial(part)
    total = acc.out
    return _Heights(data_points + total[:, :3] / total[:, 3:], None, None, None)


def _own_plane(frames, data_points):
    """Every point projected onto its own neighborhood's PCA plane, ``(n, 3)``.

    The plane through the frame's origin (the centroid) with normal ``e3``;
    what ``refine="plane"`` uses for a pass that only feeds the next
    pass's frames.
    """
    normal = frames.basis[:, 2]
    height = np.einsum("ij,ij->i", data_points - frames.origin, normal)
    return data_points - height[:, None] * normal


def _refit(frames, selection, data_points, rows):
    """The fits of the neighborhoods ``rows`` again: ``(local, coef, poly)``.

    ``local`` ``(q, k, 3)``, ``coef`` ``(q, k)`` and ``poly`` ``(q, 6)``
    (the first 3 for degree 1): the same problems as in
    :func:`_fit_heights`, each solved on its own, so the same fits.
    """
    rows = np.asarray(rows)
    _, local = local_rows(frames, data_points, rows)
    coef = np.empty(local.shape[:2])
    poly = np.zeros((rows.size, 6))
    for deg in np.unique(selection.degree[rows]):
        sel = np.flatnonzero(selection.degree[rows] == deg)
        L = local[sel]
        _, lam, a = stacked_fits(L[:, :, :2], L[:, :, 2], selection.rho[rows[sel]], int(deg))
        coef[sel] = lam
        poly[sel, : a.shape[1]] = a
    return local, coef, poly


def _gradient_normals(basis, grad):
    """Unit normals ``(n, g, 3)`` of height fields with gradients ``grad`` ``(n, g, 2)``.

    The graph of ``w = s_i(u, v)`` has normal ``(-s_u, -s_v, 1)`` in frame
    ``i`` (``basis`` ``(n, 3, 3)``; the radius scaling is the same on all
    three axes, so it does not change the direction), on the side of the
    frame normal ``e3``: normals oriented consistently over the cloud stay
    so.
    """
    local = np.concatenate([-grad, np.ones(grad.shape[:-1] + (1,))], axis=-1)
    local /= np.linalg.norm(local, axis=-1, keepdims=True)
    return local @ basis


# ----------------------------------------------------------------- blending
def _blend_weights(local, power=2.0):
    """Partition-of-unity weights ``(n, k)`` of each fit at its members.

    :func:`~skrbf._core._blend.member_weights` (``(1 - q**2)**2``) of the
    members' tangent-plane positions, ``q`` a member's distance from the
    neighborhood's own point over the largest such distance: 1 at the point
    itself, 0 at the farthest member, smooth in between; raised to ``power
    / 2`` (``power > 0``; ``blend_power``), ``(1 - q**2)**power``.
    """
    return blend_power_weights(member_weights(local[:, :, :2], local[:, 0, :2]), power)


def _path_fits(local, degree, rhos):
    """Fitted and exact LOO heights, each ``(P, k, R)``, of the neighborhoods in ``local``.

    In blocks of ``SELECT_BLOCK`` neighborhoods on threads, each block's
    problems made (:func:`~skrbf._core._multi.make_problems`) and decomposed
    on its thread; a neighborhood with tangent-plane duplicates (grouped
    locations) is solved afterwards, on the calling thread. Each problem is
    made and decomposed on its own: the results do not depend on the blocks
    or threads.
    """
    P, k = local.shape[:2]
    fitted = np.empty((P, k, rhos.size))
    loo = np.empty((P, k, rhos.size))

    def work(start):
        block = local[start : start + SELECT_BLOCK]
        problems = make_problems(block[:, :, :2], block[:, :, 2], degree)
        trivial = [p for p, (data, _) in enumerate(problems) if data.trivial]
        if trivial:
            K = np.stack([problems[p][0].K for p in trivial])
            Pm = np.stack([problems[p][0].P for p in trivial])
            y = np.stack([problems[p][0].y for p in trivial])
            rho_n = rhos[None, :] / np.square([problems[p][1] for p in trivial])[:, None]
            pf = path_fit_criteria(decompose(K, Pm, y), y, rho_n)
            rows = start + np.asarray(trivial)
            fitted[rows] = pf.fitted[..., 0]
            loo[rows] = pf.loo[..., 0]
        plain = set(trivial)
        return [(start + p, problems[p]) for p in range(len(problems)) if p not in plain]

    n_threads = default_n_threads()  # before the single-thread BLAS limit it follows
    with single_blas_thread():
        grouped = list(ordered_map(work, range(0, P, SELECT_BLOCK), n_threads))
    for p, (data, scale) in itertools.chain.from_iterable(grouped):
        # tangent-plane duplicates: grouped locations
        wg, yg = group_sums(data.group_of, data.w, data.y, data.K.shape[0])
        pf = path_fit_criteria(decompose(data.K, data.P, yg, np.sqrt(wg)), yg, rhos / scale**2)
        fitted[p] = pf.fitted[data.group_of, :, 0]
        loo[p] = pf.loo[data.group_of, :, 0]
    return fitted, loo


def _select_blended(frames, data_points, rhos, rng, settings):
    """Pooled ``(degree, rho)`` by the exact LOO error of the *blended* output.

    Evaluation points: clusters of ``min(10, k)`` nearest members around
    randomly chosen seeds, about ``n_select`` in all. For each, every fit
    it belongs to predicts it with the point left out (exact LOO along the
    whole grid); the blended leave-one-out estimate is the weighted mean of
    these moves (as in :func:`_fit_heights`), and the criterion is the mean
    length of its difference from the point (world units). The training
    curves are the same for the blended fit itself. The fits go in chunks
    of ``chunk_size``, one per thread task (with fewer chunks than threads,
    :func:`_path_fits`' blocks on the threads), each chunk's sums made on
    its thread and added in chunk order: the same bits for every thread
    count.
    """
    nb = frames.neighborhoods
    n, k = frames.radius.size, nb.k
    m = min(10, k)
    n_eval = n if settings.n_select is None else min(settings.n_select, n)
    seeds = np.sort(rng.choice(n, size=max(1, n_eval // m), replace=False))
    evaluated = np.zeros(n, dtype=bool)
    evaluated[nb.rows(seeds)[:, :m]] = True
    # the fits that hold an evaluation point, and which of their members are
    fits, fit_idx = [], []
    for start in range(0, n, FRAME_CHUNK):
        rows = np.arange(start, min(start + FRAME_CHUNK, n))
        idx = nb.rows(rows)
        keep = evaluated[idx].any(axis=1)
        fits.append(rows[keep])
        fit_idx.append(idx[keep])
    fits, fit_idx = np.concatenate(fits), np.concatenate(fit_idx)
    hits = evaluated[fit_idx]  # (fits, k): member is an evaluation point
    local = local_rows(frames, data_points, fits)[1]
    # the weights of every candidate power (blend_power): the path fits below
    # are made once and blended with each
    powers = settings.blend_powers
    quartic = _blend_weights(local)
    w = {p: blend_power_weights(quartic, p) for p in powers}
    eval_ids, slot = np.unique(fit_idx[hits], return_inverse=True)
    total = {p: np.bincount(slot, weights=w[p][hits], minlength=eval_ids.size) for p in powers}
    offsets = np.concatenate([[0], np.cumsum(hits.sum(axis=1))])
    curves, training = {}, {}
    best = (np.inf, None, None, None)
    best_of = dict.fromkeys(powers, (np.inf, None, None))  # each power's (score, degree, rho)

    def chunk_sums(start, deg):
        # one chunk's path fits and its sums for every (power, fit or loo),
        # on a worker thread (pure: the sums are added in chunk order below)
        stop = min(start + settings.chunk_size, fits.size)
        f = fits[start:stop]
        h = hits[start:stop]
        L = local[start:stop]
        slots = slot[offsets[start] : offsets[stop]]
        normals = np.broadcast_to(frames.basis[f, None, 2, :], (f.size, k, 3))[h]
        sums = {}
        for key, heights in zip(("fit", "loo"), _path_fits(L, deg, rhos), strict=True):
            move = (heights - L[:, :, 2:3])[h]  # (hits, R)
            along = move[:, None, :] * normals[:, :, None]
            for p in powers:
                scale = (frames.radius[f, None] * w[p][start:stop])[h]
                sums[p, key] = BlendAccumulator.partial(slots, scale, along)
        return stop, sums

    n_threads = default_n_threads()  # before the single-thread BLAS limit it follows
    for deg in settings.degrees:
        moves = {
            (p, key): BlendAccumulator(eval_ids.size, (3, rhos.size))
            for p in powers
            for key in ("fit", "loo")
        }
        starts = range(0, fits.size, settings.chunk_size)
        work = partial(chunk_sums, deg=deg)
        if len(starts) < n_threads:  # fewer chunks than threads: _path_fits' blocks on them
            tasks = map(work, starts)
            limit = contextlib.nullcontext()
        else:  # a chunk per task, one in flight per thread (each holds its path fits)
            tasks = ordered_map(work, starts, n_threads, ahead=1)
            limit = single_blas_thread()
        with limit:
            for stop, sums in tasks:
                for key, part in sums.items():
                    moves[key].add_partial(part)
                settings.log(f"blended LOO: {stop}/{fits.size} neighborhoods")
        for p in powers:
            err = {
                key: np.linalg.norm(moves[p, key].out / total[p][:, None, None], axis=1)
                for key in ("fit", "loo")
            }
            curves[deg, p] = mean = err["loo"].mean(axis=0)
            training[deg, p] = err["fit"].mean(axis=0)
            j = best_index(mean, "blended loo")
            if mean[j] < best_of[p][0]:
                best_of[p] = (float(mean[j]), deg, float(rhos[j]))
            if mean[j] < best[0]:
                best = (float(mean[j]), deg, float(rhos[j]), p)
    power = best[3]
    alternatives = {
        p: (
            best_of[p],
            {d: curves[d, p] for d in settings.degrees},
            {d: training[d, p] for d in settings.degrees},
        )
        for p in powers
    }
    if len(powers) > 1:
        settings.log(f"blended pooled choice: blend_power {power:g}")
    curves = {d: curves[d, power] for d in settings.degrees}
    training = {d: training[d, power] for d in settings.degrees}
    sel = _pooled_selection(best[:3], n, curves, training, settings, "blended pooled choice")
    return sel._replace(blend_power=power, blend_alternatives=alternatives)


def _refine_mode(refine, noise, spacing, blend=False):
    """``refine``, with ``"auto"`` decided by the noise: ``"planes"`` or ``"subset"``.

    ``noise``: the first pass's noise estimate (:func:`_noise_estimate`),
    ``spacing``: the cloud's mean nearest-neighbor distance, in the same
    units. The blended planes smooth the next pass's frames more than the
    fits do, which pays at high noise and costs a little near the
    two-pass threshold; below it the covering subset's fits were at least
    as accurate as all fits (measured in the user guide). With ``blend``
    (whose first pass blends its fits) ``"fit"`` below the threshold.
    """
    if refine != "auto":
        return refine
    if noise > _PLANES_NOISE_TO_SPACING * spacing:
        return "planes"
    return "fit" if blend else "subset"


def _noise_estimate(score, criterion):
    """Noise standard deviation along the normals implied by a pass score.

    The chosen fit's prediction error is dominated by the noise: for
    Gaussian noise of standard deviation sigma the mean absolute error is
    ``sigma * sqrt(2 / pi)`` (squared error: ``sigma**2``).
    """
    if criterion == "gcv":
        return float(np.sqrt(max(score, 0.0)))
    return float(score * np.sqrt(np.pi / 2))


#: Normal-consistency factor of the median absolute deviation: ``1.4826 *
#: median |e|`` estimates the standard deviation of Gaussian ``e``.
_MAD_TO_STD = 1.4826


def _mad_scores(residual, idx):
    """``|residual|`` over its neighborhood's MAD scale ``1.4826 * median |residual_j|``.

    ``residual`` ``(n,)`` of all points; ``idx`` ``(p, k)`` the neighborhoods
    of the points scored (the first member of each). Robust while fewer
    than half of the neighbors are outliers. Where the scale is 0 (an
    exactly fitted surface) a zero residual scores 0 and any other ``inf``.
    """
    e = np.abs(residual)
    sigma = _MAD_TO_STD * np.median(e[idx], axis=1)
    own = e[idx[:, 0]]
    with np.errstate(divide="ignore", invalid="ignore"):
        score = own / sigma
    score[(sigma == 0) & (own == 0)] = 0.0
    return score


def _rows_by_nearest(nearest):
    """``(order, start)``: the points whose nearest neighbor is ``j`` are
    ``order[start[j]:start[j + 1]]``."""
    order = np.argsort(nearest, kind="stable")
    start = np.searchsorted(nearest[order], np.arange(nearest.size + 1))
    return order, start


def _neighbor_residuals(frames, data_points, part, local, coef, poly, degree, by_nearest, out):
    """Heights of the points over the fit of their nearest neighbor, in its frame.

    A gross outlier dominates the PCA of its own neighborhood (its frame's
    "tangent plane" then contains it, and its own fit's residual is small),
    but not the frames of the points of the surface next to it. For the
    fits of the rows ``part`` (``local``, ``coef``, ``poly`` of degree
    ``degree``): every point ``i`` whose nearest other point ``j`` is one of
    them gets ``out[i] = w_i - s_j(u_i, v_i)`` (world units).
    """
    order, start = by_nearest
    counts = start[part + 1] - start[part]
    if not counts.sum():
        return
    which = np.repeat(np.arange(part.size), counts)  # position of j in part
    first = np.repeat(start[part] - np.cumsum(counts) + counts, counts)
    i = order[first + np.arange(which.size)]
    j = part[which]
    origin, basis, radius = frames.origin[j], frames.basis[j], frames.radius[j]
    loc = to_local(data_points, i[:, None], origin, basis, radius)  # (q, 1, 3)
    s = _heights_at(
        local[which], coef[which], poly[which], np.full(which.size, degree), loc[:, :, :2]
    )[:, 0]
    out[i] = (loc[:, 0, 2] - s) * radius


def _outlier_scores(frames, loo, neighbor, chunk_size):
    """The larger of the two residuals' scores (:func:`_mad_scores`), chunk by chunk.

    ``loo``: the exact leave-one-out residual of every point in its own fit
    (catches outliers near the surface, which do not tilt their frame);
    ``neighbor``: its residual over its nearest neighbor's fit
    (:func:`_neighbor_residuals`; catches the far ones).
    """
    n = loo.size
    out = np.empty(n)

    def work(start):  # rows apart: on threads (numpy's median releases the GIL)
        rows = np.arange(start, min(start + chunk_size, n))
        idx = frames.neighborhoods.rows(rows)
        out[rows] = np.maximum(_mad_scores(loo, idx), _mad_scores(neighbor, idx))

    run_chunks(work, list(range(0, n, chunk_size)))
    return out


def _heights_at(local, coef, poly, degree, uv):
    """Height fields ``s_i(u, v)`` of neighborhoods ``i``: ``uv`` (q, g, 2) -> (q, g).

    ``local`` ``(q, k, 3)``, ``coef`` ``(q, k)``, ``poly`` ``(q, 6)`` and
    ``degree`` ``(q,)`` are those of the ``q`` neighborhoods.
    """
    # the squared distances coordinate by coordinate: the same sums as over
    # a last axis of two, without the (q, g, k, 2) temporaries
    du = uv[:, :, None, 0] - local[:, None, :, 0]
    dv = uv[:, :, None, 1] - local[:, None, :, 1]
    du *= du
    dv *= dv
    du += dv
    phi = tps_from_sqdist(du, out=du)
    w = np.einsum("qgk,qk->qg", phi, coef)
    for deg in np.unique(degree):
        rows = degree == deg
        P = polynomial_matrix(uv[rows], polynomial_powers(2, int(deg)))
        w[rows] += np.einsum("qgm,qm->qg", P, poly[rows][:, : P.shape[-1]])
    return w


# --------------------------------------------------------------- estimator
def _first_pass_outliers(frames, selection, data_points, chunk_size):
    """Outlier scores of the unblended fits of ``selection`` (``blend="bands"``' first pass).

    The blended sizes the low and middle bands may keep, ``round(0.6 *
    n_neighbors)`` neighbors, let an outlier pull its own fits more (and
    score lower) than the ``n_neighbors`` of the first pass.
    """
    heights = _fit_heights(frames, selection, data_points, chunk_size, blend=False, normals=False)
    return _outlier_scores(frames, heights.loo, heights.neighbor, chunk_size)


def _gate_stop(stop, spacing, criterion):
    """``blend="auto"``'s first-pass ``stop`` (:func:`_select_pooled`).

    The choice of the first part of the sample is enough when its noise
    estimate is below ``_AUTO_NOISE_TO_SPACING`` spacings by
    ``_EARLY_MARGIN`` (the blended branch follows, and only that estimate
    is used) or when ``stop`` (``None``, or that of ``blend=False``) says
    so; otherwise the whole sample is scored, as by ``blend=False``.
    """
    low = _AUTO_NOISE_TO_SPACING * spacing / _EARLY_MARGIN

    def gate_stop(score):
        return _noise_estimate(score, criterion) <= low or (stop is not None and stop(score))

    return gate_stop


#: The fewest neighbors a degree-2 (quadric) fit takes.
_DEGREE2_MIN_NEIGHBORS = 10

#: Fitted attributes that only some fits make (``blend="held_out"``,
#: ``neighbor_sizes``, a DataFrame's columns): a refit without them removes them.
_OPTIONAL_ATTRIBUTES = (
    "blend_band_",
    "blend_scores_",
    "neighbor_scores_",
    "neighbor_selection_",
    "feature_names_in_",
)


class LocalTPSSmoother(OneToOneFeatureMixin, TransformerMixin, BaseEstimator):
    """Smooth a 3-D point cloud with local thin plate spline height fields.

    For every point: its ``n_neighbors`` nearest neighbors (scipy's
    ``cKDTree``), a local frame from PCA (the normal is the least-variance
    direction, oriented consistently over the cloud), heights ``w`` over
    the tangent plane, a thin plate spline height field ``w = s(u, v)``
    (coordinates divided by the neighborhood radius, so that one rho means
    the same smoothing everywhere) with the smoothing parameter and the
    polynomial degree chosen by ``criterion``, and the point projected onto
    its fit along the normal.

    Selection is ``"pooled"`` (one ``(degree, rho)`` for the whole cloud,
    the one with the smallest mean criterion over ``n_select`` randomly
    chosen neighborhoods: the paper's study averages its errors over points
    the same way) or ``"local"`` (each neighborhood its own). The bootstrap
    fits of all neighborhoods go through the batched small-system engine
    of :class:`~skrbf.ThinPlateSplineCV`, in chunks of bounded memory.

    Exact duplicate points are merged: the distinct points are smoothed
    and every row gets the result of its point, so :meth:`fit_transform`
    returns one row per input row.

    Read more in the :ref:`User Guide <surface>`, which also has the
    measured surface distances of each setting on the noisy bunny.

    Parameters
    ----------
    n_neighbors : int, default=50
        Neighborhood size ``k`` (the paper's 50), at least 5 (with 4,
        leaving a point out leaves the 3 a plane interpolates, so every
        criterion would be flat in rho).
    rhos : array-like of float or None, default=None
        Candidate smoothing parameters, in units of the squared
        neighborhood radius; ``None`` means 0 and 22 values from 1e-3 to
        1e4 (log-spaced). Large rho tends to the least-squares polynomial
        (plane or quadric: "jet" fitting).
    degree : {1, 2, "auto", "average"}, default="auto"
        Polynomial degree of the local fits; ``"auto"`` lets the criterion
        choose between 1 and 2 (degree 2 needs ``n_neighbors >= 15``);
        ``"average"`` smooths with degree 1 and with degree 2 (each with its
        own chosen rho and passes) and returns the mean of the two, a model
        average that is never far from the better of the two; the two
        fitted smoothers are in ``estimators_``.
    selection : {"pooled", "local"}, default="pooled"
        One choice for the cloud or one per neighborhood.
    criterion : {"bootstrap_loo", "loo", "gcv"}, default="loo"
        Eq. 7 (bootstrap leave-one-out), exact leave-one-out or GCV (which
        is undefined at rho = 0, so ``rhos`` must then hold a positive
        value). Exact leave-one-out needs no bootstrap fits.
    n_bootstraps : int, default=50
        Bootstrap sets per neighborhood (the paper's ``B``). A set whose
        distinct points cannot determine the polynomial part (possible for
        small neighborhoods with ``degree=2``) is drawn again, from
        ``random_state``.
    n_select : int or None, default=1000
        Neighborhoods sampled for the pooled choice (``None``: all). With
        ``degree="auto"`` and at least 800 of them (and not
        ``criterion="bootstrap_loo"``), every fourth is scored first, and a
        degree worse there than the best one by more than 4 standard errors
        of the paired differences, at every rho, is not scored on the others
        nor chosen (it could win only if they disagreed with the first
        quarter by as much; its curves in ``selection_curves_`` are then
        those of the first quarter). A criterion with an undefined (NaN)
        value there keeps every degree: ``criterion="gcv"`` is undefined
        at ``rho = 0``, which the default ``rhos`` hold, so with them GCV
        scores every degree on the whole sample.
    n_passes : int or "auto", default="auto"
        Passes. Each pass after the first rebuilds the neighborhoods and
        frames on the previous pass's smoothed cloud (better normals) and
        fits the *original* points again in them (so noise is not smoothed
        twice). ``"auto"`` makes a second pass when the noise standard
        deviation estimated from the first pass's criterion exceeds 0.75
        mean nearest-neighbor distances: PCA normals degrade when the
        noise is comparable to the point spacing.
    refine : {"auto", "fit", "planes", "plane", "subset"}, default="auto"
        How a pass that is not the last smooths the cloud whose
        neighborhoods and frames the next pass uses: ``"fit"`` with its local
        fits (at its chosen rho and degree; blended with ``blend=True``);
        ``"subset"`` with the fits of a subset of the neighborhoods (each
        point is among the nearest 64% of the members of a fitted one, 32
        of the default 50, and the others are projected onto that fit along
        its normal; not blended); ``"planes"`` with no fit,
        each point moved to the partition-of-unity
        mean of its projections onto the PCA planes of the neighborhoods it
        belongs to (the weights of ``blend``); ``"plane"``, each point
        projected onto its own neighborhood's PCA plane. ``"planes"`` and
        ``"plane"`` save the first pass's fits when two passes are made
        (most of that pass's time); ``"planes"`` is more accurate at high
        noise and slightly less near the two-pass threshold (measured in
        the :ref:`User Guide <surface>`, as is ``"subset"``, at least as
        accurate as ``"fit"`` below that). ``"auto"``: ``"planes"`` when the
        noise standard deviation estimated from the first pass's criterion
        (``noise_estimate_``) exceeds 1.1 mean nearest-neighbor distances,
        ``"subset"`` below (``"fit"`` with ``blend``); ``refine_`` holds the
        one used. The last pass always fits.
    scale_rho_by_size : bool, default=True
        Fit bootstrap sets with ``rho * n_b / k`` (see
        :class:`~skrbf.ThinPlateSplineCV`).
    store_curves : bool, default=False
        Keep the per-point criterion curves of ``"local"`` selection in
        ``curves_``.
    blend : bool, "auto", "held_out" or "bands", default="bands"
        Instead of projecting each point onto its own fit, evaluate every
        local fit at all of its members and combine the estimates of each
        point with partition-of-unity weights (``(1 - q**2)**2``, ``q`` the
        distance from the neighborhood's own point over the largest);
        rho and degree are then chosen by the exact leave-one-out error of
        the *blended* output (pooled over about ``n_select`` points in
        clusters). Needs ``selection="pooled"`` and ``criterion="loo"``.
        :meth:`transform` still projects onto single fits. ``"auto"``
        decides from the data: the first pass of ``blend=False`` is made
        (neighborhoods, frames, the pooled choice) and when its noise
        estimate is at most 0.75 mean nearest-neighbor distances (the
        threshold of ``n_passes="auto"``) the cloud is smoothed as by
        ``blend=True, blend_power="auto"`` with ``round(0.6 *
        n_neighbors)`` neighbors (30 for the default 50; the ``blend_power``
        parameter is then not used), otherwise as by ``blend=False`` (whose
        first pass that was); ``blend_``, ``n_neighbors_`` and
        ``gate_noise_estimate_`` say which. Not with ``neighbor_sizes`` nor
        ``degree="average"``. That first pass's pooled choice stops at every
        fourth of its sampled neighborhoods when they put the noise 15%
        below the threshold (the blended branch follows; with at least 800
        of them), else scores all of them as ``blend=False`` does. Measured
        against ``blend=False`` in :ref:`surface_benchmark`.
        ``"held_out"`` decides by evidence instead of a threshold: the same
        two settings (``blend=False`` with ``n_neighbors``, ``blend=True,
        blend_power="auto"`` with ``round(0.6 * n_neighbors)``) are each
        fitted, with 0.9 times their neighbors, to 90% of the distinct
        points (10% held out of everything, drawn from ``random_state``),
        and the one whose blended surface is nearer the held-out points
        (root-mean-square distance along the PCA normal of each held-out
        point's ``n_neighbors`` nearest kept points, each distance clipped
        at 3 robust standard deviations so that outliers do not decide) is
        fitted to all points; ``blend_``, ``n_neighbors_`` and ``blend_scores_`` say which
        and why. Costs the two fits to 90% and the chosen one. Not with
        ``neighbor_sizes`` nor ``degree="average"``.
        ``"bands"`` (the default since this version; ``blend=False``
        before) uses each of these where it was measured to be right, by
        the noise estimate of ``blend=False``'s first pass (as ``"auto"``)
        over the mean nearest-neighbor distance: at most 0.75,
        ``blend=True, blend_power="auto"`` with
        ``neighbor_sizes=(round(0.6 * n_neighbors), n_neighbors)`` (the
        size with the smaller blended criterion; when that is
        ``n_neighbors``, ``2 * n_neighbors`` is fitted too and kept if its
        criterion is smaller still); above 0.75 and at most
        1.1 (the threshold of ``refine="auto"``), ``"held_out"``'s choice;
        above 1.1, ``blend=False``. ``blend_band_`` says which
        (:mod:`skrbf.surface._blend_bands`). Costs a fit per size in the
        low band (the doubled size about four times the cost of
        ``n_neighbors``) and ``"held_out"``'s three in the middle one
        (about four times ``blend=False``'s CPU time; the same in the high
        band).
        With settings that no blended smoothing serves (``neighbor_sizes``,
        ``degree="average"``, ``selection="local"``, a criterion other
        than ``"loo"``, or ``degree=2`` with fewer than 16 neighbors, which
        ``"auto"`` and ``"held_out"`` refuse) it smooths as
        ``blend=False``, without ``blend_band_``. In the low and middle
        bands ``outlier_score_`` is that of the first pass's unblended fits
        (see there). It is the most accurate of the four on the benchmark
        clouds (surface-distance ratio; :ref:`surface_benchmark`).
    blend_power : float, array-like of float or "auto", default=2.0
        With ``blend``, the partition-of-unity weights are ``(1 -
        q**2)**p`` (``p`` positive): smaller powers weigh the fits that hold
        a point more evenly, larger ones favor those centred near it. With
        several candidates the blended leave-one-out criterion chooses
        ``p`` together with rho and the degree, from the same local fits
        (each blended with every candidate's weights: a few more sums, no
        more fits); ``blend_power_`` holds the choice. ``"auto"``: the
        candidates 2, 1 and 0.5 when the noise standard deviation
        estimated from the first pass's best score at ``p = 2`` is at most
        0.75 mean nearest-neighbor distances (where ``n_passes="auto"``
        makes one pass), and 2 above, where the
        criterion's bias (see ``neighbor_sizes``) favors the smaller
        powers wrongly (measured in :ref:`surface_benchmark`).
    neighbor_sizes : array-like of int or None, default=None
        Candidate neighborhood sizes: one smoother is fitted per size and
        the one with the smallest criterion (its kept pass's score, the
        criterion that also chooses rho and the degree; with ``blend``,
        the blended output's leave-one-out error at the same evaluation
        points for every size) is kept; ``n_neighbors`` is then ignored.
        Costs one fit per size. ``None``: ``n_neighbors``. The criterion
        leaves each point out of the fits but not out of the neighborhoods
        and PCA frames, so when the noise is comparable to the point spacing it can favor
        sizes too small (measured in :ref:`surface_benchmark`); see
        ``neighbor_selection``.
    neighbor_selection : {"criterion", "held_out", "auto"}, default="criterion"
        How ``neighbor_sizes`` are compared: by that criterion, or by the
        error of held-out points: 10% of the distinct points (drawn from
        ``random_state``) are left out of everything (neighborhoods,
        frames, passes, the choice of rho and degree), a smoother with
        ``0.9 * k`` neighbors (the same extent at the kept density) is
        fitted to the others for each size, and each held-out point's
        distance to the blended surface of its fits (their moves combined
        along one common direction) is averaged; the chosen size is then
        fitted to all points (one fit per size and one more). ``"auto"``:
        every size is fitted to all points and compared by the criterion,
        and when the chosen fit's ``noise_estimate_`` exceeds 0.75 mean
        nearest-neighbor distances (where ``n_passes="auto"`` refines the
        frames, and where the criterion's bias sets in) again by the
        held-out error, keeping that size's fit (one more fit per size
        then). ``"held_out"`` and ``"auto"`` are not for
        ``degree="average"``.
    outlier_threshold : float, default=4.0
        ``outlier_mask_`` flags the points whose ``outlier_score_`` exceeds
        this (in units of the estimated local noise standard deviation: 4
        flags about 0.01% of the points of a Gaussian-noise cloud without
        outliers, 3 about 0.3%). Only the mask depends on it; the smoothing
        does not.
    chunk_size : int, default=2000
        Neighborhoods per batch.
    n_jobs : int, default=None
        joblib workers for the bootstrap fits (``criterion="bootstrap_loo"``).
        ``None`` means 1 unless in a :func:`joblib.parallel_config` context;
        ``-1`` means all processors. Results do not depend on it.
    random_state : int, RandomState instance or None, default=None
        Seeds the neighborhood sample and the bootstrap draws.
    verbose : int, default=0
        Progress messages when > 0.

    Attributes
    ----------
    smoothed_points_ : ndarray of shape (n_points, 3)
        The result (what :meth:`fit_transform` returns).
    normals_ : ndarray of shape (n_points, 3)
        Unit normals from the fitted surfaces' gradients: the normalized
        mean of the normals at the point of every local fit it belongs to
        (each fit's normal ``(-s_u, -s_v, 1)`` in its frame). Consistently
        oriented, on the side of the frame normals (``"average"``: the
        normalized sum of the two smoothers' normals).
    frame_normals_ : ndarray of shape (n_points, 3)
        Unit normals of the kept pass's PCA frames, consistently oriented
        (Hoppe et al. 1992): what ``normals_`` held before it came from
        the gradients.
    outlier_score_ : ndarray of shape (n_points,)
        The distance of each point to the local surface in units of the
        estimated local noise standard deviation: the larger of two
        residuals, each divided by ``1.4826`` times the median of the same
        residuals over the point's neighborhood: the exact leave-one-out
        residual in its own fit (along its frame normal), and its height
        over the fit of its nearest neighbor (whose frame a far outlier
        does not tilt). Statistical outlier removal keeps the points whose
        score is small. With ``blend="bands"`` (the default) in its low and
        middle bands, the scores are computed from the unblended fits of
        the first pass with ``n_neighbors`` neighbors, whatever the
        smoothing chose (its smaller blended fits let an outlier pull them).
    outlier_mask_ : ndarray of bool, of shape (n_points,)
        ``outlier_score_ > outlier_threshold``. ``fit_transform`` still
        returns every row: drop outliers with
        ``smoothed[~smoother.outlier_mask_]``.
    rho_ : ndarray of shape (n_points,) or (n_points, 2)
        The rho of each point's fit (pooled selection: all equal). With
        ``degree="average"`` column ``j`` belongs to the smoother of
        degree ``j + 1``.
    degree_ : ndarray of int, of the shape of ``rho_``
        The polynomial degree of each point's fit.
    rhos_ : ndarray of shape (n_rhos,)
        The candidate grid.
    selection_curves_ : dict of int to ndarray of shape (n_rhos,)
        ``{degree: mean criterion along rhos_}`` of the kept pass, in
        world units, over the sampled neighborhoods (pooled; for a degree
        left out after the first quarter of them, see ``n_select``, over
        that quarter) or all of them (local).
    training_curves_ : dict of int to ndarray of shape (n_rhos,)
        The same for the training error.
    curves_ : ndarray of shape (n_points, n_degrees, n_rhos) or None
        Each point's criterion curves (world units) for ``"local"``
        selection with ``store_curves=True``; ``None`` otherwise.
    neighbors_ : ndarray of shape (n_points, n_neighbors)
        Neighborhoods of the kept pass (each point first), as row indices
        of the fitted points; a repeated point is represented by its first
        occurrence. (``"average"``: those of the degree-1 smoother.)
    pass_scores_ : ndarray of shape (n_passes_,)
        The criterion of each pass (world units; lower is better). With
        ``degree="average"``: the mean of the two smoothers' scores of the
        smoothing each uses after that pass. A pooled pass whose choice
        is not used (plane projections follow it: ``refine_="planes"`` or
        ``"plane"``) is scored on every fourth of its ``n_select``
        neighborhoods when they show that (for the first pass: a noise
        estimate 15% above the thresholds of ``n_passes`` and ``refine``)
        and there are at least 800; not with ``criterion="bootstrap_loo"``.
    n_passes_ : int
        Number of passes made (``"average"``: the larger of the two).
    noise_estimate_ : float
        The noise standard deviation along the normals estimated from the
        first pass's score, which ``n_passes="auto"`` compares with the
        point spacing (``"average"``: the mean of the two smoothers').
    blend_power_ : float
        The power of the blending weights of the kept pass: with ``blend``
        the chosen candidate of ``blend_power``, otherwise its first
        (unused by the smoothing; ``neighbor_selection="held_out"``
        blends with it). ``degree="average"``: a tuple, the
        degree-1 and degree-2 smoothers'.
    refine_ : str
        How the passes before the last smoothed the cloud, ``"fit"``,
        ``"subset"``, ``"planes"`` or ``"plane"`` (``refine="auto"``:
        decided by ``noise_estimate_``), or ``"none"`` when one pass was
        made (``n_passes_ == 1``: no pass before the last, whatever
        ``refine``); ``"average"``: a tuple, the degree-1 and degree-2
        smoothers'.
    estimators_ : list of LocalTPSSmoother
        The fitted degree-1 and degree-2 smoothers of ``degree="average"``;
        empty otherwise.
    n_neighbors_ : int
        The neighborhood size of the kept smoothing: ``n_neighbors``, the
        chosen size with ``neighbor_sizes``, and ``round(0.6 *
        n_neighbors)`` in ``blend="auto"``'s blended branch (and when
        ``blend="held_out"`` keeps the blended candidate).
    blend_ : bool
        Whether the kept smoothing blends (``blend=True``, ``"auto"``
        below its threshold, or ``"held_out"``'s choice).
    gate_noise_estimate_ : float or None
        With ``blend="auto"`` (and ``"bands"``): the noise estimate of the first pass of
        ``blend=False`` that decided ``blend_`` (world units; compared with
        0.75 mean nearest-neighbor distances; in the blended branch possibly
        from every fourth sampled neighborhood, see ``blend``); ``None``
        otherwise. In the blended branch ``noise_estimate_`` is the blended
        smoother's own.
    blend_band_ : {"low", "middle", "high"}
        Only with ``blend="bands"`` (the default) where it can blend: the
        band of ``gate_noise_estimate_`` that decided the smoothing (see
        ``blend``).
    blend_scores_ : dict of bool to float
        Only with ``blend="held_out"`` (and ``"bands"`` in its middle
        band): the held-out error of the
        unblended (``False``) and the blended (``True``) candidate (world
        units; the smaller was kept, a tie keeps ``False``).
    neighbor_scores_ : dict of int to float
        Only with ``neighbor_sizes`` (and ``blend="bands"`` in its low
        band): the criterion of each size (world
        units; the smallest was chosen), or, where held-out points chose
        (``neighbor_selection_ == "held_out"``), its held-out error.
    neighbor_selection_ : str
        Only with ``neighbor_sizes``: which comparison chose the size,
        ``"criterion"`` or ``"held_out"`` (with ``neighbor_selection="auto"``
        it depends on the noise estimate).
    n_features_in_ : int
        Always 3.
    feature_names_in_ : ndarray of shape (3,)
        The column names of the points when they were a DataFrame with
        string column names; absent otherwise. :meth:`get_feature_names_out`
        gives them (or ``x0, x1, x2``): the output columns are the input's,
        so ``set_output(transform="pandas")`` makes :meth:`fit_transform` and
        :meth:`transform` return DataFrames with the input's columns.

    See Also
    --------
    skrbf.ThinPlateSplineCV : one surface z = f(x, y), all criteria.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf.surface import LocalTPSSmoother
    >>> rng = np.random.default_rng(0)
    >>> uv = rng.uniform(-1, 1, size=(400, 2))
    >>> clean = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0])])
    >>> noisy = clean + rng.normal(scale=0.02, size=clean.shape)
    >>> smoother = LocalTPSSmoother(n_neighbors=30, n_bootstraps=10, n_select=100,
    ...                             random_state=0)
    >>> smoothed = smoother.fit_transform(noisy)
    >>> bool(np.abs(smoothed - clean)[:, 2].mean() < np.abs(noisy - clean)[:, 2].mean())
    True
    """

    _parameter_constraints: dict = {
        "n_neighbors": [Interval(Integral, MIN_NEIGHBORS, None, closed="left")],
        "rhos": [None, "array-like"],
        "degree": [StrOptions({"auto", "average"}), Interval(Integral, 1, 2, closed="both")],
        "selection": [StrOptions({"pooled", "local"})],
        "criterion": [StrOptions(set(SMOOTHER_CRITERIA))],
        "n_bootstraps": [Interval(Integral, 1, None, closed="left")],
        "n_select": [None, Interval(Integral, 1, None, closed="left")],
        "n_passes": [StrOptions({"auto"}), Interval(Integral, 1, None, closed="left")],
        "refine": [StrOptions({"auto", "fit", "plane", "planes", "subset"})],
        "scale_rho_by_size": ["boolean"],
        "store_curves": ["boolean"],
        "blend": ["boolean", StrOptions({"auto", "held_out", "bands"})],
        "blend_power": [
            StrOptions({"auto"}),
            Interval(Real, 0, None, closed="neither"),
            "array-like",
        ],
        "neighbor_sizes": [None, "array-like"],
        "neighbor_selection": [StrOptions({"criterion", "held_out", "auto"})],
        "outlier_threshold": [Interval(Real, 0, None, closed="left")],
        "chunk_size": [Interval(Integral, 1, None, closed="left")],
        "n_jobs": [Integral, None],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        n_neighbors=50,
        rhos=None,
        *,
        degree="auto",
        selection="pooled",
        criterion="loo",
        n_bootstraps=50,
        n_select=1000,
        n_passes="auto",
        refine="auto",
        scale_rho_by_size=True,
        store_curves=False,
        blend="bands",
        blend_power=2.0,
        neighbor_sizes=None,
        neighbor_selection="criterion",
        outlier_threshold=4.0,
        chunk_size=2000,
        n_jobs=None,
        random_state=None,
        verbose=0,
    ):
        self.n_neighbors = n_neighbors
        self.rhos = rhos
        self.degree = degree
        self.selection = selection
        self.criterion = criterion
        self.n_bootstraps = n_bootstraps
        self.n_select = n_select
        self.n_passes = n_passes
        self.refine = refine
        self.scale_rho_by_size = scale_rho_by_size
        self.store_curves = store_curves
        self.blend = blend
        self.blend_power = blend_power
        self.neighbor_sizes = neighbor_sizes
        self.neighbor_selection = neighbor_selection
        self.outlier_threshold = outlier_threshold
        self.chunk_size = chunk_size
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.verbose = verbose

    # ----------------------------------------------------------- validation
    def _check_points(self, points, *, fitting):
        X = check_array(points, dtype=np.float64, ensure_min_samples=1, input_name="points")
        if X.shape[1] != 3:
            raise ValueError(f"points must have shape (n_points, 3); got shape {X.shape}.")
        if fitting and X.shape[0] < self.n_neighbors:
            raise ValueError(
                f"n_neighbors={self.n_neighbors} needs at least that many points; got {X.shape[0]}."
            )
        return X

    def _check_distinct(self, X):
        """Distinct points of ``X`` (see :func:`_distinct_points`), enough of them."""
        Xd, row_of, first = _distinct_points(X)
        if Xd.shape[0] < self.n_neighbors:
            raise ValueError(
                f"n_neighbors={self.n_neighbors} needs at least that many distinct points; "
                f"got {Xd.shape[0]} distinct among {X.shape[0]} (exact duplicates are merged)."
                + (" All points are identical: they span no surface." if Xd.shape[0] == 1 else "")
            )
        return Xd, row_of, first

    def _degrees(self):
        if self.degree == "auto":
            return (1, 2) if self.n_neighbors >= 15 else (1,)
        if self.degree == 2 and self.n_neighbors < _DEGREE2_MIN_NEIGHBORS:
            raise ValueError(
                f"degree=2 needs n_neighbors >= {_DEGREE2_MIN_NEIGHBORS} (a quadric has 6 "
                "coefficients and "
                f"bootstrap sets hold ~63% of the points); got {self.n_neighbors}."
            )
        return (int(self.degree),)

    def _grid(self):
        if self.rhos is None:
            return DEFAULT_RHOS.copy()
        rhos = check_rhos(self.rhos)
        if self.criterion == "gcv" and not np.any(rhos > 0):
            raise ValueError(
                "criterion='gcv' is undefined at rho = 0 (the fit interpolates, so GCV's "
                f"denominator vanishes): rhos must contain a positive value; got {self.rhos!r}."
            )
        return rhos

    def _blend_powers(self):
        return check_blend_powers(self.blend_power)

    def _settings(self):
        return _Settings(
            degrees=self._degrees(),
            criterion=self.criterion,
            n_bootstraps=self.n_bootstraps,
            n_select=self.n_select,
            scale_rho_by_size=self.scale_rho_by_size,
            chunk_size=self.chunk_size,
            n_jobs=effective_n_jobs(self.n_jobs),
            log=self._log,
            blend_powers=self._blend_powers(),
        )

    def _log(self, msg):
        if self.verbose > 0:
            print(f"[LocalTPSSmoother] {msg}", flush=True)

    # ------------------------------------------------------------------ fit
    def _select(self, frames, X, rhos, rng, settings, stop=None):
        """The ``(degree, rho)`` choice of one pass (:class:`_Selection`).

        ``stop``: see :func:`_select_pooled` (only the pooled choice uses it).
        """
        if self.blend is True:
            return _select_blended(frames, X, rhos, rng, settings)
        if self.selection == "pooled":
            return _select_pooled(frames, X, rhos, rng, settings, stop)
        return _select_local(frames, X, rhos, rng, settings)

    def _unused_choice(self, it, max_passes, refine, spacing):
        """``stop`` for pass ``it``'s choice (:func:`_select_pooled`), or ``None``.

        A pass that plane projections follow uses its choice only for its
        score (and, the first, for the noise estimate): it may stop at the subset
        when that says that the choice is not used. For the first pass that
        is when its noise estimate exceeds the thresholds of a second pass
        (``n_passes="auto"``) and of ``refine="auto"``'s planes, by
        ``_EARLY_MARGIN``.
        """
        if it == max_passes - 1 or self.refine in ("fit", "subset"):  # the choice is fitted
            return None
        if it > 0:  # the passes and the mode are known by now
            return (lambda score: True) if refine in ("plane", "planes") else None
        need = _AUTO_NOISE_TO_SPACING if self.n_passes == "auto" else 0.0
        if self.refine == "auto":
            need = max(need, _PLANES_NOISE_TO_SPACING)
        limit = _EARLY_MARGIN * need * spacing
        return lambda score: _noise_estimate(score, self.criterion) > limit

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, points, y=None):
        """Smooth the cloud; the result is in ``smoothed_points_``.

        Parameters
        ----------
        points : array-like of shape (n_points, 3)
            The point cloud.
        y : None
            Ignored.

        Returns
        -------
        self : LocalTPSSmoother
            The fitted smoother.

        Raises
        ------
        ValueError
            For points of the wrong shape, with NaN or infinity, or fewer
            than ``n_neighbors`` distinct ones; for a neighborhood whose
            points are collinear (no surface); for ``degree=2`` with fewer
            than 10 neighbors; for negative rhos, and for
            ``criterion="gcv"`` without a positive rho.
        """
        # The attributes only some fits make: this fit's alone once it succeeds;
        # a fit that fails leaves the previous one as it was.
        previous = {a: self.__dict__.pop(a) for a in _OPTIONAL_ATTRIBUTES if a in vars(self)}
        try:
            self._fit_points(points)
        except BaseException:
            self.__dict__.update(previous)
            raise
        # column names of a DataFrame (feature_names_in_, get_feature_names_out)
        _check_feature_names(self, points, reset=True)
        return self

    def _fit_points(self, points):
        """:meth:`fit` but for the attributes only some fits make (``_OPTIONAL_ATTRIBUTES``).

        A clone that :func:`~._neighbor_sizes.fit_neighbor_sizes` marks
        (``_defer_final``) stops before its last pass's fits: it gets
        ``pass_scores_`` and a ``_finish_fit()`` that makes the fits and the
        other attributes (the same as an undeferred fit).
        """
        defer = self.__dict__.pop("_defer_final", False)
        # a clone whose fits blend_held_out_lengths evaluates at held-out points
        keep_fits = self.__dict__.pop("_keep_fits", False)
        self.__dict__.pop("_finish_fit", None)  # of an earlier deferred fit
        self._check_blend_settings()
        if self.blend == "bands" and not self._bands_can_blend():
            # settings no blended smoothing serves: the default smooths as blend=False
            self._adopt(clone(self).set_params(blend=False).fit(points))
            return self
        gate = self.blend in ("auto", "bands")  # both decide from blend=False's first pass
        if self.blend == "held_out":
            return self._fit_blend_held_out(self._check_points(points, fitting=True))
        if self.neighbor_sizes is not None:
            return self._fit_neighbor_sizes(self._check_points(points, fitting=False))
        X = self._check_points(points, fitting=True)
        if self.degree == "average":
            return self._fit_average(X)
        rhos = self._grid()
        settings = self._settings()
        powers = settings.blend_powers
        blend = self.blend is True  # blend="auto": the first pass is that of blend=False
        Xd, row_of, first = self._check_distinct(X)
        unit = _power_of_two_scale(Xd)  # 1.0 but for extreme extents
        Xs = Xd if unit == 1.0 else Xd / unit
        rng = check_random_state(self.random_state)
        t0 = time.perf_counter()
        auto = self.n_passes == "auto"
        max_passes = 2 if auto else int(self.n_passes)
        frame_points = Xs
        scores = []
        spacing = mean_nn_distance(Xs)
        refine = None  # decided by the first pass

        def log_pass(it, sel):
            self._log(
                f"pass {it + 1}: degree {np.unique(sel.degree)}, rho median "
                f"{np.median(sel.rho):g}, criterion {sel.score:.4g} "
                f"({time.perf_counter() - t0:.1f} s)"
            )

        for it in range(max_passes):
            weights = partial(_blend_weights, power=powers[0]) if blend else None
            if it == 0:
                frames = _first_frames(Xs, self.n_neighbors, weights)
            else:
                frames = build_frames(frame_points, Xs, self.n_neighbors, member_weights=weights)
            stop = self._unused_choice(it, max_passes, refine, spacing)
            if gate and it == 0:
                stop = _gate_stop(stop, spacing, self.criterion)
            sel = self._select(frames, Xs, rhos, rng, settings, stop)
            if it == 0 and blend and isinstance(self.blend_power, str):
                sel, settings = auto_blend_power(sel, settings, Xs)
            if blend and sel.blend_power != powers[0]:
                frames = with_blend_totals(
                    frames, Xs, partial(_blend_weights, power=sel.blend_power)
                )
            scores.append(sel.score)
            if it == 0:
                noise = _noise_estimate(sel.score, self.criterion)
                low = gate and noise <= _AUTO_NOISE_TO_SPACING * spacing
                middle = self.blend == "bands" and noise <= _PLANES_NOISE_TO_SPACING * spacing
                if low or middle:
                    bands = self.blend == "bands"
                    # blend="bands": the outlier scores of this pass's unblended fits
                    outliers = (
                        _first_pass_outliers(frames, sel, Xs, self.chunk_size)[row_of]
                        if bands
                        else None
                    )
                    # the branch starts afresh, but for these frames of the points
                    token = _GATE_FRAMES.set((Xs, frames))
                    frames = sel = None
                    try:
                        if bands:
                            band = "low" if low else "middle"
                            return self._fit_band(X, noise * unit, band, outliers)
                        return self._fit_blended_branch(X, noise * unit)
                    finally:
                        _GATE_FRAMES.reset(token)
                refine = _refine_mode(self.refine, noise, spacing, blend)
            # PCA frames are reliable at low noise: then one pass
            final = it == max_passes - 1 or (auto and noise <= _AUTO_NOISE_TO_SPACING * spacing)
            if final:  # its fits: finish() below
                break
            if refine == "planes":
                heights = _plane_heights(frames, Xs, self.chunk_size)
            elif refine == "plane":
                heights = _Heights(_own_plane(frames, Xs), None, None, None)
            elif refine == "subset":
                heights = _subset_heights(frames, sel, Xs, self.chunk_size)
            else:
                # a pass that only feeds the next pass's frames needs only the
                # smoothed points (no gradients, LOO residuals or normals)
                heights = _fit_heights(
                    frames,
                    sel,
                    Xs,
                    self.chunk_size,
                    blend=blend,
                    full=False,
                    blend_power=sel.blend_power,
                )
            log_pass(it, sel)
            frame_points = heights.smoothed
            frames = sel = heights = None  # free this pass's arrays before the next

        def world(values):  # criteria back to world units
            return _to_world(values, unit, self.criterion)

        def finish(frames=frames, sel=sel, frame_points=frame_points):
            """The last pass's fits, then the fitted attributes."""
            self.__dict__.pop("_finish_fit", None)
            # the fits kept (as _fits makes them) while the pass holds its neighbor indices
            memo = _FitMemo()
            heights = _fit_heights(
                frames,
                sel,
                Xs,
                self.chunk_size,
                blend=blend,
                blend_power=sel.blend_power,
                memo=memo if keep_fits and frames.neighborhoods.held is not None else None,
            )
            log_pass(it, sel)
            kept = _Pass(frame_points, frames, sel, heights)
            sel, frames = kept.selection, kept.frames
            keep_curves = self.store_curves and sel.point_curves is not None

            heights = kept.heights
            score = _outlier_scores(frames, heights.loo, heights.neighbor, self.chunk_size)
            if np.array_equal(row_of, np.arange(row_of.size)):

                def rows(values):  # no duplicates: the arrays themselves, no copies
                    return values

            else:

                def rows(values):
                    return values[row_of]

            self.smoothed_points_ = rows(
                heights.smoothed * unit if unit != 1.0 else heights.smoothed
            )
            self.normals_ = rows(heights.normals)
            self.frame_normals_ = frames.basis[row_of, 2]
            self.outlier_score_ = rows(score)
            self.outlier_mask_ = self.outlier_score_ > self.outlier_threshold
            self.rho_ = rows(sel.rho)
            self.degree_ = rows(sel.degree)
            self.rhos_ = rhos
            self.selection_curves_ = {d: world(c) for d, c in sel.curves.items()}
            self.training_curves_ = {d: c * unit for d, c in sel.training_curves.items()}
            self.curves_ = world(sel.point_curves[row_of]) if keep_curves else None
            self.pass_scores_ = world(scores)
            self.n_passes_ = len(scores)
            self.noise_estimate_ = noise * unit
            self.blend_power_ = sel.blend_power if blend else powers[0]
            self.refine_ = refine if len(scores) > 1 else "none"  # no pass before the last
            self.blend_ = blend
            self.n_neighbors_ = self.n_neighbors
            self.gate_noise_estimate_ = noise * unit if gate else None
            if self.blend == "bands":
                self.blend_band_ = "high"
            self.estimators_ = []
            self.n_features_in_ = 3
            # the per-point criterion curves (local selection) are only kept in curves_
            self._pass = kept._replace(selection=sel._replace(point_curves=None))
            self._fit_memo = memo
            self._unit = unit
            self._data_points = Xd
            self._data_scaled = Xs
            self._row_of = row_of
            self._first = first
            return self

        if defer:  # fit_neighbor_sizes: the last pass's score first, its fits if kept
            self.pass_scores_ = world(scores)
            self._finish_fit = finish
            return self
        return finish()

    def _check_blend_settings(self):
        """The settings ``blend`` cannot serve (for ``True``, ``"auto"`` and ``"held_out"``).

        The modes that choose between ``blend=True`` and ``False`` do not take
        ``neighbor_sizes`` nor ``degree="average"``, and their blended
        candidate's :func:`_auto_blend_neighbors` must suit ``degree=2``;
        blending needs ``selection="pooled"`` and ``criterion="loo"``.
        ``blend="bands"`` (the default) is not checked: with these settings
        it smooths as ``blend=False`` (:meth:`_bands_can_blend`).
        """
        if self.blend is False or self.blend == "bands":
            return
        choosing = isinstance(self.blend, str)
        if choosing and (self.neighbor_sizes is not None or self.degree == "average"):
            raise ValueError(
                f"blend={self.blend!r} chooses between two settings of one smoother (blend=True "
                "and False); it does not support neighbor_sizes or degree='average' (use "
                "blend=True or False with them)."
            )
        fewest = _DEGREE2_MIN_NEIGHBORS
        if choosing and self.degree == 2 and _auto_blend_neighbors(self.n_neighbors) < fewest:
            smallest = next(
                k for k in itertools.count(fewest) if _auto_blend_neighbors(k) >= fewest
            )
            raise ValueError(
                f"blend={self.blend!r} with degree=2 blends fits of round(0.6 * n_neighbors) "
                f"neighbors, which degree 2 needs to be at least {fewest}: n_neighbors >= "
                f"{smallest}; got {self.n_neighbors}."
            )
        if self.selection != "pooled" or self.criterion != "loo":
            raise ValueError(
                f"blend={self.blend!r} chooses rho by the blended output's exact leave-one-out "
                "error: it needs selection='pooled' and criterion='loo'; got "
                f"selection={self.selection!r}, criterion={self.criterion!r}."
            )

    def _bands_can_blend(self):
        """Whether ``blend="bands"`` can blend with these settings (those of ``"auto"``)."""
        try:
            clone(self).set_params(blend="auto")._check_blend_settings()
        except ValueError:
            return False
        return True

    def _adopt(self, fitted):
        """Take the fitted attributes of ``fitted``, a fitted clone, as this smoother's own."""
        params = fitted.get_params(deep=False)
        self.__dict__.update({a: v for a, v in vars(fitted).items() if a not in params})

    def _fit_blended_branch(self, X, gate_noise):
        """``blend="auto"`` below the threshold: the fit of the blended setting.

        A clone with ``blend=True``, :func:`_auto_blend_neighbors` neighbors
        and ``blend_power=_AUTO_BLEND_POWER`` (the same ``random_state``, so
        the same result as that smoother) fitted to ``X``; its fitted
        attributes become this smoother's.
        """
        k = _auto_blend_neighbors(self.n_neighbors)
        self._log(f"noise estimate {gate_noise:.4g} at most the threshold: blend with k={k}")
        sub = clone(self).set_params(blend=True, n_neighbors=k, blend_power=_AUTO_BLEND_POWER)
        self._adopt(sub.fit(X))
        self.gate_noise_estimate_ = gate_noise
        return self

    def _fit_band(self, X, gate_noise, band, outliers):
        """``blend="bands"`` in its low or middle band (:func:`~._blend_bands.fit_band`).

        ``outliers``: the outlier scores of the first pass's unblended fits
        (per row of ``X``), kept as ``outlier_score_``.
        """
        self._log(f"noise estimate {gate_noise:.4g}: blend='bands' in its {band} band")
        fitted, scores = fit_band(self, X, band)
        self._adopt(fitted)
        self.outlier_score_ = outliers
        self.outlier_mask_ = outliers > self.outlier_threshold
        if band == "middle":
            self.blend_scores_ = scores
        self.gate_noise_estimate_ = gate_noise
        self.blend_band_ = band
        return self

    def _fit_blend_held_out(self, X):
        """``blend="held_out"``: the candidate nearer the held-out points, fitted to ``X``."""
        best, scores = fit_blend_held_out(self, X)
        self._adopt(best)
        self.blend_scores_ = scores
        return self

    def _fit_neighbor_sizes(self, X):
        """``neighbor_sizes``: the fitted smoother of the size with the smallest criterion."""
        sizes = check_neighbor_sizes(self.neighbor_sizes, X.shape[0])
        how = self.neighbor_selection
        if how in ("held_out", "auto") and self.degree == "average":
            raise ValueError(
                f"neighbor_selection={how!r} scores the blended surface of one smoother; "
                "it does not support degree='average'."
            )
        if how == "held_out":
            best, scores = fit_neighbor_sizes_held_out(self, X, sizes, HELD_OUT_FRACTION)
        elif how == "auto":
            best, scores, how = fit_neighbor_sizes_auto(self, X, sizes, HELD_OUT_FRACTION)
        else:
            best, scores = fit_neighbor_sizes(self, X, sizes)
        self._adopt(best)
        self.n_neighbors_ = best.n_neighbors
        self.neighbor_scores_ = dict(zip(sizes, scores.tolist(), strict=True))
        self.neighbor_selection_ = how
        return self

    @property
    def neighbors_(self):
        """ndarray of shape (n_points, n_neighbors): the kept pass's neighborhoods.

        Each point first, as row indices of the fitted points; a repeated
        point is represented by its first occurrence (``"average"``: those of
        the degree-1 smoother). Computed on access from the k-d tree of the
        kept pass (the same indices the fits used), so that the fitted
        smoother holds nothing of size ``n_points * n_neighbors``.
        """
        check_is_fitted(self, "smoothed_points_")
        if self.estimators_:
            return self.estimators_[0].neighbors_
        nb = self._pass.frames.neighborhoods
        return self._first[nb.rows(np.arange(len(nb)))][self._row_of]

    def _fit_average(self, X):
        """``degree="average"``: the mean of the degree-1 and degree-2 smoothings."""
        if self.n_neighbors < 15:
            raise ValueError(
                f"degree='average' needs n_neighbors >= 15 for its degree-2 fits; got "
                f"{self.n_neighbors}."
            )
        subs = [clone(self).set_params(degree=d).fit(X) for d in (1, 2)]
        n_passes = max(s.n_passes_ for s in subs)
        # each smoother's score of the smoothing it uses after pass p
        in_use = [np.resize(s.pass_scores_, n_passes) for s in subs]
        for s, scores in zip(subs, in_use, strict=True):
            scores[s.n_passes_ :] = s.pass_scores_[-1]
        normals = subs[0].normals_ + subs[1].normals_
        frame_normals = subs[0].frame_normals_ + subs[1].frame_normals_
        score = 0.5 * (subs[0].outlier_score_ + subs[1].outlier_score_)
        curves = [s.curves_ for s in subs]

        self.smoothed_points_ = 0.5 * (subs[0].smoothed_points_ + subs[1].smoothed_points_)
        self.normals_ = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        self.frame_normals_ = frame_normals / np.linalg.norm(frame_normals, axis=1, keepdims=True)
        self.outlier_score_ = score
        self.outlier_mask_ = score > self.outlier_threshold
        self.rho_ = np.column_stack([s.rho_ for s in subs])
        self.degree_ = np.column_stack([s.degree_ for s in subs])
        self.rhos_ = subs[0].rhos_
        self.selection_curves_ = {s.degree: s.selection_curves_[s.degree] for s in subs}
        self.training_curves_ = {s.degree: s.training_curves_[s.degree] for s in subs}
        self.curves_ = None if curves[0] is None else np.concatenate(curves, axis=1)
        self.pass_scores_ = 0.5 * (in_use[0] + in_use[1])
        self.n_passes_ = n_passes
        self.noise_estimate_ = 0.5 * (subs[0].noise_estimate_ + subs[1].noise_estimate_)
        self.blend_power_ = tuple(s.blend_power_ for s in subs)
        self.refine_ = tuple(s.refine_ for s in subs)
        self.blend_ = bool(self.blend)
        self.n_neighbors_ = self.n_neighbors
        self.gate_noise_estimate_ = None
        self.estimators_ = subs
        self.n_features_in_ = 3
        return self

    def fit_transform(self, points, y=None):
        """Smooth the cloud and return the smoothed points.

        Parameters
        ----------
        points : array-like of shape (n_points, 3)
            The point cloud.
        y : None
            Ignored.

        Returns
        -------
        ndarray of shape (n_points, 3)
            ``smoothed_points_`` (a copy in the container of :meth:`set_output`,
            e.g. a DataFrame with the input's columns and index for
            ``set_output(transform="pandas")``).
        """
        return self.fit(points).smoothed_points_

    # ------------------------------------------------------------ evaluate
    def _fits(self, rows):
        """``(local, coef, poly)`` of the kept pass's fits of neighborhoods ``rows``.

        Each neighborhood is fitted (:func:`_refit`) when first asked for and
        its ``(coef, poly)`` kept in the fit's :class:`_FitMemo` for later
        calls, as long as the pass holds its neighbor indices
        (:class:`~._frames.Neighborhoods`: the fits take about as much
        memory); the same values as fitting it again (each problem is
        solved on its own). ``local`` is gathered anew.
        """
        kept = self._pass
        rows = np.asarray(rows)
        memo = self.__dict__.get("_fit_memo")
        if memo is None or kept.frames.neighborhoods.held is None:
            return _refit(kept.frames, kept.selection, self._data_scaled, rows)
        if memo.done is None:
            n, k = kept.frames.neighborhoods.held.shape
            memo.done, memo.coef, memo.poly = (
                np.zeros(n, dtype=bool),
                np.empty((n, k)),
                np.empty((n, 6)),
            )
        todo = np.unique(rows[~memo.done[rows]])
        if todo.size:
            local, memo.coef[todo], memo.poly[todo] = _refit(
                kept.frames, kept.selection, self._data_scaled, todo
            )
            memo.done[todo] = True
            if todo.size == rows.size and np.array_equal(todo, rows):
                return local, memo.coef[rows], memo.poly[rows]
        _, local = local_rows(kept.frames, self._data_scaled, rows)
        return local, memo.coef[rows], memo.poly[rows]

    def _height(self, i, uv):
        """Height fields of the kept pass's neighborhoods ``i`` (q,) at ``uv`` (q, g, 2)."""
        rows, at = np.unique(i, return_inverse=True)  # each neighborhood fitted once
        local, coef, poly = self._fits(rows)
        degree = self._pass.selection.degree[rows]
        return _heights_at(local[at], coef[at], poly[at], degree[at], uv)

    def transform(self, points):
        """Project points onto the fitted local surfaces.

        Each point is expressed in the frame of its nearest point of the
        fitted cloud and moved along that frame's normal onto its height
        field, so ``transform`` of the fitted points gives
        ``smoothed_points_`` where the kept smoothing does not blend
        (``blend_`` false).

        Parameters
        ----------
        points : array-like of shape (n_queries, 3)
            Points near the surface.

        Returns
        -------
        ndarray of shape (n_queries, 3)
            The projected points (in the container of :meth:`set_output`).
        """
        check_is_fitted(self, "smoothed_points_")
        # scikit-learn's check: other column names (or order) raise, an array
        # after a DataFrame fit warns
        _check_feature_names(self, points, reset=False)
        return self._transform(points)

    def _transform(self, points):
        """:meth:`transform` as an ndarray (the two smoothers' of ``"average"`` too)."""
        if self.estimators_:  # degree="average"
            return 0.5 * sum(s._transform(points) for s in self.estimators_)
        X = self._check_points(points, fitting=False)
        frames, unit = self._pass.frames, self._unit
        _, nearest = cKDTree(self._data_points / unit).query(X / unit)
        origin, basis, radius = (a[nearest] for a in (frames.origin, frames.basis, frames.radius))
        out = np.empty_like(X)
        for start in range(0, X.shape[0], self.chunk_size):
            sl = slice(start, start + self.chunk_size)
            q = X[sl] / unit
            loc = to_local(q, np.arange(q.shape[0])[:, None], origin[sl], basis[sl], radius[sl])
            loc = loc[:, 0, :]
            loc[:, 2] = self._height(nearest[sl], loc[:, None, :2])[:, 0]
            out[sl] = to_world(loc[:, None, :], origin[sl], basis[sl], radius[sl])[:, 0] * unit
        return out

    def local_surface(self, index, grid_size=25):
        """The fitted height field of one neighborhood on a grid, for plots.

        Parameters
        ----------
        index : int
            The point (a row of the fitted points, ``0 <= index < n_points``)
            whose neighborhood to evaluate.
        grid_size : int, default=25
            Grid points per side (at least 2), over the neighborhood's
            extent in its tangent plane.

        Returns
        -------
        dict
            ``"grid"``: world coordinates of shape ``(grid_size, grid_size,
            3)``; ``"local_grid"``: the same in the frame's ``(u, v, w)``
            (radius-scaled); ``"points"``: the neighborhood's points
            ``(k, 3)`` (world) and ``"local_points"`` (frame).

        Raises
        ------
        TypeError
            If ``index`` or ``grid_size`` is not an integer.
        ValueError
            If ``index`` is out of range or ``grid_size < 2``.
        """
        check_is_fitted(self, "smoothed_points_")
        if self.estimators_:  # degree="average"
            parts = [s.local_surface(index, grid_size) for s in self.estimators_]
            out = dict(parts[0])
            out["grid"] = 0.5 * (parts[0]["grid"] + parts[1]["grid"])
            out["local_grid"] = 0.5 * (parts[0]["local_grid"] + parts[1]["local_grid"])
            return out
        n = self._row_of.size
        if isinstance(index, (bool, np.bool_)) or not isinstance(index, Integral):
            raise TypeError(f"index must be an integer point index; got {index!r}.")
        if not 0 <= index < n:
            raise ValueError(f"index must be in [0, {n}) (a row of the fitted points): {index}.")
        if isinstance(grid_size, (bool, np.bool_)) or not isinstance(grid_size, Integral):
            raise TypeError(f"grid_size must be an integer >= 2; got {grid_size!r}.")
        if grid_size < 2:
            raise ValueError(f"grid_size must be an integer >= 2; got {grid_size}.")
        i = int(self._row_of[index])
        frames = self._pass.frames
        L = self._fits(np.array([i]))[0][0]
        u = np.linspace(L[:, 0].min(), L[:, 0].max(), grid_size)
        v = np.linspace(L[:, 1].min(), L[:, 1].max(), grid_size)
        U, V = np.meshgrid(u, v)
        uv = np.column_stack([U.ravel(), V.ravel()])
        W = self._height(np.array([i]), uv[None])[0].reshape(U.shape)
        local_grid = np.stack([U, V, W], axis=-1)
        origin, basis, radius = (a[i : i + 1] for a in (frames.origin, frames.basis, frames.radius))
        world = to_world(local_grid.reshape(1, -1, 3), origin, basis, radius)
        return {
            "grid": world.reshape(grid_size, grid_size, 3) * self._unit,
            "local_grid": local_grid,
            "points": self._data_points[frames.neighborhoods.rows(np.array([i]))[0]],
            "local_points": L,
        }

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = False
        return tags
