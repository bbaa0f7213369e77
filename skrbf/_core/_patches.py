"""Patches of a partition-of-unity thin plate spline: cover, fits, queries.

Plain numpy in, numpy out (the estimators are in :mod:`skrbf._pou`).

Cover
    The distinct locations (already normalised once, globally) are split by
    a k-d tree (median splits along the widest axis) into cells of at most
    ``ceil(patch_size / overlap)`` points, so cells adapt to the data
    density. Each cell gives one patch: its ``patch_size`` nearest locations
    around the cell's centroid, with the weight support a ball of radius the
    farthest member's distance (which gets weight 0). So every location
    inside a patch's ball is one of its members, each location belongs to
    about ``overlap`` patches, and all patches have the same size (they are
    decomposed in stacks). A location counts as *covered* when some patch
    has it at ``q**2 <= COVER_Q2``; one that is not gets a patch centred on
    it (a deterministic repair, usually at a few boundary points).
Fits
    Each patch is an exact thin plate spline of its members (weights:
    summed sample weights), in its own shifted and scaled coordinates.
Queries
    A query ``x`` gets the weights ``phi(q_p(x)**2 / s(x)**2)`` with the
    dilation ``s(x)**2 = max(1, g(x) / COVER_Q2)``, ``g(x) = min_p q_p(x)**2``:
    the plain partition-of-unity weights wherever ``g <= COVER_Q2`` (every
    training location), dilated just enough elsewhere that the weights never
    all vanish. ``g`` is continuous, so the blended surface is continuous
    on all of space, and smooth wherever the weights are not dilated.
"""

from math import ceil
from typing import NamedTuple

import numpy as np
from scipy.linalg import blas, lapack
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist, squareform

try:  # the C loops behind pdist and squareform, without their per-call overhead
    from scipy.spatial._distance_pybind import pdist_sqeuclidean as _pdist_sq
    from scipy.spatial._distance_wrap import to_squareform_from_vector_wrap as _to_square
except ImportError:  # pragma: no cover - other scipy layouts: the public functions
    _pdist_sq = _to_square = None

from ._blend import member_weights, patch_weight
from ._kernel import (
    default_n_threads,
    polynomial_matrix,
    polynomial_powers,
    run_chunks,
    single_blas_thread,
    tps_from_sqdist,
    tps_kernel,
)
from ._linalg import (
    lift,
    linalg_solve_triangular,
    nullspace,
    project_blocks,
    project_vector,
)
from ._path import decompose, path_fit_criteria, path_polynomial, rho_fraction
from ._tolerances import UNISOLVENT_RTOL, singular_tolerance

__all__ = [
    "COVER_Q2",
    "Cover",
    "LocalFrames",
    "PatchFits",
    "PatchPath",
    "Subset",
    "build_cover",
    "check_patches_unisolvent",
    "covering_patches",
    "evaluate_patches",
    "evaluation_subset",
    "kd_cells",
    "local_frames",
    "patch_block_bytes",
    "patch_decompose",
    "patch_fits",
    "patch_kernels",
    "patch_path",
    "patch_solve",
    "patch_spectra",
    "query_weights",
    "stacked_kernel",
]

#: A location is covered when some patch holds it at ``q**2`` at most this
#: (weight ``(1 - 0.81)**2 ~ 0.036`` for the quartic): no location is left
#: to the rims of the patches alone.
COVER_Q2 = 0.81


class Cover(NamedTuple):
    """Patches over ``G`` locations: ``P`` patches of ``n`` members each.

    ``centers (P, d)`` and ``radii (P,)`` (``inf``: a single patch holding
    every location, weight 1 everywhere) in the coordinates of the
    locations; ``members (P, n)`` indices of the locations (the nearest
    ``n`` to the centre, nearest first); ``weights (P, n)`` raw weights at
    the members; ``n_repair`` how many patches the coverage repair added;
    ``cells`` the k-d tree's leaves (index arrays of locations, in tree
    order; patch ``j < len(cells)`` belongs to cell ``j``).
    """

    centers: np.ndarray
    radii: np.ndarray
    members: np.ndarray
    weights: np.ndarray
    n_repair: int
    cells: list


