r"""Classic truth-known test functions for scattered-data smoothing.

The bivariate functions are the test set of Franke (1979) as collected by
Renka & Brown (1999) (their F1-F6), all on the unit square; one 1-D curve
and the trivariate extension of Franke's function complete the set. They
serve the selection benchmark (``benchmarks/bench_selection.py``), where
the truth is needed to judge the chosen smoothing parameter.

References
----------
R. Franke, "A critical comparison of some methods for interpolation of
scattered data", Naval Postgraduate School, Tech. Rep. NPS-53-79-003, 1979.

R. J. Renka and R. Brown, "Algorithm 792: accuracy tests of ACM algorithms
for interpolation of scattered data in the plane", ACM Trans. Math. Softw.
25 (1), 78-94, 1999.

R. J. Renka, "Multivariate interpolation of large sets of scattered data",
ACM Trans. Math. Softw. 14 (2), 139-148, 1988 (the trivariate Franke
function of its tests).
"""

from numbers import Integral, Real

import numpy as np
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions, validate_params

from ._franke import franke

__all__ = ["CLASSIC_FUNCTIONS", "classic_function", "make_classic"]


def _cliff(X):
    x, y = X[:, 0], X[:, 1]
    return (np.tanh(9.0 * y - 9.0 * x) + 1.0) / 9.0


def _saddle(X):
    x, y = X[:, 0], X[:, 1]
    return (1.25 + np.cos(5.4 * y)) / (6.0 + 6.0 * (3.0 * x - 1.0) ** 2)


def _r2(X):
    return (X[:, 0] - 0.5) ** 2 + (X[:, 1] - 0.5) ** 2


def _gentle(X):
    return np.exp(-81.0 / 16.0 * _r2(X)) / 3.0


def _steep(X):
    return np.exp(-81.0 / 4.0 * _r2(X)) / 3.0


def _sphere(X):
    return np.sqrt(64.0 - 81.0 * _r2(X)) / 9.0 - 0.5


def _wahba_1d(X):
    t = X[:, 0]
    return 4.26 * (np.exp(-3.25 * t) - 4.0 * np.exp(-6.5 * t) + 3.0 * np.exp(-9.75 * t))


def _franke_3d(X):
    x, y, z = 9.0 * X[:, 0], 9.0 * X[:, 1], 9.0 * X[:, 2]
    return (
        0.75 * np.exp(-((x - 2.0) ** 2 + (y - 2.0) ** 2 + (z - 2.0) ** 2) / 4.0)
        + 0.75 * np.exp(-((x + 1.0) ** 2) / 49.0 - (y + 1.0) / 10.0 - (z + 1.0) / 10.0)
        + 0.5 * np.exp(-((x - 7.0) ** 2 + (y - 3.0) ** 2 + (z - 5.0) ** 2) / 4.0)
        - 0.2 * np.exp(-((x - 4.0) ** 2) - (y - 7.0) ** 2 - (z - 5.0) ** 2)
    )


#: name -> (function, dimension, one-line description)
_FUNCTIONS = {
    "franke": (franke, 2, "Franke's function (Renka & Brown F1): two peaks and a dip"),
    "cliff": (_cliff, 2, "F2: a smoothed step (tanh) along the diagonal"),
    "saddle": (_saddle, 2, "F3: a saddle"),
    "gentle": (_gentle, 2, "F4: a gentle Gaussian bump"),
    "steep": (_steep, 2, "F5: a steep Gaussian bump"),
    "sphere": (_sphere, 2, "F6: part of a sphere"),
    "wahba_1d": (_wahba_1d, 1, "4.26 (e^-3.25t - 4 e^-6.5t + 3 e^-9.75t), a 1-D curve"),
    "franke_3d": (_franke_3d, 3, "the trivariate Franke function (Renka 1988)"),
}

#: Names of the test functions, for :func:`classic_function` and :func:`make_classic`.
CLASSIC_FUNCTIONS = tuple(_FUNCTIONS)

_RANGES = {}


def _check_name(name):
    if name not in _FUNCTIONS:
        raise ValueError(f"name must be one of {CLASSIC_FUNCTIONS}; got {name!r}.")
    return _FUNCTIONS[name]


def _range(name):
    """max - min of the function on a fine grid of its unit cube."""
    if name not in _RANGES:
        f, d, _ = _FUNCTIONS[name]
        k = {1: 2001, 2: 401, 3: 61}[d]
        g = np.linspace(0.0, 1.0, k)
        X = np.stack(np.meshgrid(*([g] * d), indexing="ij"), axis=-1).reshape(-1, d)
        v = f(X)
        _RANGES[name] = float(v.max() - v.min())
    return _RANGES[name]


