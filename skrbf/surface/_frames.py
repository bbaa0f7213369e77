"""Neighborhoods, local PCA frames and consistent normal orientation."""

from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

__all__ = [
    "Frames",
    "build_frames",
    "local_frames",
    "neighborhoods",
    "orient_normals",
    "self_first",
    "to_local",
    "to_world",
]


#: Rows per chunk of :func:`build_frames` (bounded temporaries: a few
#: ``(chunk, k, 3)`` arrays).
FRAME_CHUNK = 8192

#: Nearest neighbors per point in the graph that orients the normals: a
#: sparse graph follows the surface, where the full ``n_neighbors`` graph
#: also links points across thin parts (the bunny's ears) and the base's
#: holes, whose normals then get opposite orientations. On the noisy bunny
#: (0.25-2 h) the 10-neighbor graph turned 0-1.2% of the PCA normals against
#: the mesh's, the 49-neighbor one 2.6-3.4%, in a fifth of the time.
ORIENT_NEIGHBORS = 10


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
    nb = points[idx]  # (n, k, 3)
    origin = nb.mean(axis=1)
    centered = nb - origin[:, None, :]
    cov = np.einsum("nki,nkj->nij", centered, centered)
    _, vecs = np.linalg.eigh(cov)  # ascending eigenvalues
    basis = np.swapaxes(vecs[:, :, ::-1], 1, 2)  # rows: e1, e2, normal
    # right-handed frames: normal = e1 x e2
    flip = np.einsum("ni,ni->n", np.cross(basis[:, 0], basis[:, 1]), basis[:, 2]) < 0
    basis[flip, 1] *= -1
    radius = np.sqrt((centered**2).sum(axis=2).max(axis=1))
    radius[radius == 0] = 1.0
    return origin, basis, radius


def orient_normals(points, normals, idx):
    """Flip normals for a consistent orientation (Hoppe et al. 1992).

    Propagates along a minimum spanning tree of the neighborhood graph
    weighted by ``1 - |n_i . n_j|``, from the highest point (largest last
    coordinate) of each connected component, whose normal is oriented
    upwards, i.e. out of the surface. Returns a boolean array: which normals
    to flip.
    """
    n, k = idx.shape
    rows = np.repeat(np.arange(n), k - 1)
    cols = idx[:, 1:].reshape(-1)
    dots = np.abs(np.einsum("ij,ij->i", normals[rows], normals[cols]))
    weights = 1.0 - dots + 1e-9
    graph = coo_matrix((weights, (rows, cols)), shape=(n, n)).tocsr()
    graph = graph.maximum(graph.T)
    tree = minimum_spanning_tree(graph)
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
    root_sign = np.where(normals[seeds, -1] >= 0, 1.0, -1.0)[labels]  # seeds[c]: of component c
    # each node's sign relative to its parent, then the products along the
    # tree paths to the roots by pointer jumping (exact: factors are +-1)
    agree = np.einsum("ij,ij->i", normals, normals[parent]) >= 0
    sign = np.where(agree, 1.0, -1.0)
    up = parent
    while not np.all(up[up] == up):
        sign = sign * sign[up]
        up = up[up]
    sign *= root_sign
    return sign < 0


def to_local(points, idx, origin, basis, radius):
    """Neighborhood points in local frame coordinates ``(u, v, w) / radius``."""
    nb = points[idx] - origin[:, None, :]
    return np.einsum("nkj,nij->nki", nb, basis) / radius[:, None, None]


def to_world(local, origin, basis, radius):
    """Inverse of :func:`to_local` for points of shape ``(n, ..., 3)``."""
    shape = local.shape
    flat = local.reshape(shape[0], -1, 3) * radius[:, None, None]
    world = np.einsum("nki,nij->nkj", flat, basis) + origin[:, None, :]
    return world.reshape(shape)


def self_first(idx):
    """Make every point the first member of its own neighborhood (in place).

    With duplicate points the tree may list a twin first; swap it so that
    column 0 is the point itself.
    """
    n = idx.shape[0]
    rows = np.flatnonzero(idx[:, 0] != np.arange(n))
    for i in rows:
        pos = np.flatnonzero(idx[i] == i)
        j = pos[0] if pos.size else idx.shape[1] - 1
        idx[i, j] = idx[i, 0]
        idx[i, 0] = i
    return idx


def check_surface(local, idx):
    """Raise ``ValueError`` if some neighborhood spans no surface (collinear)."""
    flat = np.zeros(local.shape[0], dtype=bool)
    for start in range(0, local.shape[0], FRAME_CHUNK):
        uv = local[start : start + FRAME_CHUNK, :, :2]
        uv = uv - uv.mean(axis=1, keepdims=True)
        ev = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", uv, uv))  # ascending
        flat[start : start + FRAME_CHUNK] = ev[:, 0] <= 1e-20 * ev[:, 1]  # sv 1e-10 apart
    if np.any(flat):
        i = int(np.flatnonzero(flat)[0])
        raise ValueError(
            f"{int(flat.sum())} of {flat.size} neighborhoods (the first around distinct "
            f"point {int(idx[i, 0])}) are collinear: their points lie on a line, so no "
            "surface passes through them; use a larger n_neighbors or a cloud that "
            "samples a surface."
        )


class Frames(NamedTuple):
    """The neighborhoods and oriented local frames of one pass.

    ``idx`` ``(n, k)``: neighborhoods (each point first); ``origin`` ``(n,
    3)``, ``basis`` ``(n, 3, 3)`` (rows ``e1, e2, normal``, right-handed,
    normals consistently oriented) and ``radius`` ``(n,)``: the frames;
    ``local`` ``(n, k, 3)``: the data points of each neighborhood in its
    frame, radius-scaled (:func:`to_local`).
    """

    idx: np.ndarray
    origin: np.ndarray
    basis: np.ndarray
    radius: np.ndarray
    local: np.ndarray


def build_frames(frame_points, data_points, k):
    """Neighborhoods and frames from ``frame_points``; ``data_points`` in them.

    The frames are computed in chunks of :data:`FRAME_CHUNK` neighborhoods
    (row by row the same values). Raises ``ValueError`` if a neighborhood
    is collinear (no surface).
    """
    idx = self_first(neighborhoods(frame_points, k)[0])
    n = idx.shape[0]
    origin = np.empty((n, frame_points.shape[1]))
    basis = np.empty((n, 3, 3))
    radius = np.empty(n)
    for start in range(0, n, FRAME_CHUNK):
        sl = slice(start, start + FRAME_CHUNK)
        origin[sl], basis[sl], radius[sl] = local_frames(frame_points, idx[sl])
    flip = orient_normals(frame_points, basis[:, 2], idx[:, : ORIENT_NEIGHBORS + 1])
    basis[flip, 1:] *= -1  # flip normal and e2: the frame stays right-handed
    local = np.empty((n, k, 3))
    for start in range(0, n, FRAME_CHUNK):
        sl = slice(start, start + FRAME_CHUNK)
        local[sl] = to_local(data_points, idx[sl], origin[sl], basis[sl], radius[sl])
    check_surface(local, idx)
    return Frames(idx, origin, basis, radius, local)