def kd_cells(X, cap):
    """Leaves of a k-d tree of ``X``: ``ceil(N / cap)`` cells of nearly equal size.

    A cell of ``s`` points that is to become ``L > 1`` leaves is split along
    its axis of largest extent (ties: the lowest axis) into ``L // 2``
    leaves' worth of points, ``round(s * (L // 2) / L)``, on its lower side
    and the rest on its upper side (points of equal coordinate in the order
    of the data), so every leaf holds ``N / L`` points to within one and at
    most ``cap``. All cells of one level are split at once: the points are
    sorted along each axis once, and each level orders every cell along its
    own axis by one stable sort of the cell labels of those presorted lists
    (a radix sort while there are at most 65,536 cells): ``O(N log(N /
    cap))`` in a few numpy calls. The leaves come out in depth-first order,
    lower side first (a fixed, spatially coherent order), as index arrays.
    """
    X = np.asarray(X, dtype=float)
    N, dim = X.shape
    presorted = [np.argsort(X[:, a], kind="stable") for a in range(dim)]
    order = np.arange(N)
    starts = np.array([0], dtype=np.intp)
    sizes = np.array([N], dtype=np.intp)
    leaves = np.array([max(1, ceil(N / cap))], dtype=np.intp)
    while np.any(leaves > 1):
        split = leaves > 1
        Xo = np.take(X, order, axis=0)
        width = np.maximum.reduceat(Xo, starts, axis=0) - np.minimum.reduceat(Xo, starts, axis=0)
        axis = np.argmax(width, axis=1)
        label = np.empty(N, dtype=np.uint16 if starts.size <= 2**16 else np.intp)
        label[order] = np.repeat(np.arange(starts.size), sizes)
        # each cell's points in the order of its axis, cells in order
        parts = [L[axis[label[L]] == a] for a, L in enumerate(presorted)]
        cat = np.concatenate(parts) if dim > 1 else parts[0]
        order = cat[np.argsort(label[cat], kind="stable")]
        low_leaves = leaves // 2
        low = np.where(split, np.rint(sizes * low_leaves / leaves).astype(np.intp), sizes)
        starts = np.stack([starts, starts + low], axis=1).reshape(-1)
        sizes = np.stack([low, sizes - low], axis=1).reshape(-1)
        leaves = np.stack(
            [np.where(split, low_leaves, leaves), np.where(split, leaves - low_leaves, 0)], axis=1
        ).reshape(-1)
        keep = leaves > 0
        starts, sizes, leaves = starts[keep], sizes[keep], leaves[keep]
    return np.split(order, starts[1:])


def _tree(X):
    """A k-d tree of ``X`` for exact neighbour queries (sliding-midpoint splits:
    half the build time of the balanced tree, the same answers)."""
    return cKDTree(X, balanced_tree=False, compact_nodes=False)


def _knn(tree, centers, n):
    # scipy's query threads (``workers``): as many as skrbf's own threads.
    dist, members = tree.query(centers, k=n, workers=default_n_threads())
    dist = np.asarray(dist).reshape(centers.shape[0], n)
    members = np.asarray(members).reshape(centers.shape[0], n)
    return dist[:, -1], members


