"""The thin plate spline smoothing regressor (the paper's Eq. 5)."""

import warnings
from numbers import Integral, Real
from typing import NamedTuple

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils.validation import check_is_fitted, validate_data

from ._core._fit import (
    check_unisolvent,
    fit_tps,
    normalize,
    poly_coef_in_original_coordinates,
)
from ._core._kernel import DEFAULT_CHUNK_BYTES, evaluate_tps, polynomial_powers
from ._core._tolerances import RCOND_WARN
from ._input import NumberInterval, prepare_fit_input
from .exceptions import ConditioningWarning

__all__ = ["ThinPlateSplineRegressor"]


def conditioning_message(rcond, rho):
    """Text of the :class:`ConditioningWarning` for a fit at ``rho``."""
    state = "numerically singular" if rcond == 0.0 else f"ill-conditioned (rcond ~ {rcond:.1e})"
    return (
        f"The thin plate spline system at rho={rho:g} is {state}"
        + (
            "; a truncated eigendecomposition (minimum-norm solution) was used"
            if rcond == 0.0
            else ""
        )
        + ". Fitted values may be inaccurate. Use rho > 0, merge or remove "
        "near-duplicate points, or fit fewer points."
    )


class _Fitted(NamedTuple):
    """Everything one fit computes (2-D coefficients), before assignment."""

    centers_n: np.ndarray  # centres in normalized coordinates
    coef_n: np.ndarray  # RBF weights in normalized units (n, t)
    poly_coef_n: np.ndarray  # polynomial in normalized coordinates (m, t)
    centers: np.ndarray
    shift: np.ndarray
    scale: float
    powers: np.ndarray
    rcond: float
    rbf_coef: np.ndarray  # in the units of X (n, t)
    poly_coef: np.ndarray  # monomials of X (m, t)


