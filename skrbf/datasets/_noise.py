"""The mean nearest-neighbor distance ``h`` and noise in units of ``h``."""

from numbers import Real

import numpy as np
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, validate_params

from .._core import _spacing

__all__ = ["add_noise", "mean_nn_distance"]


def _check_points(points, caller):
    """``points`` as a finite float64 array of shape (n_points >= 2, n_dims >= 1)."""
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"{caller}: points must be a numeric array of shape (n_points, n_dims): {exc}"
        ) from exc
    if arr.ndim != 2:
        raise ValueError(
            f"{caller}: points must be a 2-D array of shape (n_points, n_dims); "
            f"got an array of shape {arr.shape}."
        )
    if arr.shape[1] < 1:
        raise ValueError(f"{caller}: points must have at least one coordinate (n_dims >= 1).")
    if arr.shape[0] < 2:
        raise ValueError(
            f"{caller}: points must hold at least 2 points to have a nearest "
            f"neighbor; got {arr.shape[0]}."
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"{caller}: points must be finite (no NaN or infinity).")
    return arr


def mean_nn_distance(points):
    """Mean distance from each point to its nearest other point.

    This is the ``h`` of Liew, Ramli & Majid (2016): the average, over all
    points, of the Euclidean distance to the closest other point. A point
    with an exact duplicate has distance 0, which counts as 0 in the mean.

    Parameters
    ----------
    points : array-like of shape (n_points, n_dims)
        The points, finite, at least 2 of them.

    Returns
    -------
    h : float
        The mean nearest-neighbor distance.

    Raises
    ------
    ValueError
        If ``points`` is not a finite numeric 2-D array with at least 2 rows
        and 1 column.

    Examples
    --------
    >>> from skrbf.datasets import mean_nn_distance
    >>> mean_nn_distance([[0.0, 0.0], [2.0, 0.0], [3.0, 0.0], [6.0, 0.0]])
    1.75

    An exact duplicate is at distance 0 from its nearest other point:

    >>> mean_nn_distance([[0.0, 0.0], [0.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    0.5
    """
    return _spacing.mean_nn_distance(_check_points(points, "mean_nn_distance"))


@validate_params(
    {
        "points": ["array-like"],
        "level": [Interval(Real, 0, None, closed="left")],
        "random_state": ["random_state"],
    },
    prefer_skip_nested_validation=True,
)
def add_noise(points, level, *, random_state=None):
    """Add Gaussian noise of standard deviation ``level * h`` to every coordinate.

    ``h = mean_nn_distance(points)`` is the mean nearest-neighbor distance
    of the points. Each coordinate of each point gets independent Gaussian
    noise of mean 0 and standard deviation ``level * h``, so ``level`` is
    the noise in units of the point spacing and does not depend on the scale
    of the data.

    Liew, Ramli & Majid (2016) add noise "of level" 0.5, 1, ... to their
    point clouds but do not define its unit; standard deviation
    ``level * h`` on each coordinate is skrbf's convention, not theirs.

    Parameters
    ----------
    points : array-like of shape (n_points, n_dims)
        The points, finite, at least 2 of them.
    level : float
        The noise standard deviation in units of ``h``, at least 0.
    random_state : int, RandomState instance or None, default=None
        Seed or generator for the noise; pass an int for reproducible
        output. See :func:`sklearn.utils.check_random_state`.

    Returns
    -------
    noisy : ndarray of shape (n_points, n_dims), dtype float64
        A new array: ``points`` plus the noise. ``points`` is not modified.

    Raises
    ------
    ValueError
        If ``points`` is not a finite numeric 2-D array with at least 2
        rows, ``level`` is negative or not finite, or ``random_state`` is
        not a valid seed (scikit-learn's ``InvalidParameterError``, a
        ``ValueError``, names the parameter).

    See Also
    --------
    mean_nn_distance : The unit ``h``.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf.datasets import add_noise, mean_nn_distance
    >>> grid = np.stack(np.meshgrid(np.arange(100.0), np.arange(100.0)), axis=-1)
    >>> points = grid.reshape(-1, 2)  # unit spacing: h = 1
    >>> mean_nn_distance(points)
    1.0
    >>> noisy = add_noise(points, 0.5, random_state=0)
    >>> float((noisy - points).std().round(1))
    0.5
    """
    if not np.isfinite(level):
        raise ValueError(f"The 'level' parameter of add_noise must be finite. Got {level!r}.")
    arr = _check_points(points, "add_noise")
    rng = check_random_state(random_state)
    scale = level * mean_nn_distance(arr)
    return arr + scale * rng.standard_normal(arr.shape)