def build_cover(X, patch_size, overlap, kind="quartic"):
    """The patches over the distinct locations ``X`` (see the module docs).

    Parameters
    ----------
    X : ndarray of shape (G, d)
        Distinct locations (well scaled: normalised once).
    patch_size : int
        Members per patch (``>= G``: one patch of every location, weight 1).
    overlap : float
        ``>= 1``: cells hold at most ``ceil(patch_size / overlap)`` points.
    kind : str
        The weight function (:data:`~._blend.WEIGHT_FUNCTIONS`).

    Returns
    -------
    Cover
    """
    X = np.asarray(X, dtype=float)
    G = X.shape[0]
    if patch_size >= G:
        return Cover(
            X.mean(axis=0)[None],
            np.array([np.inf]),
            np.arange(G)[None],
            np.ones((1, G)),
            0,
            [np.arange(G)],
        )
    cap = max(1, ceil(patch_size / overlap))
    cells = kd_cells(X, cap)
    sizes = np.array([c.size for c in cells])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    centers = np.add.reduceat(np.take(X, np.concatenate(cells), axis=0), starts, axis=0)
    centers /= sizes[:, None]
    tree = _tree(X)
    radii, members = _knn(tree, centers, patch_size)
    Xm = np.take(X, members, axis=0)
    weights = member_weights(Xm, centers, radii, kind)
    q2 = _q2(Xm, centers, radii)
    best = np.full(G, np.inf)
    np.minimum.at(best, members.reshape(-1), q2.reshape(-1))
    extra_c, extra_r, extra_m = [], [], []
    uncovered = np.flatnonzero(best > COVER_Q2)
    if uncovered.size:
        # Every candidate's patch at once; then the same greedy pass in order
        # (a repair patch covers later candidates it holds well inside).
        cand_r, cand_m = _knn(tree, X[uncovered], patch_size)
        cand_q2 = _q2(np.take(X, cand_m, axis=0), X[uncovered], cand_r)
        for k, i in enumerate(uncovered.tolist()):
            if best[i] <= COVER_Q2:  # covered by a repair patch added meanwhile
                continue
            extra_c.append(X[i])
            extra_r.append(cand_r[k])
            extra_m.append(cand_m[k])
            np.minimum.at(best, cand_m[k], cand_q2[k])
    if extra_c:
        c = np.stack(extra_c)
        r = np.array(extra_r)
        m = np.stack(extra_m)
        centers = np.vstack([centers, c])
        radii = np.concatenate([radii, r])
        members = np.vstack([members, m])
        weights = np.vstack([weights, member_weights(X[m], c, r, kind)])
    return Cover(centers, radii, members, weights, len(extra_c), cells)


def _q2(points, centers, radii):
    diff = points - centers[..., None, :]
    d2 = np.einsum("...k,...k->...", diff, diff)
    r2 = np.maximum(np.square(radii), np.finfo(float).tiny)
    return d2 / r2[..., None]


class LocalFrames(NamedTuple):
    """Per-patch coordinates ``(x - shift) / scale``: ``shift (P, d)``, ``scale (P,)``."""

    shift: np.ndarray
    scale: np.ndarray


def local_frames(Xm):
    """The centroid and the largest distance from it, of each patch's members ``(P, n, d)``."""
    shift = Xm.mean(axis=1)
    D = Xm - shift[:, None, :]
    scale = np.sqrt(np.einsum("pnk,pnk->pn", D, D).max(axis=1))
    return LocalFrames(shift, np.where(scale > 0, scale, 1.0))


def _local(Xm, frames):
    return (Xm - frames.shift[:, None, :]) / frames.scale[:, None, None]


def check_patches_unisolvent(Xl, degree):
    """Index of the first patch whose members do not determine the polynomial, or -1.

    ``Xl`` ``(P, n, d)`` in the patches' own coordinates; the test of
    :func:`~._fit.check_unisolvent` (relative smallest singular value).
    """
    powers = polynomial_powers(Xl.shape[-1], degree)
    s = np.linalg.svd(polynomial_matrix(Xl, powers), compute_uv=False)
    bad = s[:, -1] <= UNISOLVENT_RTOL * s[:, 0]
    return int(np.flatnonzero(bad)[0]) if bad.any() else -1


def stacked_kernel(A, B):
    """Kernel matrices ``(P, a, b)`` of stacked point sets ``(P, a, d)``, ``(P, b, d)``.

    Exact coordinate differences, accumulated one coordinate at a time
    (faster than a broadcast ``einsum`` over a short last axis).
    """
    d2 = np.zeros(A.shape[:-1] + (B.shape[-2],))
    for k in range(A.shape[-1]):
        diff = A[..., :, None, k] - B[..., None, :, k]
        diff *= diff
        d2 += diff
    return tps_from_sqdist(d2, out=d2)


