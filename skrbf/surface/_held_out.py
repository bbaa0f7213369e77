"""Held-out points: an honest comparison of neighborhood sizes.

The exact leave-one-out criteria of :class:`~._local.LocalTPSSmoother`
leave a point out of the local fits but not out of the neighborhoods and
frames, which are built from the noisy points themselves: the
neighborhoods that hold a point are those centred near it in 3-D, so at
noise comparable to the point spacing they lie on its side of the surface
and predict it too well, the more so the smaller they are (measured on a
noisy plane in :ref:`surface_benchmark`). Here a random part of the points
is held out of *everything* (neighborhoods, frames, passes, the choice of
rho and degree): the smoother is fitted to the other points, and each
held-out point is compared with the blended surface of those fits at it.

The blended surface at a point ``x``: every fit ``j`` whose tangent-plane
patch covers ``x`` (its partition-of-unity weight ``w_j`` at ``x``
positive, as in blending) gives the move ``m_j`` of ``x`` along its frame
normal ``n_j`` onto its height field. The moves are combined along one
common direction ``n``, the leading eigenvector of ``M = sum_j w_j n_j
n_j^T``: the length ``t = n . (sum_j w_j m_j n_j) / (n^T M n)`` is the
weighted least-squares length of ``t n`` whose projections onto the
normals best match the moves. (A vector mean of moves along different
normals keeps part of the point's own offset, which would reward
neighborhoods with scattered normals.) The held-out error is the mean of
``|t|`` over the held-out points, in world units.
"""

from numbers import Real

import numpy as np
from scipy.spatial import cKDTree
from sklearn.base import clone
from sklearn.utils import check_random_state

from .._core._blend import patch_weight
from .._core._fit import normalize
from ._blend_power import blend_power_weights
from ._frames import local_frames, to_local

__all__ = [
    "HELD_OUT_FRACTION",
    "blended_moves_at",
    "fit_neighbor_sizes_held_out",
    "held_out_error",
    "held_out_lengths",
    "held_out_scores",
    "held_out_split",
    "reference_directions",
]

#: Candidate fits per query point of :func:`blended_moves_at`: its this many
#: times ``k`` nearest fitted points (a fit's patch covers a point only
#: when the point is about as near as the fit's farthest member).
CANDIDATE_FACTOR = 2

#: Share of the distinct points held out by ``neighbor_selection="held_out"``.
HELD_OUT_FRACTION = 0.1

#: Query points per chunk of :func:`blended_moves_at`.
QUERY_CHUNK = 1000


def _common_direction(b, M):
    """``(t, n)``: the length along ``n`` (leading eigenvector of ``M``) of moves ``b``.

    ``b`` ``(m, 3)``: the weighted sums of moves along the normals;
    ``M`` ``(m, 3, 3)``: the weighted sums of ``n_j n_j^T``.
    """
    _, vec = np.linalg.eigh(M)
    n = vec[..., -1]
    den = np.einsum("mi,mij,mj->m", n, M, n)
    t = np.einsum("mi,mi->m", n, b) / den
    return t, n


