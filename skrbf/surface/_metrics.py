"""Distances from points to a triangle mesh."""

from numbers import Integral

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["distance_to_mesh"]


def _closest_on_triangles(p, a, b, c):
    """Closest points on triangles ``(a, b, c)`` to ``p``, all ``(M, 3)``.

    Ericson, *Real-Time Collision Detection*, 5.1.5, vectorised: the
    Voronoi region of the projection decides vertex, edge or face.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = vb / denom
        w = vc / denom
        out = a + ab * v[:, None] + ac * w[:, None]  # inside the face
        # edges
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    out = np.where(e_bc[:, None], b + (c - b) * t_bc[:, None], out)
    out = np.where(e_ac[:, None], a + ac * t_ac[:, None], out)
    out = np.where(e_ab[:, None], a + ab * t_ab[:, None], out)
    # vertices
    out = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, out)
    return out


def distance_to_mesh(points, vertices, faces, *, n_candidates=8):
    """Distance from each point to a triangle mesh.

    The candidates for each point are the triangles incident to its
    ``n_candidates`` nearest mesh vertices; for points near a reasonably
    even mesh (the use here: a smoothed scan against its clean surface)
    this finds the closest triangle. A point none of whose candidate
    vertices is in a triangle (vertices that no face uses) gets the
    distance to its nearest vertex instead.

    Parameters
    ----------
    points : array-like of shape (n_points, 3)
        Query points.
    vertices : array-like of shape (n_vertices, 3)
        Mesh vertex coordinates.
    faces : array-like of int, shape (n_faces, 3)
        0-based vertex indices.
    n_candidates : int, default=8
        Nearest vertices whose triangles are tested.

    Returns
    -------
    ndarray of shape (n_points,)
        Euclidean distances.

    Raises
    ------
    ValueError
        For arrays of the wrong shape, no faces, non-finite coordinates,
        face indices that are not vertex rows, or ``n_candidates < 1``.
    TypeError
        If ``n_candidates`` is not an integer.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf.surface import distance_to_mesh
    >>> V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> F = np.array([[0, 1, 2]])
    >>> distance_to_mesh([[0.2, 0.2, 0.5], [2.0, 0, 0]], V, F, n_candidates=3)
    array([0.5, 1. ])
    """
    P = np.asarray(points, dtype=np.float64)
    V = np.asarray(vertices, dtype=np.float64)
    F_given = np.asarray(faces)
    if P.ndim != 2 or P.shape[1] != 3 or V.ndim != 2 or V.shape[1] != 3:
        raise ValueError("points and vertices must have shape (n, 3).")
    if V.shape[0] == 0:
        raise ValueError("vertices must hold at least one vertex.")
    if not (np.isfinite(P).all() and np.isfinite(V).all()):
        raise ValueError("points and vertices must be finite (no NaN or infinity).")
    if F_given.ndim != 2 or F_given.shape[1] != 3:
        raise ValueError("faces must have shape (n_faces, 3).")
    if F_given.shape[0] == 0:
        raise ValueError("faces must hold at least one triangle (the distance is to a mesh).")
    F = F_given.astype(np.intp)
    if not np.array_equal(F, F_given) or F.min() < 0 or F.max() >= V.shape[0]:
        raise ValueError(
            f"faces must hold integer vertex indices in [0, {V.shape[0]}) (0-based rows "
            "of vertices)."
        )
    if isinstance(n_candidates, (bool, np.bool_)) or not isinstance(n_candidates, Integral):
        raise TypeError(f"n_candidates must be an integer >= 1; got {n_candidates!r}.")
    if n_candidates < 1:
        raise ValueError(f"n_candidates must be an integer >= 1; got {n_candidates}.")
    # vertex -> incident faces, as a padded table
    order = np.argsort(F.reshape(-1), kind="stable")
    owners = order // 3
    counts = np.bincount(F.reshape(-1), minlength=V.shape[0])
    starts = np.concatenate([[0], np.cumsum(counts)])
    width = max(int(counts.max()), 1)
    table = np.full((V.shape[0], width), -1, dtype=np.intp)
    col = np.arange(owners.size) - np.repeat(starts[:-1], counts)
    table[np.repeat(np.arange(V.shape[0]), counts), col] = owners
    k = min(n_candidates, V.shape[0])
    _, near = cKDTree(V).query(P, k=k)
    near = near.reshape(P.shape[0], k)
    best = np.full(P.shape[0], np.inf)
    for j in range(k):
        cand = table[near[:, j]]  # (n, width)
        for c in range(width):
            f = cand[:, c]
            ok = f >= 0
            if not ok.any():
                continue
            tri = F[f[ok]]
            q = _closest_on_triangles(P[ok], V[tri[:, 0]], V[tri[:, 1]], V[tri[:, 2]])
            d = np.sqrt(((P[ok] - q) ** 2).sum(axis=1))
            best[ok] = np.minimum(best[ok], d)
    # points with no incident triangle near: fall back to the nearest vertex
    missing = ~np.isfinite(best)
    if missing.any():
        best[missing] = np.sqrt(((P[missing] - V[near[missing, 0]]) ** 2).sum(axis=1))
    return best


def vertex_normals(vertices, faces):
    """Unit vertex normals of a triangle mesh: area-weighted face normals summed.

    The face normals follow the faces' vertex order (counter-clockwise:
    outwards for a consistently oriented closed mesh); a vertex in no face
    gets a zero row.

    Parameters
    ----------
    vertices : array-like of shape (n_vertices, 3)
    faces : array-like of int, of shape (n_faces, 3)

    Returns
    -------
    ndarray of shape (n_vertices, 3)

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf.surface._metrics import vertex_normals
    >>> V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> vertex_normals(V, np.array([[0, 1, 2]]))[0].tolist()
    [0.0, 0.0, 1.0]
    """
    V = np.asarray(vertices, dtype=float)
    F = np.asarray(faces, dtype=np.intp)
    face_n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # 2 * area * unit
    out = np.zeros_like(V)
    for c in range(3):
        np.add.at(out, F[:, c], face_n)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, norm, out=np.zeros_like(out), where=norm > 0)


def normal_angle_error(normals, reference):
    """Angles (degrees) between estimated and reference unit normals.

    Returns ``(angle, flipped)``: ``angle`` ``(n,)`` the unoriented angle
    ``arccos |n . r|`` in ``[0, 90]``, and ``flipped`` the fraction of the
    normals that point against their reference (``n . r < 0``), a measure
    of the orientation's consistency with the reference's.
    """
    dots = np.einsum("ij,ij->i", normals, reference)
    angle = np.degrees(np.arccos(np.clip(np.abs(dots), 0.0, 1.0)))
    return angle, float(np.mean(dots < 0))