def patch_kernels(Xl):
    """Kernel matrices ``(P, n, n)`` of each patch's members ``(P, n, d)``.

    Per patch, the squared distances of the pairs ``i < j`` from exact
    coordinate differences (scipy's ``pdist``), the kernel of each pair
    computed once (:func:`~._kernel.tps_from_sqdist`: half the logarithms of
    :func:`stacked_kernel`) and written to both triangles, 0 on the diagonal
    (``phi(0)``). The same values as :func:`stacked_kernel` to rounding, in
    a fraction of its time and without its ``(P, n, n)`` temporaries.
    """
    P, n = Xl.shape[:2]
    K = np.empty((P, n, n))
    if _pdist_sq is None or n < 2:
        for p in range(P):
            d2 = pdist(Xl[p], "sqeuclidean")
            K[p] = squareform(tps_from_sqdist(d2, out=d2), checks=False)
        return K
    Xl = np.ascontiguousarray(Xl, dtype=float)
    for p in range(P):
        d2 = _pdist_sq(Xl[p])
        _to_square(K[p], tps_from_sqdist(d2, out=d2))  # both triangles, in place
    K.reshape(P, n * n)[:, :: n + 1] = 0.0
    return K


def _decompose(Xl, y, d, degree, with_U=True):
    powers = polynomial_powers(Xl.shape[-1], degree)
    K = patch_kernels(Xl)
    Pm = polynomial_matrix(Xl, powers)
    return decompose(K, Pm, y, d, with_U=with_U)


def patch_spectra(Xl, degree):
    """Eigenvalues ``(P, n - m)`` of the patches' projected kernel matrices (unit weights).

    Eigenvalues only (LAPACK's ``syevd`` without vectors: a fraction of the
    full decomposition's time).
    """
    powers = polynomial_powers(Xl.shape[-1], degree)
    # One BLAS thread: a stack of patch-sized problems gains nothing from
    # threads inside each (measured: 60 times slower on a loaded machine).
    with single_blas_thread():
        ns = nullspace(polynomial_matrix(Xl, powers))
        G22 = project_blocks(ns, patch_kernels(Xl))[0]
        return np.linalg.eigvalsh(G22)


class PatchPath(NamedTuple):
    """Stacked patches along a rho path (shapes ``P`` patches, ``n`` members,
    ``R`` rhos, ``t`` targets, ``m`` polynomial terms).

    ``fitted``, ``loo`` ``(P, n, R, t)``: the fit and the exact leave-one-out
    prediction at each member; ``hat`` ``(P, n, R)``: the diagonal of each
    patch's hat matrix ``H_p`` (1 at ``rho = 0``); ``coef`` ``(P, n, R, t)``
    and ``poly_coef`` ``(P, m, R, t)``: the splines (``None`` unless asked
    for); ``rcond`` ``(P, R)``: reciprocal condition numbers.
    """

    fitted: np.ndarray
    loo: np.ndarray
    hat: np.ndarray
    coef: object
    poly_coef: object
    rcond: np.ndarray


def _rcond(ev, rhos_n):
    """``(ev_min + rho) / (ev_max + rho)`` per patch and rho (0: numerically singular)."""
    if ev.shape[1] == 0:  # as many points as polynomial terms: the polynomial interpolates
        return np.ones(np.shape(rhos_n))
    top = np.abs(ev).max(axis=1)[:, None] + rhos_n
    low = ev.min(axis=1)[:, None] + rhos_n
    with np.errstate(divide="ignore", invalid="ignore"):
        rc = np.where(top > 0, np.maximum(low, 0.0) / top, 0.0)
    return np.where(rc <= singular_tolerance(ev.shape[1]), 0.0, rc)