def classic_function(name, X):
    r"""Evaluate one of the classic test functions.

    ================ === ==========================================================
    name             d   function (``r^2 = (x - 1/2)^2 + (y - 1/2)^2``)
    ================ === ==========================================================
    ``"franke"``     2   Franke's function, :func:`~skrbf.datasets.franke`
    ``"cliff"``      2   ``(tanh(9y - 9x) + 1) / 9``
    ``"saddle"``     2   ``(1.25 + cos(5.4y)) / (6 + 6 (3x - 1)^2)``
    ``"gentle"``     2   ``exp(-81/16 r^2) / 3``
    ``"steep"``      2   ``exp(-81/4 r^2) / 3``
    ``"sphere"``     2   ``sqrt(64 - 81 r^2) / 9 - 1/2``
    ``"wahba_1d"``   1   ``4.26 (e^{-3.25t} - 4 e^{-6.5t} + 3 e^{-9.75t})``
    ``"franke_3d"``  3   Franke's function with a third coordinate ``z`` in
                         each term (Renka 1988)
    ================ === ==========================================================

    The 2-D functions are Renka & Brown's (1999) F1-F6 (Franke 1979). All
    are defined on the unit cube ``[0, 1]^d``; ``"sphere"`` is real for
    ``r^2 <= 64/81`` (the whole unit square).

    Parameters
    ----------
    name : str
        One of :data:`CLASSIC_FUNCTIONS`.
    X : array-like of shape (n_samples, d)
        Points, with ``d`` the function's dimension.

    Returns
    -------
    ndarray of shape (n_samples,)

    Raises
    ------
    ValueError
        For an unknown name or ``X`` of the wrong shape.

    Examples
    --------
    >>> from skrbf.datasets import classic_function
    >>> classic_function("gentle", [[0.5, 0.5], [0.0, 0.0]]).round(4)
    array([0.3333, 0.0265])
    >>> classic_function("wahba_1d", [[0.0]])
    array([0.])
    """
    f, d, _ = _check_name(name)
    try:
        X = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"X must be a numeric array of shape (n_samples, {d}): {exc}") from exc
    if X.ndim != 2 or X.shape[1] != d:
        raise ValueError(f"X must be of shape (n_samples, {d}) for {name!r}; got {X.shape}.")
    return f(X)


def _sites(rng, n, d, kind):
    if kind == "uniform":
        return rng.uniform(size=(n, d))
    # 70% in 8 Gaussian clusters (sd 0.07), 30% uniform background.
    n_bg = round(0.3 * n)
    centres = rng.uniform(0.15, 0.85, size=(8, d))
    X = np.empty((n, d))
    X[:n_bg] = rng.uniform(size=(n_bg, d))
    which = rng.randint(0, 8, size=n - n_bg)
    pts = centres[which] + 0.07 * rng.standard_normal((n - n_bg, d))
    bad = np.any((pts < 0) | (pts > 1), axis=1)
    while np.any(bad):  # redraw outside the cube
        pts[bad] = centres[which[bad]] + 0.07 * rng.standard_normal((int(bad.sum()), d))
        bad = np.any((pts < 0) | (pts > 1), axis=1)
    X[n_bg:] = pts
    return X


@validate_params(
    {
        "name": [StrOptions(set(CLASSIC_FUNCTIONS))],
        "n_samples": [Interval(Integral, 1, None, closed="left")],
        "noise": [Interval(Real, 0, None, closed="left")],
        "noise_kind": [StrOptions({"gaussian", "student_t", "outliers"})],
        "sites": [StrOptions({"uniform", "clustered"})],
        "random_state": ["random_state"],
        "return_truth": ["boolean"],
    },
    prefer_skip_nested_validation=True,
)
def make_classic(
    name,
    n_samples,
    *,
    noise=0.0,
    noise_kind="gaussian",
    sites="uniform",
    random_state=None,
    return_truth=False,
):
    """Sample a classic test function at random sites, with noise.

    Parameters
    ----------
    name : str
        One of :data:`CLASSIC_FUNCTIONS` (see :func:`classic_function`).
    n_samples : int
        Number of points.
    noise : float, default=0.0
        Noise standard deviation as a fraction of the function's range
        (``max - min`` over the unit cube, computed on a fine grid).
    noise_kind : {"gaussian", "student_t", "outliers"}, default="gaussian"
        ``"gaussian"``: independent normal noise. ``"student_t"``: Student t
        with 3 degrees of freedom, scaled to the same standard deviation
        (heavy tails). ``"outliers"``: Gaussian noise plus gross outliers on
        2% of the points (at least one), each shifted by a uniform
        ``0.5``-``1`` times the range with a random sign.
    sites : {"uniform", "clustered"}, default="uniform"
        ``"uniform"`` on the unit cube, or ``"clustered"``: 70% of the points
        in 8 Gaussian clusters (standard deviation 0.07, centres uniform in
        ``[0.15, 0.85]^d``, redrawn inside the cube) and 30% uniform.
    random_state : int, RandomState instance or None, default=None
        Seeds the sites (drawn first) and then the noise.
    return_truth : bool, default=False
        Also return the noise-free values.

    Returns
    -------
    X : ndarray of shape (n_samples, d)
    y : ndarray of shape (n_samples,)
    y_true : ndarray of shape (n_samples,)
        Only if ``return_truth``.

    Raises
    ------
    ValueError
        For an unknown name or invalid parameters (scikit-learn's
        ``InvalidParameterError``, a ``ValueError``, names the parameter).

    Examples
    --------
    >>> from skrbf.datasets import make_classic
    >>> X, y, f = make_classic("cliff", 50, noise=0.1, random_state=0, return_truth=True)
    >>> X.shape, y.shape
    ((50, 2), (50,))
    >>> X3, y3 = make_classic("franke_3d", 20, sites="clustered", random_state=0)
    >>> X3.shape
    (20, 3)
    """
    if not np.isfinite(noise):
        raise ValueError(f"The 'noise' parameter of make_classic must be finite. Got {noise!r}.")
    f, d, _ = _FUNCTIONS[name]
    rng = check_random_state(random_state)
    n = int(n_samples)
    X = _sites(rng, n, d, sites)
    y_true = f(X)
    sd = noise * _range(name)
    if noise_kind == "student_t":
        e = rng.standard_t(3, size=n) / np.sqrt(3.0)
    else:
        e = rng.standard_normal(n)
    y = y_true + sd * e
    if noise_kind == "outliers":
        k = max(1, round(0.02 * n))
        idx = rng.choice(n, size=k, replace=False)
        shift = rng.uniform(0.5, 1.0, size=k) * rng.choice([-1.0, 1.0], size=k)
        y[idx] += shift * _range(name)
    if return_truth:
        return X, y, y_true
    return X, y
