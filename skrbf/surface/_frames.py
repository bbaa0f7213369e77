"""Neighborhoods, local PCA frames and consistent normal orientation."""

from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

from .._core._kernel import default_n_threads, ordered_map, single_blas_thread

__all__ = [
    "Frames",
    "Neighborhoods",
    "build_frames",
    "frame_blend_totals",
    "local_frames",
    "local_rows",
    "neighborhoods",
    "orient_normals",
    "self_first",
    "to_local",
    "to_world",
]


#: Rows per chunk of :func:`build_frames` (bounded temporaries: a few
#: ``(chunk, k, 3)`` arrays).
FRAME_CHUNK = 8192
#: Rows per thread task of :func:`build_frames` (a divisor of
#: :data:`FRAME_CHUNK`): smaller tasks keep the cores busy to the end.
FRAME_TASK = 2048

#: Nearest neighbors per point in the graph that orients the normals: a
#: sparse graph follows the surface, where the full ``n_neighbors`` graph
#: also links points across thin parts (the bunny's ears) and the base's
#: holes, whose normals then get opposite orientations. On the noisy bunny
#: (0.25-2 h) the 10-neighbor graph turned 0-1.2% of the PCA normals against
#: the mesh's, the 49-neighbor one 2.6-3.4%, in a fifth of the time.
ORIENT_NEIGHBORS = 10

#: The highest points of a connected component that vote on its outward side
#: (:func:`orient_normals`): 1% of it, at least one and at most this many.
ORIENT_VOTERS = 50
ORIENT_VOTE_FRACTION = 0.01


def neighborhoods(points, k, *, workers=-1):
    """Indices of the ``k`` nearest neighbors of every point (itself first).

    Returns ``(idx, dist)``, both of shape ``(n, k)``.
    """
    dist, idx = cKDTree(points).query(points, k=k, workers=workers)
    return idx, dist


def local_frames(points, idx):
    """PCA frame of every neighborhood.

    Returns
    -------
    origin : ndarray of shape (n, 3)
        Centroid of the neighborhood.
    basis : ndarray of shape (n, 3, 3)
        Rows ``e1, e2, normal``: the principal directions by decreasing
        variance, so the normal is the least-variance direction.
    radius : ndarray of shape (n,)
        Distance from the origin to the farthest neighbor: local
        coordinates are divided by it, so that a rho means the same
        smoothing in every neighborhood whatever the sampling density.
    """
    points = np.asarray(points, dtype=float)
    return _pca_frames(np.ascontiguousarray(points.T), np.asarray(idx))[:3]


def _pca_frames(points_t, idx):
    """:func:`local_frames` from the transposed points ``(d, n)``, and the centred data.

    The neighborhoods' coordinates are gathered one coordinate at a time
    (``(d, p, k)``, each contiguous): the centroids, covariances and radii
    are sums over contiguous rows, which numpy does faster than reductions
    over the middle axis of ``(p, k, d)``. Returns ``(origin, basis, radius, centered)``, the last
    ``(d, p, k)``.
    """
    d = points_t.shape[0]
    p, k = idx.shape
    nb = points_t[:, idx]  # (d, p, k)
    origin = np.einsum("dpk->dp", nb) / k
    centered = nb - origin[..., None]
    cov = np.empty((p, d, d))
    for i in range(d):
        for j in range(i, d):
            cov[:, i, j] = cov[:, j, i] = np.einsum("pk,pk->p", centered[i], centered[j])
    _, vecs = np.linalg.eigh(cov)  # ascending eigenvalues
    basis = np.swapaxes(vecs[:, :, ::-1], 1, 2)  # rows: e1, e2, normal
    # right-handed frames: normal = e1 x e2
    flip = np.einsum("ni,ni->n", np.cross(basis[:, 0], basis[:, 1]), basis[:, 2]) < 0
    basis[flip, 1] *= -1
    sq = centered[0] * centered[0]
    for i in range(1, d):
        sq += centered[i] * centered[i]
    radius = np.sqrt(sq.max(axis=1))
    radius[radius == 0] = 1.0
    return origin.T.copy(), basis, radius, centered