def patch_block_bytes(n_patches, n, n_terms, n_targets=1, n_rhos=1, *, weighted=False, solve=False):
    """Peak memory (bytes) of one stacked block of ``n_patches`` patches of ``n`` points.

    The decomposition (:func:`patch_decompose`, :func:`patch_path`,
    :func:`patch_fits`) holds 5 ``n x n`` matrices per patch at its peak
    (the kernel, its projection, the eigenvectors and their lift; 6 with
    weights: the weighted copy of the kernel), :func:`patch_solve`
    (``solve=True``) 2; plus the path's fitted values, leave-one-out
    predictions and splines, ``(n + n_terms) * n_rhos * n_targets`` each.
    These are the peaks ``tracemalloc`` measures (4.99-5.04, 5.99-6.00 and
    2.02-2.06 ``n**2`` doubles per patch at ``n`` = 300-1000, 1-4 patches).
    The memory budget of a fit (:func:`~._memory.check_memory`) is this
    times the blocks computed at once.

    Examples
    --------
    >>> from skrbf._core._patches import patch_block_bytes
    >>> round(patch_block_bytes(1, 3000, 3) / 2**20, 1)  # one patch of 3000 points (MiB)
    343.4
    >>> round(patch_block_bytes(1, 3000, 3, solve=True) / 2**20, 1)
    137.4
    """
    matrices = 2 if solve else 6 if weighted else 5
    return 8 * n_patches * (matrices * n * n + 3 * (n + n_terms) * n_rhos * n_targets)


def patch_decompose(Xl, y, d, degree):
    """The spectral decompositions (:class:`~._path.Spectral`) of stacked patches.

    What :func:`patch_path` computes first (for every rho); with unit
    weights (``d`` ``None``) its eigenvalues are :func:`patch_spectra`'s (to
    rounding), so a rho grid can be taken from them and the decompositions
    reused (``spectral=`` of :func:`patch_path`). The eigenvectors ``V``
    (only for predictions elsewhere) are dropped.
    """
    return _decompose(Xl, y, d, degree)._replace(V=None)


def patch_path(Xl, y, d, rhos_n, degree, *, with_coef=False, spectral=None):
    """:class:`PatchPath` of stacked patches.

    Parameters
    ----------
    Xl : ndarray of shape (P, n, d)
        Members in each patch's own coordinates.
    y : ndarray of shape (P, n, t)
        The members' (weight-averaged) targets.
    d : ndarray of shape (P, n) or None
        Square roots of the members' weights (``None``: unit weights).
    rhos_n : ndarray of shape (P, R)
        Each patch's rhos in its own units.
    degree : int
    with_coef : bool, default=False
        Also return the splines at every rho.
    spectral : Spectral, optional
        The patches' :func:`patch_decompose` (then ``Xl`` is not used).

    Returns
    -------
    PatchPath
    """
    sp = _decompose(Xl, y, d, degree) if spectral is None else spectral
    pf = path_fit_criteria(sp, y, rhos_n)
    hat = 1.0 - (sp.U * sp.U) @ rho_fraction(sp.ev, rhos_n)
    coef = poly = None
    if with_coef:
        coef = pf.mu * sp.d[:, :, None, None]
        poly = path_polynomial(sp, pf.coef)
    return PatchPath(pf.fitted, pf.loo, hat, coef, poly, _rcond(sp.ev, rhos_n))


class PatchFits(NamedTuple):
    """Stacked patch splines at one rho each, in the patches' coordinates.

    ``coef (P, n, t)`` kernel weights on the members, ``poly_coef (P, m, t)``,
    ``fitted (P, n, t)`` the fit at the members, ``rcond (P,)`` reciprocal
    condition number of each system (0: numerically singular); the last two
    are ``None`` for fits by :func:`patch_solve`.
    """

    coef: np.ndarray
    poly_coef: np.ndarray
    fitted: np.ndarray
    rcond: np.ndarray


def patch_fits(Xl, y, d, rho_n, degree):
    """:class:`PatchFits` of stacked patches at ``rho_n`` ``(P,)`` (own units)."""
    r = np.asarray(rho_n, dtype=float)[:, None]
    path = patch_path(Xl, y, d, r, degree, with_coef=True)
    return PatchFits(
        path.coef[:, :, 0, :], path.poly_coef[:, :, 0, :], path.fitted[:, :, 0, :], path.rcond[:, 0]
    )


#: Patches per block of :func:`patch_solve`: the block's kernel matrices stay
#: in cache (1.3 MB for 100 points). Each patch is solved on its own, so the
#: results do not depend on the block size.
SOLVE_BLOCK = 16


