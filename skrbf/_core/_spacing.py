"""The mean nearest-neighbor distance ``h`` of a point set (plain numpy).

The one definition that :func:`skrbf.datasets.mean_nn_distance`,
:func:`skrbf.h_rho_grid` and :class:`skrbf.surface.LocalTPSSmoother` use.
"""

from scipy.spatial import cKDTree

__all__ = ["mean_nn_distance"]


def mean_nn_distance(points):
    """Mean distance from each point to its nearest other point.

    ``points`` is a finite float array of shape ``(n_points >= 2, n_dims)``
    (callers validate). A point with an exact duplicate has distance 0,
    which counts as 0 in the mean.
    """
    dist, _ = cKDTree(points).query(points, k=2, workers=-1)  # the same on any threads
    # Column 0 is a point at distance 0 (the point itself or a duplicate of
    # it), column 1 the nearest other point; for a duplicate both are 0.
    return float(dist[:, 1].mean())