def _frame_coordinate(centered, basis, radius, a):
    """Coordinate ``a`` ``(p, k)`` of the centred data ``(d, p, k)`` in the frames."""
    out = basis[:, a, 0, None] * centered[0]
    for i in range(1, centered.shape[0]):
        out += basis[:, a, i, None] * centered[i]
    out /= radius[:, None]
    return out


def orient_normals(points, normals, idx):
    """Flip normals for a consistent orientation (Hoppe et al. 1992).

    Propagates along a minimum spanning tree of the neighborhood graph
    weighted by ``1 - |n_i . n_j|``, from the highest point (largest last
    coordinate) of each connected component; the component's normals are
    then turned so that those of its highest points (1%, at least one and
    at most ``ORIENT_VOTERS``) point upwards on the whole (the sum of their
    vertical parts), i.e. out of the surface, which one stray point above
    the surface cannot overturn. Returns a boolean array: which normals to
    flip.
    """
    n, k = idx.shape
    # row i of the graph: the edges to its neighbors (Kruskal's algorithm
    # takes every stored entry as an undirected edge, so the graph need not
    # be symmetrized: an edge stored in both directions has one weight)
    cols = idx[:, 1:].reshape(-1)
    weights = np.empty(cols.size)
    for start in range(0, n, FRAME_CHUNK):  # bounded (chunk, k, 3) temporaries
        rows = slice(start, start + FRAME_CHUNK)
        dots = np.abs(np.einsum("ij,ikj->ik", normals[rows], normals[idx[rows, 1:]]))
        weights[start * (k - 1) : (start + dots.shape[0]) * (k - 1)] = (1.0 - dots + 1e-9).ravel()
    indptr = np.arange(0, cols.size + 1, k - 1, dtype=cols.dtype)
    graph = csr_matrix((weights, cols, indptr), shape=(n, n))
    tree = minimum_spanning_tree(graph, overwrite=True)
    tree = tree + tree.T
    _, labels = connected_components(tree, directed=False)
    # each component's seed: its highest point (the last of its group when
    # sorted by component, then height); one breadth-first search from a
    # virtual root joined to every seed gives every node its tree parent
    by_height = np.lexsort((-np.arange(n), points[:, -1], labels))  # ties: first index
    seeds = by_height[np.flatnonzero(np.diff(labels[by_height], append=-1))]
    tree = tree.tocoo()
    links = np.full(seeds.size, n)
    joined = coo_matrix(
        (
            np.concatenate([tree.data, np.ones(2 * seeds.size)]),
            (
                np.concatenate([tree.row, links, seeds]),
                np.concatenate([tree.col, seeds, links]),
            ),
        ),
        shape=(n + 1, n + 1),
    ).tocsr()
    _, preds = breadth_first_order(joined, n, directed=False, return_predecessors=True)
    parent = preds[:n].copy()
    parent[seeds] = seeds
    # each node's sign relative to its parent, then the products along the
    # tree paths to the roots by pointer jumping (exact: factors are +-1)
    agree = np.einsum("ij,ij->i", normals, normals[parent]) >= 0
    sign = np.where(agree, 1.0, -1.0)
    up = parent
    while not np.all(up[up] == up):
        sign = sign * sign[up]
        up = up[up]
    # Which way is out: the highest points of each component vote with their
    # normals' vertical parts (relative to the seed's), not the highest one
    # alone. A stray point above the surface is the highest, and its PCA
    # normal (from surface points below it) is about horizontal: alone it
    # flipped whole clouds.
    comp = labels[by_height]
    size = np.bincount(labels)
    end = np.cumsum(size) - 1  # position of each component's highest point
    below_top = end[comp] - np.arange(n)  # 0 for the highest of its component
    voters = by_height[below_top < _orient_voters(size)[comp]]
    votes = np.bincount(
        labels[voters], weights=sign[voters] * normals[voters, -1], minlength=size.size
    )
    sign *= np.where(votes >= 0, 1.0, -1.0)[labels]
    return sign < 0