def patch_solve(Xl, y, d, rho_n, degree):
    """Patch splines ``(coef (P, n, t), poly_coef (P, m, t))`` at ``rho_n`` ``(P,)`` > 0.

    The projected system ``(Q2^T K~ Q2 + rho I) c = Q2^T y~`` of each patch
    (:mod:`._linalg`) by LAPACK Cholesky, in cache-sized blocks; only the
    coefficients are formed (no fitted values, no condition estimate). The
    block's Householder factors, the rank-``2m`` update's factor ``Z`` and
    the coupling ``Q1^T K~ Q2`` are batched; per patch, one copy of the
    kernel's trailing block (symmetric: its C-ordered copy is the
    Fortran-ordered matrix BLAS updates in place), ``syr2k``, ``potrf`` and
    ``potrs``. The polynomial part is ``R^-1 (Q1^T y~ - Q1^T K~ Q2 c)``. A
    patch whose system is not numerically positive definite falls back to
    the eigendecomposition (:func:`patch_fits`, minimum-norm solution).
    """
    P, n, dim = Xl.shape
    t = y.shape[-1]
    powers = polynomial_powers(dim, degree)
    m = powers.shape[0]
    rho_n = np.asarray(rho_n, dtype=float)
    coef = np.empty((P, n, t))
    poly = np.empty((P, m, t))
    failed = []
    for start in range(0, P, SOLVE_BLOCK):
        sl = slice(start, min(start + SOLVE_BLOCK, P))
        X = Xl[sl]
        K = patch_kernels(X)
        Pm = polynomial_matrix(X, powers)
        yt = y[sl]
        if d is not None:
            dd = d[sl]
            K *= dd[:, :, None] * dd[:, None, :]
            Pm *= dd[:, :, None]
            yt = yt * dd[:, :, None]
        ns = nullspace(Pm)
        h1, b = project_vector(ns, yt)
        Y, T = ns.Y, ns.T
        Yt = np.swapaxes(Y, -1, -2)
        W = (K @ Y) @ T
        Z = W - 0.5 * (Y @ (np.swapaxes(T, -1, -2) @ (Yt @ W)))
        # Q1^T K Q2 (the m rows coupling the polynomial to the null space)
        C1 = K[:, :m, m:] - Z[:, :m] @ Yt[:, :, m:] - Y[:, :m] @ np.swapaxes(Z[:, m:], -1, -2)
        Zm, Ym = Z[:, m:], Y[:, m:]
        r = rho_n[sl]
        # K + rho I from here on (Q2 has orthonormal columns: Q2^T (K + rho I) Q2 = G + rho I)
        K.reshape(K.shape[0], n * n)[:, :: n + 1] += r[:, None]
        c = np.empty_like(b)
        for j in range(K.shape[0]):
            # Only the upper triangle of Q2^T K Q2 + rho I (BLAS syr2k on the
            # copy of the trailing block, in place).
            G = np.ascontiguousarray(K[j, m:, m:]).T
            G = blas.dsyr2k(-1.0, Zm[j], Ym[j], beta=1.0, c=G, trans=0, lower=0, overwrite_c=1)
            factor, info = lapack.dpotrf(G, lower=0, clean=0, overwrite_a=1)
            if info != 0:
                failed.append(start + j)
                c[j] = 0.0
                continue
            c[j], _ = lapack.dpotrs(factor, b[j], lower=0)
        mu = lift(ns, c)
        poly[sl] = linalg_solve_triangular(ns.R, h1 - C1 @ c)
        coef[sl] = mu if d is None else mu * dd[:, :, None]
    if failed:
        f = np.asarray(failed)
        res = patch_fits(Xl[f], y[f], None if d is None else d[f], rho_n[f], degree)
        coef[f], poly[f] = res.coef, res.poly_coef
    return coef, poly