class ThinPlateSplineRegressor(RegressorMixin, BaseEstimator):
    r"""Thin plate spline smoothing regression.

    Fits ``s(x) = p(x) + sum_j lam_j phi(|x - x_j|)`` with
    ``phi(r) = r^2 log r`` (``phi(0) = 0``) and ``p`` a polynomial of total
    degree ``degree``, by solving the smoothing system of Liew, Ramli & Majid
    (2016), Eq. 5, with sample weights ``W``:

    .. math::

        \begin{bmatrix} 0 & P^T \\ P & A + \rho W^{-1} \end{bmatrix}
        \begin{bmatrix} a \\ \lambda \end{bmatrix} =
        \begin{bmatrix} 0 \\ y \end{bmatrix}.

    This is the minimiser of ``sum_i w_i (y_i - s(x_i))^2 + rho * J(s)``
    with ``J(s) = lam^T A lam`` the (scaled) bending energy. ``rho = 0``
    interpolates. With unit weights the fit equals
    ``scipy.interpolate.RBFInterpolator(X, y, kernel="thin_plate_spline",
    degree=degree, smoothing=rho)``.

    Parameters
    ----------
    rho : float, default=0.0
        Smoothing parameter, ``>= 0``. It has the units of the kernel,
        length squared: scaling ``X`` by ``c`` and ``rho`` by ``c**2`` gives
        the same fit.
    degree : {1, 2}, default=1
        Total degree of the polynomial part. The kernel is conditionally
        positive definite of order 2 in every dimension, so at least the
        linear polynomial is required. As ``rho`` grows the fit tends to the
        weighted least-squares polynomial of this degree.

    Attributes
    ----------
    centers_ : ndarray of shape (n_centers, n_features)
        The distinct training points with positive weight (exact duplicates
        merged), in the original coordinates.
    rbf_coef_ : ndarray of shape (n_centers,) or (n_centers, n_targets)
        RBF weights ``lam_j`` in the original coordinates.
    poly_coef_ : ndarray of shape (n_poly_terms,) or (n_poly_terms, n_targets)
        Coefficients of the polynomial part for the monomials of the
        original coordinates whose exponents are the rows of
        ``poly_powers_``.
    poly_powers_ : ndarray of shape (n_poly_terms, n_features)
        Exponents of the monomials, constant term first.
    shift_ : ndarray of shape (n_features,)
        Centroid subtracted internally for conditioning.
    scale_ : float
        Length by which the shifted points are divided internally.
    condition_rcond_ : float
        Estimated reciprocal condition number (1-norm) of the projected
        system; 0 when it was numerically singular.
    n_features_in_ : int
        Number of features seen during fit.
    feature_names_in_ : ndarray of shape (n_features_in_,)
        Names of features seen during fit; only defined when ``X`` has
        feature names that are all strings.

    See Also
    --------
    ThinPlateSplineCV : chooses ``rho`` by bootstrap leave-one-out error,
        exact leave-one-out or GCV.
    scipy.interpolate.RBFInterpolator : scipy's RBF interpolator.

    Notes
    -----
    Inputs are shifted to their centroid and divided by one length for
    conditioning; the polynomial side conditions are eliminated with an
    orthonormal null-space basis (Householder QR of ``W^(1/2) P``), and the
    remaining symmetric positive definite system is solved by Cholesky with
    a condition estimate. A numerically singular system (``rho = 0`` on
    near-duplicate points) falls back to a truncated eigendecomposition with
    a :class:`~skrbf.exceptions.ConditioningWarning`. Exact duplicate rows
    of ``X`` are merged (weights summed, targets weight-averaged), which
    makes integer weights equivalent to repeated rows. Prediction runs in
    chunks of bounded memory, threaded over the cores.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf import ThinPlateSplineRegressor
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(size=(50, 2))
    >>> y = X[:, 0] + 2 * X[:, 1]
    >>> reg = ThinPlateSplineRegressor(rho=0.1).fit(X, y)
    >>> reg.predict([[0.5, 0.5]]).round(6)
    array([1.5])
    """

    _parameter_constraints: dict = {
        "rho": [NumberInterval(Real, 0, None, closed="left")],
        "degree": [NumberInterval(Integral, 1, 2, closed="both")],
    }

    def __init__(self, rho=0.0, *, degree=1):
        self.rho = rho
        self.degree = degree

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, sample_weight=None):
        """Fit the thin plate spline smoother.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training points. Sparse input is not supported.
        y : array-like of shape (n_samples,) or (n_samples, n_targets)
            Target values.
        sample_weight : array-like of shape (n_samples,), default=None
            Non-negative weights ``W``; a zero weight removes the point.

        Returns
        -------
        self : ThinPlateSplineRegressor
            The fitted estimator.

        Raises
        ------
        ValueError
            For NaN or infinite input, negative weights, empty input, too few
            distinct points, or points that do not determine the polynomial
            (e.g. collinear in 2-D).
        TypeError
            For sparse input.
        """
        inp = prepare_fit_input(self, X, y, sample_weight)
        fitted = self._fit_centers(inp.centers, inp.y_centers, inp.w_centers)
        # Every fitted attribute is assigned here, after all computation:
        # a failed refit leaves no mixture of old and new state.
        self._set_fitted(fitted, inp.y_1d)
        return self

    def _fit_centers(self, Xu, yu, wu):
        """Fit on validated, distinct points with 2-D targets; returns a _Fitted."""
        norm = normalize(Xu)
        Xn = norm.apply(Xu)
        check_unisolvent(Xn, self.degree)
        powers = polynomial_powers(Xn.shape[1], self.degree)
        rho_n = float(self.rho) / norm.scale**2
        fit = fit_tps(Xn, yu, wu, rho_n, powers)
        if fit.rcond < RCOND_WARN:
            warnings.warn(
                conditioning_message(fit.rcond, self.rho), ConditioningWarning, stacklevel=3
            )
        rbf = fit.coef / norm.scale**2
        poly = poly_coef_in_original_coordinates(fit, Xn, norm, powers)
        return _Fitted(
            Xn, fit.coef, fit.poly_coef, Xu, norm.shift, norm.scale, powers, fit.rcond, rbf, poly
        )

    def _set_fitted(self, fitted, y_1d):
        self._centers_n = fitted.centers_n
        self._coef_n = fitted.coef_n
        self._poly_coef_n = fitted.poly_coef_n
        self._y_1d = y_1d
        self.centers_ = fitted.centers
        self.shift_ = fitted.shift
        self.scale_ = fitted.scale
        self.poly_powers_ = fitted.powers
        self.condition_rcond_ = fitted.rcond
        self.rbf_coef_ = fitted.rbf_coef[:, 0] if y_1d else fitted.rbf_coef
        self.poly_coef_ = fitted.poly_coef[:, 0] if y_1d else fitted.poly_coef

    def predict(self, X):
        """Evaluate the fitted spline.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points. Evaluated in chunks of bounded memory (about
            32 MB of scratch per thread), threaded over the cores.

        Returns
        -------
        y_pred : ndarray of shape (n_queries,) or (n_queries, n_targets)
            Predictions, 1-D when ``y`` was 1-D in ``fit``.
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        Xn = (X - self.shift_) / self.scale_
        out = evaluate_tps(
            Xn,
            self._centers_n,
            self._coef_n,
            self._poly_coef_n,
            self.poly_powers_,
            chunk_bytes=DEFAULT_CHUNK_BYTES,
        )
        return out[:, 0] if self._y_1d else out

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.input_tags.sparse = False
        return tags
