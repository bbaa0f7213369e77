"""Training error (Eq. 6), bootstrap leave-one-out error (Eq. 7), .632, .632+."""

from dataclasses import dataclass
from numbers import Integral

import numpy as np
import scipy.sparse as sp
from sklearn.base import clone
from sklearn.utils import _safe_indexing
from sklearn.utils._param_validation import HasMethods, validate_params
from sklearn.utils.parallel import Parallel, delayed
from sklearn.utils.validation import check_consistent_length, indexable

from .._core._bootstrap import (
    OOBAccumulator,
    no_information_error,
    pointwise_loss,
    summarize,
    warn_never_out_of_bag,
)
from .._input import LOSS_CONSTRAINT
from ._split import check_bootstrap_splits

__all__ = ["BootstrapLOOResult", "bootstrap_loo_error", "training_error"]


def _fit_kwargs(sample_weight, idx=None):
    if sample_weight is None:
        return {}
    return {"sample_weight": sample_weight if idx is None else sample_weight[idx]}


def _fit_predict(estimator, X, y, train, test, sample_weight=None):
    """Fit a clone on ``train`` and predict ``test``; one joblib task.

    The estimator runs with the caller's BLAS settings: skrbf limits BLAS
    threads only around its own small systems (which every
    ``ThinPlateSplineRegressor`` fit of a few hundred points is).
    """
    est = clone(estimator)
    est.fit(_safe_indexing(X, train), _safe_indexing(y, train), **_fit_kwargs(sample_weight, train))
    return est.predict(_safe_indexing(X, test))


def _fit_full(estimator, X, y, sample_weight=None):
    """Fit a clone on all data; return it and its in-sample predictions."""
    est = clone(estimator).fit(X, y, **_fit_kwargs(sample_weight))
    return est, est.predict(X)


@dataclass(frozen=True)
class BootstrapLOOResult:
    """Every bootstrap error estimate of one model, from the same fits.

    Attributes
    ----------
    bootstrap_loo_error : float
        Eq. 7 (Efron's ``Err(1)``): for each point the mean loss over the
        fits whose bootstrap set left it out, then the mean over the points
        that were left out at least once.
    training_error : float
        Eq. 6: mean loss of the fit to all points (NaN when not computed).
    error_632 : float
        ``0.368 * training_error + 0.632 * bootstrap_loo_error``.
    error_632plus : float
        Efron & Tibshirani's (1997) .632+ estimator.
    split_mean_error : float
        Mean of the per-split mean test losses (what ``GridSearchCV``
        averages); not Eq. 7.
    no_information_error : float
        ``gamma``: mean loss over all pairs of targets and full-fit
        predictions.
    relative_overfitting_rate : float
        ``R`` of the .632+ rule, in [0, 1].
    point_errors : ndarray of shape (n_samples,)
        Mean out-of-bag loss of each point; NaN for points that were in
        every bootstrap set.
    point_counts : ndarray of shape (n_samples,)
        Number of splits that left each point out.
    split_errors : ndarray of shape (n_splits,)
        Mean test loss of each split.
    never_out_of_bag : ndarray
        Indices of points that were in every bootstrap set (left out of
        Eq. 7's mean).
    """

    bootstrap_loo_error: float
    training_error: float
    error_632: float
    error_632plus: float
    split_mean_error: float
    no_information_error: float
    relative_overfitting_rate: float
    point_errors: np.ndarray
    point_counts: np.ndarray
    split_errors: np.ndarray
    never_out_of_bag: np.ndarray


def check_xy(X, y):
    """Indexable ``X`` and ``y`` of consistent length."""
    if y is None:
        raise ValueError("y is required: the error estimators compare predictions to y.")
    if sp.issparse(y):
        raise TypeError(
            "y must be a dense array-like: the error estimators compare predictions to y "
            f"point by point; got a sparse {type(y).__name__}. Use y.toarray()."
        )
    X, y = indexable(X, y)
    check_consistent_length(X, y)
    return X, y


@validate_params(
    {
        "estimator": [HasMethods(["fit", "predict"])],
        "X": ["array-like"],
        "y": ["array-like"],
        "loss": LOSS_CONSTRAINT,
    },
    prefer_skip_nested_validation=False,
)
def training_error(estimator, X, y, *, loss="absolute"):
    """Training error, the paper's Eq. 6: mean loss of the fit to all points.

    Parameters
    ----------
    estimator : estimator object
        A regressor with ``fit`` and ``predict``; it is cloned.
    X : array-like of shape (n_samples, n_features)
        Training points.
    y : array-like of shape (n_samples,) or (n_samples, n_targets)
        Targets.
    loss : {"absolute", "squared"} or callable, default="absolute"
        ``"absolute"`` is the paper's ``|f(x_i) - z_i|``. A callable
        ``loss(y_true, y_pred)`` returns one loss per sample.

    Returns
    -------
    float
        ``(1/N) sum_i loss(y_i, f(x_i))``.

    Raises
    ------
    ValueError
        For an unknown ``loss`` or inconsistent ``X`` and ``y``.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf import ThinPlateSplineRegressor
    >>> from skrbf.model_selection import training_error
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(size=(40, 2))
    >>> y = np.sin(4 * X[:, 0]) + 0.1 * rng.normal(size=40)
    >>> float(training_error(ThinPlateSplineRegressor(rho=0.0), X, y)) < 1e-8
    True
    """
    X, y = check_xy(X, y)
    _, pred = _fit_full(estimator, X, y)
    return float(pointwise_loss(loss, np.asarray(y), pred).mean())