def query_weights(centers, radii, Xq, kind="quartic", *, chunk=4096):
    """Patch-query pairs with positive (dilated) weight, for predictions.

    Parameters
    ----------
    centers, radii : ndarray of shape (P, d), (P,)
    Xq : ndarray of shape (Q, d)
        Queries, in the coordinates of ``centers``.
    kind : str
    chunk : int
        Queries per brute-force block (the dilated ones only).

    Returns
    -------
    patch, query : ndarray of int, shape (E,)
    weight : ndarray of shape (E,)
        Raw weights ``phi(q**2 / s**2)`` (module docs); every query has at
        least one pair, and the pairs are sorted by ``(query, patch)``.
    """
    Q = Xq.shape[0]
    P = centers.shape[0]
    if Q == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty, np.zeros(0)
    if np.isinf(radii).any():  # one patch of everything: weight 1 everywhere
        return np.zeros(Q, dtype=np.intp), np.arange(Q), np.ones(Q)
    tree = _tree(Xq)
    hits = tree.query_ball_point(centers, radii, workers=default_n_threads())
    counts = np.fromiter((len(h) for h in hits), dtype=np.intp, count=P)
    patch = np.repeat(np.arange(P), counts)
    query = (
        np.concatenate([np.asarray(h, dtype=np.intp) for h in hits])
        if counts.sum()
        else np.zeros(0, dtype=np.intp)
    )
    q2 = _pair_q2(centers, radii, Xq, patch, query)
    inside = q2 < 1.0
    patch, query, q2 = patch[inside], query[inside], q2[inside]
    g = np.full(Q, np.inf)
    np.minimum.at(g, query, q2)
    dilate = np.flatnonzero(g > COVER_Q2)
    if dilate.size:
        keep = g[query] <= COVER_Q2
        patch, query, q2 = patch[keep], query[keep], q2[keep]
        ep, eq, e2 = [patch], [query], [q2]
        for start in range(0, dilate.size, chunk):
            qs = dilate[start : start + chunk]
            diff = Xq[qs][:, None, :] - centers[None, :, :]
            Q2 = np.einsum("qpk,qpk->qp", diff, diff) / np.square(radii)[None, :]
            s2 = np.maximum(1.0, Q2.min(axis=1) / COVER_Q2)
            Q2 /= s2[:, None]
            iq, ip = np.nonzero(Q2 < 1.0)
            ep.append(ip)
            eq.append(qs[iq])
            e2.append(Q2[iq, ip])
        patch, query, q2 = np.concatenate(ep), np.concatenate(eq), np.concatenate(e2)
    order = np.lexsort((patch, query))
    return patch[order], query[order], patch_weight(q2[order], kind)


def _pair_q2(centers, radii, Xq, patch, query):
    diff = np.take(Xq, query, axis=0) - np.take(centers, patch, axis=0)
    return np.einsum("ek,ek->e", diff, diff) / np.square(radii[patch])


#: :func:`evaluate_patches` groups the pairs by patch when there are at least
#: this many per patch on average.
BY_PATCH_PAIRS = 32
#: Patches per block of :func:`evaluate_patches` when grouped by patch.
BY_PATCH_GROUP = 64


