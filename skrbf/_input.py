"""The one input preparation of skrbf's estimators.

Every estimator that takes ``(X, y, sample_weight)`` calls
:func:`prepare_fit_input`; every estimator that takes a grid of smoothing
parameters calls :func:`check_rhos`; numeric hyper-parameters use
:class:`NumberInterval` (an ``Interval`` that rejects ``bool``); weights
alone (the large-N and Dask paths, the search) go through
:func:`check_sample_weight`, and ``loss=`` is :data:`LOSS_CONSTRAINT`. So
bad input gets the same message from every entry point.
"""

import inspect
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import _check_sample_weight, _num_samples, validate_data

from ._core._bootstrap import BUILTIN_LOSSES
from ._core._fit import group_sums, unique_rows

__all__ = [
    "LOSS_CONSTRAINT",
    "ZERO_WEIGHT_MESSAGE",
    "FitInput",
    "NumberInterval",
    "check_rhos",
    "check_sample_weight",
    "prepare_fit_input",
]

#: The message for ``sample_weight`` that is zero everywhere.
ZERO_WEIGHT_MESSAGE = "sample_weight is zero for every sample; at least one must be positive."


# scikit-learn >= 1.8 raises its own message for all-zero weights unless told
# not to; skrbf gives ZERO_WEIGHT_MESSAGE on every supported version.
_SAMPLE_WEIGHT_OPTIONS = {"ensure_non_negative": True}
if "allow_all_zero_weights" in inspect.signature(_check_sample_weight).parameters:
    _SAMPLE_WEIGHT_OPTIONS["allow_all_zero_weights"] = True

#: ``loss=`` of every bootstrap estimate: a built-in name or ``loss(y_true, y_pred)``.
LOSS_CONSTRAINT = [StrOptions(set(BUILTIN_LOSSES)), callable]


def check_sample_weight(sample_weight, X):
    """``sample_weight`` as every skrbf estimator checks it.

    Non-negative, finite, one per row of ``X`` (scikit-learn's checks and
    messages), and not zero everywhere (:data:`ZERO_WEIGHT_MESSAGE`).
    ``None`` gives ones. Only the length of ``X`` is used.

    Examples
    --------
    >>> from skrbf._input import check_sample_weight
    >>> check_sample_weight(None, [[0.0], [1.0]]).tolist()
    [1.0, 1.0]
    >>> check_sample_weight([0.0, 0.0], [[0.0], [1.0]])
    Traceback (most recent call last):
    ...
    ValueError: sample_weight is zero for every sample; at least one must be positive.
    """
    if sample_weight is None:  # what _check_sample_weight returns, without its cost
        return np.ones(_num_samples(X))
    w = _check_sample_weight(sample_weight, X, dtype=np.float64, **_SAMPLE_WEIGHT_OPTIONS)
    if not np.any(w > 0):
        raise ValueError(ZERO_WEIGHT_MESSAGE)
    return w


class NumberInterval(Interval):
    """``sklearn.utils._param_validation.Interval`` that rejects booleans.

    ``True`` is an ``int`` (and a ``numbers.Real``) in Python, so a plain
    ``Interval(Real, 0, None, closed="left")`` accepts ``rho=True`` as 1.0.
    A smoothing parameter or a polynomial degree is not a truth value: this
    constraint is not satisfied by ``bool`` or ``numpy.bool_``.

    Examples
    --------
    >>> from numbers import Real
    >>> from skrbf._input import NumberInterval
    >>> c = NumberInterval(Real, 0, None, closed="left")
    >>> c.is_satisfied_by(0.5), c.is_satisfied_by(True)
    (True, False)
    """

    def is_satisfied_by(self, val):
        if isinstance(val, (bool, np.bool_)):
            return False
        return super().is_satisfied_by(val)


class FitInput(NamedTuple):
    """Validated training data and its distinct locations.

    Attributes
    ----------
    X : ndarray of shape (n_samples, n_features)
        The samples (float64, finite), without the zero-weight samples.
    y : ndarray of shape (n_samples, n_targets)
        Targets, always 2-D.
    w : ndarray of shape (n_samples,)
        Non-negative weights (ones when ``sample_weight`` was None).
    y_1d : bool
        Whether ``y`` was 1-D (predictions are then 1-D).
    centers : ndarray of shape (n_centers, n_features)
        Distinct rows of ``X`` (``X[i] == centers[group_of[i]]``); in the
        order of ``X`` when all rows are distinct, otherwise sorted.
    group_of : ndarray of shape (n_samples,)
        Sample -> distinct location.
    y_centers : ndarray of shape (n_centers, n_targets)
        Weight-averaged targets of each location (0 where its weight is 0).
    w_centers : ndarray of shape (n_centers,)
        Summed weights of each location. Merging leaves the weighted
        least-squares data term unchanged up to a constant, so the smoothing
        problem on the locations has the same solution.
    trivial : bool
        No duplicates and unit weights: the locations are the samples.
    """

    X: np.ndarray
    y: np.ndarray
    w: np.ndarray
    y_1d: bool
    centers: np.ndarray
    group_of: np.ndarray
    y_centers: np.ndarray
    w_centers: np.ndarray
    trivial: bool