def _orient_voters(size):
    """How many of a component's highest points vote on its orientation (``ORIENT_VOTERS``)."""
    return np.clip(np.round(ORIENT_VOTE_FRACTION * size), 1, ORIENT_VOTERS).astype(int)


def to_local(points, idx, origin, basis, radius):
    """Neighborhood points in local frame coordinates ``(u, v, w) / radius``."""
    nb = points[idx] - origin[:, None, :]
    out = nb @ np.swapaxes(basis, 1, 2)  # batched matmul: 5x einsum's speed
    out /= radius[:, None, None]
    return out


def to_world(local, origin, basis, radius):
    """Inverse of :func:`to_local` for points of shape ``(n, ..., 3)``."""
    shape = local.shape
    flat = local.reshape(shape[0], -1, 3) * radius[:, None, None]
    world = flat @ basis
    world += origin[:, None, :]
    return world.reshape(shape)


def self_first(idx, rows=None):
    """Make every point the first member of its own neighborhood (in place).

    ``idx[r]`` is the neighborhood of point ``rows[r]`` (``rows=None``: of
    point ``r``). With duplicate points the tree may list a twin first; swap
    it so that column 0 is the point itself.
    """
    rows = np.arange(idx.shape[0]) if rows is None else np.asarray(rows)
    for r in np.flatnonzero(idx[:, 0] != rows):
        i = rows[r]
        pos = np.flatnonzero(idx[r] == i)
        j = pos[0] if pos.size else idx.shape[1] - 1
        idx[r, j] = idx[r, 0]
        idx[r, 0] = i
    return idx


#: The neighbor indices of all points are held in memory while they take at
#: most this many bytes (``n * k * 8``: 670,000 points at ``k = 50``); beyond,
#: :class:`Neighborhoods` queries the k-d tree again for every chunk of rows,
#: so that nothing of size ``n * k`` is held. Both give the same indices.
HOLD_NEIGHBORS_BYTES = 2**28


class Neighborhoods:
    """The ``k`` nearest neighbors of every point (itself first), by rows.

    Held in memory for clouds whose index array is at most
    :data:`HOLD_NEIGHBORS_BYTES`, queried from the k-d tree chunk by chunk
    otherwise (``hold`` forces either); :meth:`rows` gives the same indices
    either way (a k-d tree query of a point does not depend on the other
    query points).
    """

    def __init__(self, points, k, *, hold=None):
        self.points = points
        self.k = int(k)
        self.tree = cKDTree(points)
        n = points.shape[0]
        if hold is None:
            hold = n * self.k * np.dtype(np.intp).itemsize <= HOLD_NEIGHBORS_BYTES
        self.held = self._query(np.arange(n)) if hold else None

    def __len__(self):
        return self.points.shape[0]

    def _query(self, rows):
        _, idx = self.tree.query(self.points[rows], k=self.k, workers=-1)
        return self_first(idx.astype(np.intp, copy=False), rows)

    def rows(self, rows):
        """Neighborhoods ``(len(rows), k)`` of the points ``rows`` (a copy)."""
        rows = np.asarray(rows)
        return self.held[rows] if self.held is not None else self._query(rows)


def flat_neighborhoods(local):
    """Which neighborhoods ``(P, k, 3)`` (local coordinates) span no surface: ``(P,)``.

    Their tangent-plane coordinates are collinear (singular values 1e-10
    apart).
    """
    return _flat_uv(local[:, :, 0], local[:, :, 1])