@validate_params(
    {
        "estimator": [HasMethods(["fit", "predict"])],
        "X": ["array-like"],
        "y": ["array-like"],
        "cv": [None, HasMethods(["split"]), HasMethods(["__iter__"])],
        "loss": LOSS_CONSTRAINT,
        "n_jobs": [Integral, None],
        "return_details": ["boolean"],
    },
    prefer_skip_nested_validation=False,
)
def bootstrap_loo_error(
    estimator, X, y, *, cv=None, loss="absolute", n_jobs=None, return_details=False
):
    """Bootstrap leave-one-out error, the paper's Eq. 7 (Efron's ``Err(1)``).

    .. math::

        \\widehat{Err}^{(1)} = \\frac{1}{N} \\sum_{i=1}^{N}
        \\frac{1}{|C_i|} \\sum_{b \\in C_i} L\\big(y_i, f^{*b}(x_i)\\big),

    with ``C_i`` the splits whose training set does not contain point ``i``.
    Each point's losses are averaged first, then the points: this is not
    the mean of per-split scores that ``GridSearchCV`` reports. Points that
    were in every training set are left out of the mean (with a warning),
    never counted as zero.

    Parameters
    ----------
    estimator : estimator object
        A regressor with ``fit`` and ``predict``; it is cloned for every fit.
    X : array-like of shape (n_samples, n_features)
        Training points.
    y : array-like of shape (n_samples,) or (n_samples, n_targets)
        Targets.
    cv : BootstrapLOOSplitter, splitter or iterable, default=None
        The splits. ``None`` means ``BootstrapLOOSplitter()`` (50 bootstrap
        sets, unseeded); any object with a ``split`` method or an iterable of
        ``(train, test)`` index pairs also works. Every test set must be
        non-empty.
    loss : {"absolute", "squared"} or callable, default="absolute"
        Per-sample loss. ``"absolute"`` is the paper's. A callable
        ``loss(y_true, y_pred)`` returns one loss per sample.
    n_jobs : int, default=None
        Parallel fits with joblib (``None`` means 1 unless in a
        ``joblib.parallel_config`` context). Results do not depend on it.
    return_details : bool, default=False
        Return a :class:`BootstrapLOOResult` with the training error, the
        .632 and .632+ estimates, per-point and per-split errors (one more
        fit, on all data).

    Returns
    -------
    float or BootstrapLOOResult
        Eq. 7, or all estimates when ``return_details`` is true.

    Raises
    ------
    ValueError
        For an unknown ``loss``, a ``cv`` with an empty test or training set,
        or fewer than 2 samples.

    See Also
    --------
    BootstrapLOOSearchCV : choose hyperparameters by these criteria.
    skrbf.ThinPlateSplineCV : the fast path for the smoothing parameter.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf import ThinPlateSplineRegressor
    >>> from skrbf.model_selection import BootstrapLOOSplitter, bootstrap_loo_error
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(size=(40, 2))
    >>> y = np.sin(4 * X[:, 0]) + 0.1 * rng.normal(size=40)
    >>> cv = BootstrapLOOSplitter(20, random_state=0)
    >>> res = bootstrap_loo_error(
    ...     ThinPlateSplineRegressor(rho=1e-3), X, y, cv=cv, return_details=True
    ... )
    >>> bool(res.training_error < res.error_632 < res.bootstrap_loo_error)
    True
    >>> res.point_errors.shape, res.split_errors.shape
    ((40,), (20,))
    """
    X, y = check_xy(X, y)
    splits = check_bootstrap_splits(cv, X, y)
    y_arr = np.asarray(y)
    n = y_arr.shape[0]
    preds = Parallel(n_jobs=n_jobs)(
        delayed(_fit_predict)(estimator, X, y, train, test) for train, test in splits
    )
    acc = OOBAccumulator(n, 1)
    for (_, test), pred in zip(splits, preds, strict=True):
        acc.add(test, pointwise_loss(loss, y_arr[test], pred))
    missing = warn_never_out_of_bag(acc.counts, stacklevel=2)
    if not return_details:
        return float(acc.point_errors()[acc.counts > 0, 0].mean())
    _, full_pred = _fit_full(estimator, X, y)
    return _result_from(acc, y_arr, full_pred, loss, missing, column=0)


def _result_from(acc, y, full_pred, loss, missing, column):
    """Build a :class:`BootstrapLOOResult` for one column of ``acc``."""
    train_err = pointwise_loss(loss, y, full_pred).mean()
    gamma = no_information_error(loss, y, full_pred)
    s = summarize(acc, [train_err] * acc.sums.shape[1], [gamma] * acc.sums.shape[1])
    return BootstrapLOOResult(
        **{key: float(values[column]) for key, values in s.items()},  # the scalar fields
        point_errors=acc.point_errors()[:, column],
        point_counts=acc.counts.copy(),
        split_errors=np.vstack(acc.split_errors)[:, column],
        never_out_of_bag=missing,
    )