def _check_y(y):
    if sp.issparse(y):
        raise TypeError(
            "Sparse y is not supported: the thin plate spline needs dense targets; "
            "convert y with y.toarray()."
        )
    return y


def _numeric_y(y):
    """``y`` as float64; a clear error for strings that are not numbers."""
    if y.dtype.kind in "fc" and y.dtype == np.float64:
        return y
    if y.dtype.kind == "c":
        raise ValueError("Complex y is not supported; got dtype complex.")
    try:
        out = y.astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"y must be numeric; got dtype {y.dtype} whose values cannot be "
            f"converted to float ({exc})."
        ) from None
    if not np.all(np.isfinite(out)):
        raise ValueError("Input y contains NaN or infinity.")
    return out


def prepare_fit_input(estimator, X, y, sample_weight):
    """Validate ``(X, y, sample_weight)`` and merge duplicate locations.

    Runs scikit-learn's ``validate_data`` (float64, finite, 2-D ``X``,
    matching lengths; sets ``n_features_in_`` and ``feature_names_in_``) and
    ``_check_sample_weight`` (non-negative, finite), converts ``y`` to
    float64 with a clear message for non-numeric values, rejects sparse
    ``y``, drops zero-weight samples (one message when nothing is left) and
    merges exact duplicate rows of ``X``.

    Parameters
    ----------
    estimator : BaseEstimator
        The estimator being fitted (``validate_data`` records the input
        metadata on it).
    X, y, sample_weight
        As given to ``fit``.

    Returns
    -------
    FitInput

    Raises
    ------
    ValueError
        For NaN or infinite values, empty input, mismatched lengths,
        non-numeric ``y``, negative or non-finite weights, or weights that
        are all zero.
    TypeError
        For sparse ``X`` or ``y``.

    Examples
    --------
    >>> from skrbf import ThinPlateSplineRegressor
    >>> from skrbf._input import prepare_fit_input
    >>> inp = prepare_fit_input(
    ...     ThinPlateSplineRegressor(), [[0, 0], [1, 0], [0, 0]], [1.0, 2.0, 3.0], None
    ... )
    >>> inp.centers.tolist(), inp.y_centers[:, 0].tolist(), inp.w_centers.tolist()
    ([[0.0, 0.0], [1.0, 0.0]], [2.0, 2.0], [2.0, 1.0])
    """
    X, y = validate_data(
        estimator, X, _check_y(y), multi_output=True, y_numeric=True, dtype=np.float64
    )
    y = _numeric_y(np.asarray(y))
    w = check_sample_weight(sample_weight, X)
    y_1d = y.ndim == 1
    y2 = y.reshape(-1, 1) if y_1d else y
    positive = w > 0
    if not positive.all():  # a zero weight removes the sample
        X, y2, w = X[positive], y2[positive], w[positive]
    centers, group_of = unique_rows(X)
    distinct = centers.shape[0] == X.shape[0]
    unit = bool(np.all(w == 1.0))
    if distinct:
        # unique_rows returned X in its own order: the locations are the samples.
        y_c, w_c = y2, w
    else:
        w_c, y_c = group_sums(group_of, w, y2, centers.shape[0])
    return FitInput(X, y2, w, y_1d, centers, group_of, y_c, w_c, distinct and unit)


def check_rhos(rhos, *, name="rhos", sort=False):
    """A grid of smoothing parameters as a 1-D float array.

    Parameters
    ----------
    rhos : array-like of float
        Non-empty, finite, ``>= 0``; a scalar counts as one value. Booleans
        and strings are rejected.
    name : str, default="rhos"
        Parameter name for the messages.
    sort : bool, default=False
        Return the distinct values in increasing order (for callers that
        refine between neighbors of the grid); otherwise in the given
        order, duplicates kept.

    Returns
    -------
    ndarray of shape (n_rhos,)

    Raises
    ------
    ValueError
        When the grid is empty, not one-dimensional, contains NaN, infinity,
        negative or non-numeric values.

    Examples
    --------
    >>> from skrbf._input import check_rhos
    >>> check_rhos([1.0, 0, 0.1], sort=True)
    array([0. , 0.1, 1. ])
    """
    given = rhos
    arr = np.asarray(rhos)
    if arr.dtype.kind == "b" or (
        arr.dtype.kind == "O" and any(isinstance(v, bool) for v in arr.flat)
    ):
        raise ValueError(f"{name} must be numbers >= 0, not booleans; got {given!r}.")
    if arr.dtype.kind not in "iuf":
        try:
            arr = arr.astype(np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be numbers >= 0; got {given!r}.") from None
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim > 1:
        raise ValueError(f"{name} must be one-dimensional; got an array of shape {arr.shape}.")
    arr = arr.reshape(-1)
    if arr.size == 0 or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name} must be a non-empty array of finite values >= 0; got {given!r}.")
    return np.unique(arr) if sort else arr.copy()