def blended_moves_at(
    frames, selection, data_points, query, fits, heights_at, direction=None, blend_power=2.0
):
    """Moves of ``query`` points onto the blended surface of the fits, along one direction.

    Parameters
    ----------
    frames : Frames
        The fitted pass's frames (of ``data_points``' ``n`` rows).
    selection : _Selection
        Its ``(degree, rho)`` choice (``degree`` is read).
    data_points : ndarray of shape (n, 3)
        The fitted data, in the frames' scaling.
    query : ndarray of shape (m, 3)
        Points in the same scaling, not among the fitted ones.
    fits : callable
        ``rows -> (local, coef, poly)``: the fits of neighborhoods ``rows``.
    heights_at : callable
        ``(local, coef, poly, degree, uv) -> heights`` of those fits at
        ``uv`` ``(q, 1, 2)``.
    direction : ndarray of shape (m, 3) or None
        Unit directions, one per query point, along which to measure
        (:func:`_crossings`): each fit's crossing of the line ``x + t r``,
        blended with the weights. ``None``: the common direction of the
        fits' normals.
    blend_power : float, default=2.0
        The weights are ``(1 - q**2)**blend_power``
        (:func:`~._blend_power.blend_power_weights`), as the smoother's.

    Returns
    -------
    moves : ndarray of shape (m, 3)
        ``t n`` of each query point (zero where no patch covers it).
    covered : ndarray of bool, of shape (m,)
        Whether some fit's patch covers the point.
    """
    n = data_points.shape[0]
    k = frames.neighborhoods.k
    g = min(CANDIDATE_FACTOR * k, n)
    tree = cKDTree(data_points)
    moves = np.zeros_like(query)
    covered = np.zeros(query.shape[0], dtype=bool)
    for start in range(0, query.shape[0], QUERY_CHUNK):
        q = query[start : start + QUERY_CHUNK]
        m = q.shape[0]
        _, cand = tree.query(q, k=g)
        cand = cand.reshape(m, g)
        rows, inv = np.unique(cand, return_inverse=True)
        local, coef, poly = fits(rows)
        center = local[:, 0, :2]
        reach2 = ((local[:, :, :2] - center[:, None, :]) ** 2).sum(axis=-1).max(axis=1)
        pi = np.repeat(np.arange(m), g)
        r = inv.reshape(-1)
        j = rows[r]
        loc = to_local(q, pi[:, None], frames.origin[j], frames.basis[j], frames.radius[j])[:, 0]
        q2 = ((loc[:, :2] - center[r]) ** 2).sum(axis=-1) / np.maximum(reach2[r], 1e-300)
        w = blend_power_weights(patch_weight(q2), blend_power)
        keep = w > 0
        pi, r, j, loc, w = pi[keep], r[keep], j[keep], loc[keep], w[keep]
        s = heights_at(local[r], coef[r], poly[r], selection.degree[j], loc[:, None, :2])[:, 0]
        block = moves[start : start + m]  # a view: the uncovered rows stay 0
        if direction is not None:
            dirs = direction[start : start + m]
            d = np.einsum("pc,pac->pa", dirs[pi], frames.basis[j])
            ok = np.abs(d[:, 2]) > 0.1  # the line is not near-parallel to the fit's plane
            pi, r, j, loc, w, s, d = (a[ok] for a in (pi, r, j, loc, w, s, d))
            deg = selection.degree[j]
            t = _crossings(local[r], coef[r], poly[r], deg, loc, s, d, heights_at)
            t = t * frames.radius[j]
            tot = np.bincount(pi, weights=w, minlength=m)
            cov = tot > 0
            tt = np.bincount(pi, weights=w * t, minlength=m)
            block[cov] = (tt[cov] / tot[cov])[:, None] * dirs[cov]
            covered[start : start + m] = cov
            continue
        normal = frames.basis[j, 2]
        move = (s - loc[:, 2]) * frames.radius[j]
        b = np.stack(
            [np.bincount(pi, weights=w * move * normal[:, c], minlength=m) for c in range(3)], 1
        )
        M = np.stack(
            [
                np.bincount(pi, weights=w * normal[:, a] * normal[:, c], minlength=m)
                for a in range(3)
                for c in range(3)
            ],
            1,
        ).reshape(m, 3, 3)
        cov = np.bincount(pi, minlength=m) > 0
        t, common = _common_direction(b[cov], M[cov])
        block[cov] = t[:, None] * common
        covered[start : start + m] = cov
    return moves, covered