def evaluate_patches(Xm_local, coef, poly_coef, degree, frames, patch, Xq, *, chunk=2**16):
    """Values of patch splines at queries, one per pair: ``(E, t)``.

    ``Xm_local (P, n, d)`` the members in each patch's coordinates,
    ``coef (P, n, t)``, ``poly_coef (P, m, t)``, ``frames`` the patches'
    :class:`LocalFrames`, ``patch (E,)`` and ``Xq (E, d)`` the pairs'
    patches and query points (global coordinates). ``chunk`` bounds the
    scratch entries (pairs times members) per block. With at least
    :data:`BY_PATCH_PAIRS` pairs per patch the pairs are grouped by patch
    (one kernel block per patch), else the members are gathered per pair.
    The blocks (fixed by ``chunk``, and of :data:`BY_PATCH_GROUP` patches)
    run on skrbf's own threads (:func:`~._kernel.run_chunks`); each pair's
    value does not depend on them.
    """
    E = patch.size
    P, n = Xm_local.shape[:2]
    t = coef.shape[-1]
    out = np.empty((E, t))
    powers = polynomial_powers(Xq.shape[1], degree)
    rows = max(1, chunk // max(n, 1))
    if E >= BY_PATCH_PAIRS * P:
        # Many queries per patch (maps): one kernel block per patch against its
        # members, instead of gathering the members of every pair.
        order = np.argsort(patch, kind="stable")
        bounds = np.searchsorted(patch[order], np.arange(P + 1))
        used = np.flatnonzero(np.diff(bounds))

        def by_patch(g):
            for p in used[g : g + BY_PATCH_GROUP].tolist():
                sel = order[bounds[p] : bounds[p + 1]]
                for start in range(0, sel.size, rows):
                    e = sel[start : start + rows]
                    xl = (np.take(Xq, e, axis=0) - frames.shift[p]) / frames.scale[p]
                    phi = tps_kernel(xl, Xm_local[p], n_threads=1)  # (e, n)
                    out[e] = phi @ coef[p] + polynomial_matrix(xl, powers) @ poly_coef[p]

        run_chunks(by_patch, list(range(0, used.size, BY_PATCH_GROUP)))
        return out

    def by_pair(start):
        sl = slice(start, min(start + rows, E))
        p = patch[sl]
        xl = (Xq[sl] - np.take(frames.shift, p, axis=0)) / frames.scale[p, None]
        phi = stacked_kernel(xl[:, None, :], np.take(Xm_local, p, axis=0))[:, 0, :]  # (e, n)
        val = np.einsum("en,ent->et", phi, np.take(coef, p, axis=0))
        val += np.einsum("em,emt->et", polynomial_matrix(xl, powers), np.take(poly_coef, p, axis=0))
        out[sl] = val

    run_chunks(by_pair, list(range(0, E, rows)))
    return out


class Subset(NamedTuple):
    """Evaluation locations ``(S,)`` (sorted) and the patches ``(Pn,)`` that cover them."""

    locations: np.ndarray
    patches: np.ndarray


#: Cells per run of :func:`evaluation_subset`: runs of 16 cells at offsets
#: varying along the tree order, so that a subset of a given size samples
#: many places of the data (runs of 32 at the segments' middles chose a rho
#: one grid step off, and up to 24% higher error, on surfaces whose detail
#: varies over the domain; ``benchmarks/bench_pou_select.py``).
EVAL_RUN_CELLS = 16
_GOLDEN = (5**0.5 - 1) / 2


def evaluation_subset(cover, W, n_select, group=EVAL_RUN_CELLS, spread="golden"):
    """About ``n_select`` locations, in compact groups spread over the data.

    The k-d tree's cells, in tree order, are taken in runs of ``group``
    consecutive cells (spatially compact sub-boxes; a shorter last run is
    never chosen, so each run holds about ``group`` cells); one run in each
    of ``k`` equal segments of the tree order is chosen, ``k`` the fewest
    that hold at least ``n_select`` locations, at the fraction
    ``(0.5 + i * 0.618...) mod 1`` of segment ``i`` (``spread="golden"``;
    ``"middle"``: at every segment's middle). Returns
    ``None`` when that would be every location. ``W`` ``(P, n)`` are the
    normalised blend weights at the members: the patches returned are those
    with a positive weight at some chosen location, so the blend there is
    complete. Deterministic.
    """
    cells = cover.cells
    G = int(sum(c.size for c in cells))
    if n_select is None or n_select >= G or len(cells) <= group:
        return None
    n_groups = len(cells) // group  # full runs
    per_group = G * group / len(cells)
    k = max(1, ceil(n_select / per_group))
    if k >= n_groups:
        return None
    # One run in each of k equal segments of the tree order, at an offset
    # that varies from segment to segment (the fractional parts of i times
    # the golden ratio) so the runs do not all sit at the same place of
    # their sub-trees ("middle": the segments' middles, as before).
    offset = 0.5 if spread == "middle" else (np.arange(k) * _GOLDEN + 0.5) % 1.0
    take = np.unique(((np.arange(k) + offset) * (n_groups / k)).astype(int))
    locs = np.sort(np.concatenate([c for g in take for c in cells[g * group : (g + 1) * group]]))
    return Subset(locs, covering_patches(cover, W, locs))


def covering_patches(cover, W, locations):
    """Indices of the patches with a positive weight ``W`` at some of ``locations``."""
    G = int(max(cover.members.max() + 1, np.max(locations, initial=-1) + 1))
    mask = np.zeros(G, dtype=bool)
    mask[locations] = True
    return np.flatnonzero((mask[cover.members] & (W > 0)).any(axis=1))