def _flat_uv(u, v):
    """:func:`flat_neighborhoods` of the tangent-plane coordinates ``u``, ``v`` ``(P, k)``.

    The eigenvalues of the 2 x 2 covariance in closed form, the smaller one
    as LAPACK's ``dlaev2`` computes it (``(a_max / rt1) a_min - (b / rt1) b``,
    accurate when it is tiny against the larger ``rt1``).
    """
    u = u - u.mean(axis=1, keepdims=True)
    v = v - v.mean(axis=1, keepdims=True)
    a = np.einsum("pk,pk->p", u, u)
    c = np.einsum("pk,pk->p", v, v)
    b = np.einsum("pk,pk->p", u, v)
    big = np.where(np.abs(a) > np.abs(c), a, c)
    small = np.where(np.abs(a) > np.abs(c), c, a)
    rt1 = 0.5 * (a + c + np.hypot(a - c, 2.0 * b))
    safe = np.where(rt1 > 0, rt1, 1.0)
    rt2 = np.where(rt1 > 0, (big / safe) * small - (b / safe) * b, 0.0)
    return rt2 <= 1e-20 * rt1


def check_surface(local, idx):
    """Raise ``ValueError`` if some neighborhood spans no surface (collinear)."""
    flat = np.zeros(local.shape[0], dtype=bool)
    for start in range(0, local.shape[0], FRAME_CHUNK):
        flat[start : start + FRAME_CHUNK] = flat_neighborhoods(local[start : start + FRAME_CHUNK])
    _raise_if_flat(flat, idx[:, 0])


def _raise_if_flat(flat, center):
    if np.any(flat):
        i = int(np.flatnonzero(flat)[0])
        raise ValueError(
            f"{int(flat.sum())} of {flat.size} neighborhoods (the first around distinct "
            f"point {int(center[i])}) are collinear: their points lie on a line, so no "
            "surface passes through them; use a larger n_neighbors or a cloud that "
            "samples a surface."
        )


class Frames(NamedTuple):
    """The neighborhoods and oriented local frames of one pass.

    ``neighborhoods``: :class:`Neighborhoods` of the frame points;
    ``origin`` ``(n, 3)``, ``basis`` ``(n, 3, 3)`` (rows ``e1, e2, normal``,
    right-handed, normals consistently oriented) and ``radius`` ``(n,)``:
    the frames; ``nearest`` ``(n,)``: each point's nearest other point (its
    neighborhood's second member); ``blend_total`` ``(n,)``: the sum of the
    partition-of-unity weights of each point over the neighborhoods it
    belongs to (``None`` unless asked for). Nothing of size ``n * k`` is kept
    unless :class:`Neighborhoods` holds its indices: the data in a frame come
    from :func:`local_rows`, chunk by chunk.
    """

    neighborhoods: Neighborhoods
    origin: np.ndarray
    basis: np.ndarray
    radius: np.ndarray
    nearest: np.ndarray
    blend_total: np.ndarray | None


def local_rows(frames, data_points, rows):
    """Neighborhoods ``(p, k)`` of the points ``rows``, their data in the frames ``(p, k, 3)``."""
    rows = np.asarray(rows)
    idx = frames.neighborhoods.rows(rows)
    local = to_local(data_points, idx, frames.origin[rows], frames.basis[rows], frames.radius[rows])
    return idx, local


def frame_blend_totals(frames, points, member_weights):
    """The ``blend_total`` of ``build_frames(points, points, k, member_weights=...)``.

    For ``frames`` built from ``points`` themselves (a first pass), the
    weights of every chunk of :data:`FRAME_CHUNK` neighborhoods from the
    PCA-centred coordinates, as :func:`build_frames` makes them (their
    tangent-plane distances do not depend on the normals' orientation), and
    summed in the same order: the same bits.
    """
    n = frames.radius.size
    points_t = np.ascontiguousarray(points.T)
    total = np.zeros(n)
    for start in range(0, n, FRAME_CHUNK):
        rows = np.arange(start, min(start + FRAME_CHUNK, n))
        idx = frames.neighborhoods.rows(rows)
        centered = points_t[:, idx] - frames.origin[rows].T[..., None]
        b, r = frames.basis[rows], frames.radius[rows]
        local = np.stack([_frame_coordinate(centered, b, r, a) for a in range(3)], axis=-1)
        weights = member_weights(local)
        total += np.bincount(idx.reshape(-1), weights=weights.reshape(-1), minlength=n)
    return total