def _crossings(local, coef, poly, degree, loc, s0, d, heights_at):
    """Where the lines ``loc + tau d`` cross the height fields (frame units): ``tau``.

    One secant step from ``tau0 = (s0 - w) / d_w`` (``s0`` the height at
    ``loc``'s ``(u, v)``): the height field is taken as linear along the
    line between ``loc`` and the first guess.
    """
    w = loc[:, 2]
    tau0 = (s0 - w) / d[:, 2]
    s1 = heights_at(local, coef, poly, degree, (loc[:, :2] + tau0[:, None] * d[:, :2])[:, None])
    s1 = s1[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(tau0 != 0, (s1 - s0) / tau0, 0.0)
        tau = np.where(tau0 != 0, (s0 - w) / (d[:, 2] - g), 0.0)
    bad = ~np.isfinite(tau) | (np.abs(d[:, 2] - g) < 0.1)
    tau[bad] = tau0[bad]
    return tau


def reference_directions(kept_points, query, k):
    """PCA normals ``(m, 3)`` of the ``k`` nearest ``kept_points`` of each query point.

    One direction per held-out point, the same for every neighborhood size
    compared: measured along it, an estimate tilted against the true
    surface does not look closer to the point (the perpendicular distance
    to a tilted plane is shorter than the offset along the true normal).
    """

    _, idx = cKDTree(kept_points).query(query, k=min(k, kept_points.shape[0]))
    return local_frames(kept_points, idx.reshape(query.shape[0], -1))[1][:, 2]


def held_out_split(n_points, fraction, random_state):
    """Boolean mask ``(n_points,)`` of ``round(fraction * n_points)`` held-out points.

    At least one point is held out and one kept (drawn from ``random_state``).
    """
    if not isinstance(fraction, Real) or not 0.0 < fraction < 1.0:
        raise ValueError(f"the held-out fraction must be in (0, 1); got {fraction!r}.")
    rng = check_random_state(random_state)
    size = int(np.clip(round(fraction * n_points), 1, n_points - 1))
    mask = np.zeros(n_points, dtype=bool)
    mask[rng.choice(n_points, size=size, replace=False)] = True
    return mask


def held_out_lengths(fitted, points, direction=None):
    """``(lengths, covered)``: each point's distance ``|t|`` to the blended surface of ``fitted``.

    ``fitted``: a fitted :class:`~._local.LocalTPSSmoother` (one smoother,
    not ``degree="average"``) that did not see ``points``; the rest as
    :func:`blended_moves_at` (blended with ``fitted.blend_power_``).
    ``lengths`` ``(m,)`` in world units (0 where no patch covers the point;
    computed in the smoother's scaling, then multiplied back, so they stay
    finite for extreme extents); ``covered`` ``(m,)`` bool.
    """
    from ._local import _heights_at

    unit = fitted._unit
    kept = fitted._pass
    moves, covered = blended_moves_at(
        kept.frames,
        kept.selection,
        fitted._data_scaled,
        np.asarray(points, dtype=float) / unit,
        fitted._fits,
        _heights_at,
        direction,
        fitted.blend_power_,
    )
    return np.linalg.norm(moves, axis=1) * unit, covered


def held_out_error(fitted, points, direction=None):
    """Mean ``|t|`` (world units) of ``points`` over the blended surface of ``fitted``.

    ``fitted``: a fitted :class:`~._local.LocalTPSSmoother` (one smoother,
    not ``degree="average"``) that did not see ``points``. Raises
    ``ValueError`` if no point is covered by a patch.
    """
    lengths, covered = held_out_lengths(fitted, points, direction)
    if not covered.any():
        raise ValueError("no held-out point lies within a fitted patch.")
    return float(lengths[covered].mean())


def held_out_scores(smoother, X, sizes, fraction=0.1):
    """The held-out error ``(len(sizes),)`` of each neighborhood size, in world units.

    ``round(fraction * n)`` distinct points, drawn from the smoother's
    ``random_state``, are held out; for each size ``k`` a clone with
    ``round(k * (1 - fraction))`` neighbors (the same neighborhood extent
    at the kept points' density) is fitted to the others and scored by
    :func:`held_out_error` along :func:`reference_directions` (the same
    held-out points and directions for every size).
    """
    from ._local import MIN_NEIGHBORS, _distinct_points

    Xd = _distinct_points(X)[0]
    held = held_out_split(Xd.shape[0], fraction, smoother.random_state)
    # PCA normals do not change under a shift and an isotropic scale; in
    # normalized coordinates the k-d tree's distances cannot overflow
    Xn = normalize(Xd).apply(Xd)
    direction = reference_directions(Xn[~held], Xn[held], max(sizes))
    scores = []
    for k in sizes:
        kk = max(MIN_NEIGHBORS, round(k * (1.0 - fraction)))
        sub = clone(smoother).set_params(n_neighbors=kk, neighbor_sizes=None)
        score = held_out_error(sub.fit(Xd[~held]), Xd[held], direction)
        scores.append(score)
        smoother._log(f"n_neighbors={k} ({kk} of the kept points): held-out error {score:.6g}")
    return np.asarray(scores)


def fit_neighbor_sizes_held_out(smoother, X, sizes, fraction=0.1):
    """The neighborhood size with the smallest held-out error; the smoother fitted with it.

    The sizes are scored by :func:`held_out_scores`; the one with the
    smallest score (ties: the smaller) is fitted to all points. Returns
    ``(fitted, scores)``, the scores in the order of ``sizes``.
    """
    scores = held_out_scores(smoother, X, sizes, fraction)
    best = sizes[int(np.argmin(scores))]
    fitted = clone(smoother).set_params(n_neighbors=best, neighbor_sizes=None).fit(X)
    return fitted, scores