def build_frames(frame_points, data_points, k, *, member_weights=None, hold=None, n_threads=None):
    """Neighborhoods and frames from ``frame_points``; ``data_points`` in them.

    The frames are computed in tasks of :data:`FRAME_TASK` neighborhoods
    (row by row the same values; the sums of ``member_weights(local)``
    ``(p, k)``, the raw blend weights of each neighborhood's members, into
    ``blend_total`` when given, go by chunks of :data:`FRAME_CHUNK`), on
    ``n_threads`` threads (``None``:
    :func:`~skrbf._core._kernel.default_n_threads`; the results do not
    depend on them). Raises ``ValueError`` if a neighborhood is
    collinear (no surface).
    """
    nb = Neighborhoods(frame_points, k, hold=hold)
    n = len(nb)
    origin = np.empty((n, frame_points.shape[1]))
    basis = np.empty((n, 3, 3))
    radius = np.empty(n)
    nearest = np.empty(n, dtype=np.intp)
    index = np.int32 if n < 2**31 else np.intp
    graph = np.empty((n, min(ORIENT_NEIGHBORS + 1, k)), dtype=index)
    flat = np.zeros(n, dtype=bool)
    total = None if member_weights is None else np.zeros(n)
    starts = list(range(0, n, FRAME_TASK))

    points_t = np.ascontiguousarray(frame_points.T)

    def work(start):
        rows = np.arange(start, min(start + FRAME_TASK, n))
        idx = nb.rows(rows)
        o, b, r, centered = _pca_frames(points_t, idx)
        origin[rows], basis[rows], radius[rows] = o, b, r
        graph[rows] = idx[:, : graph.shape[1]]
        nearest[rows] = idx[:, 1]
        # the data in the (not yet oriented) frames: the checks and weights
        # below do not depend on the normal's sign
        if data_points is frame_points:  # the coordinates of what PCA centred
            u, v = (_frame_coordinate(centered, b, r, a) for a in (0, 1))
            local = None
        else:
            local = to_local(data_points, idx, o, b, r)
            u, v = local[:, :, 0], local[:, :, 1]
        flat[rows] = _flat_uv(u, v)
        if total is not None:
            if local is None:
                local = np.stack([u, v, _frame_coordinate(centered, b, r, 2)], axis=-1)
            return start // FRAME_CHUNK, (idx, member_weights(local))
        return None

    # chunks on threads (numpy releases the GIL); the weight sums are added
    # in chunk order, so the result does not depend on the threads. The
    # thread count is taken before the single-thread BLAS limit, which it
    # follows (inside it, it would always be one)
    n_threads = default_n_threads() if n_threads is None else n_threads
    parts = []  # the (idx, weights) of the tasks of the current chunk

    def add_chunk():
        # a chunk of FRAME_CHUNK rows' weights summed at once, in chunk
        # order: the bits do not depend on the tasks (FRAME_TASK dividing
        # FRAME_CHUNK) or threads
        idx = np.concatenate([i for i, _ in parts])
        weights = np.concatenate([w for _, w in parts])
        total[:] += np.bincount(idx.reshape(-1), weights=weights.reshape(-1), minlength=n)
        parts.clear()

    current = None
    with single_blas_thread():
        for result in ordered_map(work, starts, n_threads):
            if result is None:
                continue
            chunk, part = result
            if parts and chunk != current:
                add_chunk()
            current = chunk
            parts.append(part)
    if parts:
        add_chunk()
    _raise_if_flat(flat, np.arange(n))
    flip = orient_normals(frame_points, basis[:, 2], graph)
    graph = None  # free it
    basis[flip, 1:] *= -1  # flip normal and e2: the frame stays right-handed
    return Frames(nb, origin, basis, radius, nearest, total)
