"""The thin plate spline smoothing regressor (the paper's Eq. 5)."""

import warnings
from numbers import Integral, Real
from typing import NamedTuple

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils import check_random_state
from sklearn.utils._available_if import available_if
from sklearn.utils._param_validation import StrOptions
from sklearn.utils.validation import check_is_fitted, validate_data

from . import _dask
from ._core._criteria import pure_error
from ._core._derivatives import evaluate_gradient, evaluate_hessian, near_center_message
from ._core._fit import (
    MAX_QUERY_RADIUS,
    check_unisolvent,
    coefficients_in_original_units,
    dense_fit_bytes,
    fit_tps,
    normalize,
    rho_to_normalized,
)
from ._core._kernel import (
    DEFAULT_CHUNK_BYTES,
    evaluate_tps,
    polynomial_matrix,
    polynomial_powers,
)
from ._core._memory import check_memory
from ._core._tolerances import RCOND_WARN
from ._core._uncertainty import (
    NO_POSTERIOR_AT_RHO_ZERO,
    LowRankPosterior,
    bootstrap_counts,
    bootstrap_predictions,
    check_interval,
    check_noise_std,
    lowrank_posterior,
    noise_std,
    normal_interval,
    percentile_band,
    posterior_factor,
    posterior_variance,
)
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

    centers_n: np.ndarray  # centers in normalized coordinates
    coef_n: np.ndarray  # RBF weights in normalized units (n, t)
    poly_coef_n: np.ndarray  # polynomial in normalized coordinates (m, t)
    centers: np.ndarray
    shift: np.ndarray
    scale: float
    powers: np.ndarray
    rcond: float
    rbf_coef: np.ndarray  # in the units of X (n, t)
    poly_coef: np.ndarray  # monomials of X (m, t)


class _UQData(NamedTuple):
    """What the posterior std and the bootstrap bands need from one fit (O(N))."""

    w: np.ndarray  # summed weights of the distinct sites
    y: np.ndarray  # their weight-averaged targets (n, t)
    n_samples: int  # samples with positive weight, duplicates included
    pure_error: np.ndarray  # pure-error sum of squares of the duplicates (t,)
    rho_n: float  # rho in normalized units


def _uq_data(inp, rho_n):
    if inp.trivial:  # distinct points, unit weights: no pure error (exactly 0)
        r0, n_samples = np.zeros(inp.y.shape[1]), inp.X.shape[0]
    else:
        r0, n_samples = pure_error(inp.group_of, inp.w, inp.y, inp.centers.shape[0])
    return _UQData(inp.w_centers, inp.y_centers, n_samples, r0, float(rho_n))


def _n_targets(est):
    """Output columns of the fitted ``est`` (``None``: 1-D output), for :func:`_dask.predict`."""
    return None if est._y_1d else est._coef_n.shape[1]


def _is_rank_reduced(est):
    """``partial_fit`` exists only on the rank-reduced path."""
    if est.n_basis is None and est.centers is None:
        raise AttributeError(
            "partial_fit needs the rank-reduced path: set n_basis or centers "
            "(the exact spline has one basis function per point)."
        )
    return True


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

    This is the minimizer of ``sum_i w_i (y_i - s(x_i))^2 + rho * J(s)``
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
    n_basis : int or None, default=None
        ``None``: the exact spline (one basis function per distinct point).
        An int ``k``: the rank-reduced thin plate spline with ``k`` basis
        functions (the polynomial included), fitted to all points by
        penalised least squares in streamed chunks: Wood's (2003)
        eigen-truncated basis on space-filling centers chosen from the data
        (``2 k`` candidates, at least ``min(4 k, 200)``, at most 2000). More than the number of
        distinct points is clipped to it with a warning. Then ``fit``
        also accepts ``dask.array`` inputs (each chunk's factor is computed
        on a worker) and ``predict`` of a dask array returns one. See
        :ref:`large_n`.
    centers : array-like of shape (n_centers, n_features), default=None
        Fix the centers of the rank-reduced basis; ``n_basis`` then
        defaults to their number, and a smaller ``n_basis`` truncates the
        basis on them.
    random_state : int, RandomState instance or None, default=None
        Seeds the choice of centers (rank-reduced path only).
    discretize : int, "auto" or None, default=None
        Rank-reduced path only (as mgcv's ``bam(discrete=TRUE)``). ``None``:
        every row enters the design. An int ``b``: the points are binned on
        a grid of square cells, ``b`` along the widest axis of the points
        with positive weight, and every point is replaced by its cell's
        site, the weighted centroid of the cell's points; the fit equals
        the rank-reduced fit of those replaced points (centers chosen among
        the sites), computed from per-cell sums, so the design is evaluated
        once per occupied cell. ``"auto"``: ``ceil(12 sqrt(n_basis))``
        bins. Not with ``partial_fit``. See :ref:`large_n`.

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
        Reciprocal condition number of the projected system: the guaranteed
        lower bound ``rho / (tr G + rho)`` when that is at least ``1e-12``,
        otherwise LAPACK's 1-norm estimate; 0 when the system was
        numerically singular (see :ref:`conditioning`).
    n_basis_ : int
        Number of basis functions (the number of distinct points for the
        exact spline).
    effective_dof_ : float
        Trace of the hat matrix (rank-reduced path only).
    k_check_ : dict
        mgcv-style check that ``n_basis`` was large enough (rank-reduced
        path only): ``n_basis``, ``effective_dof``, ``k_index``,
        ``p_value``, ``adequate``; see :ref:`large_n`. Computed on first
        access (its permutations are not part of the fit's time); with
        ``discretize``, on the cells (sites and mean targets).
    n_cells_ : int
        Number of occupied grid cells (only with ``discretize``).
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

    Many points: a rank-reduced spline, the points binned on a 40 x 40 grid
    (the design is evaluated once per occupied cell):

    >>> from skrbf.datasets import make_franke
    >>> X, y = make_franke(20000, noise=0.05, random_state=0)
    >>> binned = ThinPlateSplineRegressor(1e-4, n_basis=60, discretize=40, random_state=0)
    >>> binned.fit(X, y).n_cells_
    1600
    >>> bool(np.sqrt(np.mean((binned.predict(X) - y) ** 2)) < 0.06)  # about the noise
    True
    """

    _parameter_constraints: dict = {
        "rho": [NumberInterval(Real, 0, None, closed="left")],
        "degree": [NumberInterval(Integral, 1, 2, closed="both")],
        "n_basis": [None, NumberInterval(Integral, 1, None, closed="left")],
        "centers": [None, "array-like"],
        "random_state": ["random_state"],
        "discretize": [
            None,
            StrOptions({"auto"}),
            NumberInterval(Integral, 1, None, closed="left"),
        ],
    }

    def __init__(
        self, rho=0.0, *, degree=1, n_basis=None, centers=None, random_state=None,
        discretize=None,
    ):  # fmt: skip
        self.rho = rho
        self.degree = degree
        self.n_basis = n_basis
        self.centers = centers
        self.random_state = random_state
        self.discretize = discretize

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
        from ._lowrank_fit import check_discretize, is_rank_reduced

        self.__dict__.pop("_stream", None)  # partial_fit starts afresh after fit
        check_discretize(self.discretize, self.n_basis, self.centers)
        if _dask.any_dask(X, y, sample_weight):  # issue 9: the factor on the workers
            prob, y_1d = _dask.lowrank_problem(
                self, X, y, sample_weight, degree=self.degree, n_basis=self.n_basis,
                centers=self.centers, random_state=self.random_state,
                discretize=self.discretize,
            )  # fmt: skip
            return self._set_lowrank(
                prob, float(rho_to_normalized(self.rho, prob.norm.scale)), y_1d
            )
        if is_rank_reduced(self):
            return self._fit_lowrank(X, y, sample_weight)
        inp = prepare_fit_input(self, X, y, sample_weight)
        fitted = self._fit_centers(inp.centers, inp.y_centers, inp.w_centers)
        uq = _uq_data(inp, float(rho_to_normalized(self.rho, fitted.scale, clip=False)))
        # Every fitted attribute is assigned here, after all computation:
        # a failed refit leaves no mixture of old and new state.
        self._set_fitted(fitted, inp.y_1d)
        self._uq = uq
        self.__dict__.pop("_posterior_cache", None)  # built on first use (issue 14)
        self.n_basis_ = fitted.centers.shape[0]
        for name in ("effective_dof_", "_k_check", "n_cells_"):
            self.__dict__.pop(name, None)
        return self

    def _fit_lowrank(self, X, y, sample_weight):
        """The rank-reduced path (``n_basis`` or ``centers`` given)."""
        from ._lowrank_fit import prepare_binned, prepare_lowrank, validate_lowrank_input

        X, y2, w, y_1d = validate_lowrank_input(self, X, y, sample_weight)
        if self.discretize is not None:
            prob = prepare_binned(
                X, y2, w, degree=self.degree, n_basis=self.n_basis, centers=self.centers,
                random_state=self.random_state, discretize=self.discretize,
            )  # fmt: skip
        else:
            prob = prepare_lowrank(
                X, y2, w, degree=self.degree, n_basis=self.n_basis, centers=self.centers,
                random_state=self.random_state,
            )  # fmt: skip
        return self._set_lowrank(prob, float(rho_to_normalized(self.rho, prob.norm.scale)), y_1d)

    @available_if(_is_rank_reduced)
    def partial_fit(self, X, y, sample_weight=None):
        """Fold a batch of data into the rank-reduced fit (fixed basis).

        For data that do not fit in memory: each call streams one batch
        into the ``k x k`` data factor and refits at ``rho``, so after the
        last batch the model equals ``fit`` on all batches with the same
        centers (to rounding). The first call fixes the basis: ``centers``
        when given, otherwise ``n_basis`` centers chosen from the first
        batch (make it representative); its normalization is kept. Needs
        ``n_basis`` or ``centers``. ``k_check_`` reads the last batch.
        ``rho`` may change between batches (each call refits at the current
        ``rho``); the parameters the stream is built with (``degree``,
        ``n_basis``, ``centers``, ``discretize``, ``random_state``) may not:
        changing one is a ``ValueError`` naming it. Calling :meth:`fit`
        discards the stream, and a ``partial_fit`` after ``fit`` starts a
        new stream with the next batch (the data given to ``fit`` are not
        part of it).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            One batch of training points.
        y : array-like of shape (n_samples,) or (n_samples, n_targets)
            Their targets (the same number of targets in every batch).
        sample_weight : array-like of shape (n_samples,), default=None
            Non-negative weights of the batch.

        Returns
        -------
        self : ThinPlateSplineRegressor
            The estimator, fitted to every batch so far.

        Raises
        ------
        ValueError
            For bad input (as :meth:`fit`), a batch whose features or
            targets differ from the first batch's, ``discretize``, or a
            parameter of the stream changed since its first batch.
        """
        from ._lowrank_fit import (
            DISCRETIZE_STREAM,
            check_stream_params,
            prepare_lowrank,
            stream_params,
            stream_update,
            validate_lowrank_input,
        )

        prob = self.__dict__.get("_stream")
        first = prob is None
        if first:
            self._validate_params()
        else:
            check_stream_params(self, self._stream_params)
        if self.discretize is not None:
            raise ValueError(DISCRETIZE_STREAM.format(discretize=self.discretize))
        X, y2, w, y_1d = validate_lowrank_input(self, X, y, sample_weight, reset=first)
        if not first and (y2.shape[1] != prob.factor.f.shape[1] or y_1d != self._y_1d):
            raise ValueError(
                f"y has {y2.shape[1]} target(s) but earlier batches had "
                f"{prob.factor.f.shape[1]}; every batch needs the same targets."
            )
        if first:
            prob = prepare_lowrank(
                X, y2, w, degree=self.degree, n_basis=self.n_basis, centers=self.centers,
                random_state=self.random_state,
            )  # fmt: skip
        else:
            prob = stream_update(prob, X, y2, w)
        rho_n = float(rho_to_normalized(self.rho, prob.norm.scale))
        self._set_lowrank(prob, rho_n, y_1d, stacklevel=4)
        self._stream = prob._replace(source=None)  # keep the factor, not the batch
        if first:
            self._stream_params = stream_params(self)
        return self

    def _set_lowrank(self, prob, rho_n, y_1d, *, stacklevel=5):
        """Assign the rank-reduced fit of ``prob`` at ``rho_n`` (normalized units).

        Also used by ThinPlateSplineCV for its ``best_estimator_``, from the
        problem it has already factored (no second pass over the data).
        """
        from ._lowrank_fit import fit_at_rho, prepare_k_check, warn_conditioning

        res = fit_at_rho(prob, rho_n)
        warn_conditioning(res["rcond"], self.rho, stacklevel=stacklevel)
        # the k-check's rows now, its permutations on first use of k_check_
        check = prepare_k_check(prob, res["path"], 0, self.random_state)
        fitted = _Fitted(**{f: res[f] for f in _Fitted._fields})
        self._set_fitted(fitted, y_1d)
        self.n_basis_ = prob.n_basis
        if prob.cells is not None:
            self.n_cells_ = prob.cells.n_cells
        else:
            self.__dict__.pop("n_cells_", None)
        self.effective_dof_ = res["effective_dof"]
        self._k_check = check
        self._uq = lowrank_posterior(prob.basis, prob.pencil, rho_n)  # O(k^2)
        self.__dict__.pop("_posterior_cache", None)
        return self

    def _fit_centers(self, Xu, yu, wu):
        """Fit on validated, distinct points with 2-D targets; returns a _Fitted."""
        norm = normalize(Xu)
        Xn = norm.apply(Xu)
        powers = polynomial_powers(Xn.shape[1], self.degree)
        P = polynomial_matrix(Xn, powers) if Xn.shape[0] >= powers.shape[0] else None
        check_unisolvent(Xn, self.degree, P=P)
        n = Xn.shape[0]
        check_memory(
            dense_fit_bytes(n, yu.shape[1], powers.shape[0]),
            what=f"The exact thin plate spline fit on {n} distinct points",
            hint="use n_basis=k (rank-reduced spline) or fewer points",
        )
        scale = np.float64(norm.scale)
        rho_n = float(rho_to_normalized(self.rho, scale, clip=False))
        fit = fit_tps(Xn, yu, wu, rho_n, powers, P=P)
        if fit.rcond < RCOND_WARN:
            warnings.warn(
                conditioning_message(fit.rcond, self.rho), ConditioningWarning, stacklevel=3
            )
        rbf, poly = coefficients_in_original_units(fit, Xn, norm, powers)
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

    def __getstate__(self):
        state = super().__getstate__()
        # The O(N^2) posterior factor is rebuilt on first use after unpickling.
        state.pop("_posterior_cache", None)
        return state

    @property
    def k_check_(self):
        """mgcv-style check that ``n_basis`` was large enough (rank-reduced path only).

        Computed on first access from what the fit kept (the check's rows
        and the generator's state after drawing them), so it costs the fit
        nothing unless read; the same dict on every access.
        """
        check = self.__dict__.get("_k_check")
        if check is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute 'k_check_'")
        return check.result()

    def _shape_out(self, out):
        return out[..., 0] if self._y_1d else out

    def _normalized_queries(self, X, return_radius=False):
        """Validated queries in normalized coordinates.

        Raises ValueError for query points farther than MAX_QUERY_RADIUS
        training spans from the centroid (the kernel overflows there).
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        with np.errstate(over="ignore", invalid="ignore"):
            Xn = (X - self.shift_) / self.scale_
            # largest coordinate offset, in training spans (no overflow of squares)
            radius = np.abs(Xn).max(axis=1) if Xn.size else np.zeros(X.shape[0])
        far = ~(radius <= MAX_QUERY_RADIUS)
        if np.any(far):
            self._raise_unrepresentable(radius, far)
        return (Xn, radius) if return_radius else Xn

    def _posterior(self):
        """The cached posterior factor and noise estimate (``None`` at rho = 0)."""
        post = self.__dict__.get("_posterior_cache")
        if post is None:
            uq = self._uq
            factor = sigma = None
            if isinstance(uq, LowRankPosterior):
                factor, sigma = uq, uq.sigma
            elif uq.rho_n > 0:
                factor = posterior_factor(self._centers_n, uq.w, uq.rho_n, self.poly_powers_)
                try:
                    sigma = noise_std(
                        self._coef_n,
                        uq.w,
                        uq.rho_n,
                        factor.trace_hat,
                        n_samples=uq.n_samples,
                        pure_error=uq.pure_error,
                    )
                except ValueError:
                    sigma = None
            post = (factor, sigma)
            self._posterior_cache = post
        return post

    @property
    def noise_std_(self):
        """Estimated noise standard deviation ``sqrt(RSS_w / (N - tr H))``.

        ``RSS_w`` is the weighted residual sum of squares over all samples
        (the pure error of duplicates included), ``N`` the number of samples
        with positive weight and ``H`` the hat matrix; with weights it
        estimates ``sigma`` in ``var(e_i) = sigma^2 / w_i``. Computed on first
        access and cached (it needs ``tr H``, an ``O(N^3)`` factorization
        that ``fit`` does not make). NaN at ``rho = 0``, where the spline
        interpolates and no estimate exists. A float for 1-D ``y``, an array
        of shape ``(n_targets,)`` otherwise.
        """
        check_is_fitted(self)
        sigma = self._posterior()[1]
        if sigma is None:
            sigma = np.full(self._coef_n.shape[1], np.nan)
        return float(sigma[0]) if self._y_1d else sigma.copy()

    def _sigma(self, noise_std):
        """Noise std per target: the user's ``noise_std`` or the estimate."""
        if noise_std is not None:
            return check_noise_std(noise_std, self._coef_n.shape[1])
        sigma = self._posterior()[1]
        if sigma is None:
            raise ValueError(NO_POSTERIOR_AT_RHO_ZERO)
        return sigma

    def _std_normalized(self, Xn, noise_std):
        sigma = self._sigma(noise_std)
        factor = self._posterior()[0]
        if factor is None:
            raise ValueError(NO_POSTERIOR_AT_RHO_ZERO)
        var = posterior_variance(factor, Xn, chunk_bytes=DEFAULT_CHUNK_BYTES)
        return np.sqrt(var)[:, None] * sigma[None, :], sigma

    def predict(self, X, return_std=False, noise_std=None):
        """Evaluate the fitted spline, optionally with its posterior std.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points. Evaluated in chunks of bounded memory (about
            32 MB of scratch per thread), threaded over the cores.
        return_std : bool, default=False
            Also return the posterior standard deviation of the fitted
            *surface* ``s(x)`` under the Bayesian reading of the smoothing
            spline (Wahba 1983), with ``rho`` treated as fixed. It does not
            include the noise of a new observation: see
            :meth:`predict_interval` with ``kind="prediction"``.
        noise_std : float or array-like of shape (n_targets,), default=None
            Noise standard deviation (of an observation of unit weight) to
            use instead of the estimate :attr:`noise_std_`; only read with
            ``return_std=True``.

        Returns
        -------
        y_pred : ndarray of shape (n_queries,) or (n_queries, n_targets)
            Predictions, 1-D when ``y`` was 1-D in ``fit``.
        y_std : ndarray of the same shape, only with ``return_std=True``
            The first call builds and caches an ``O(N^3)`` factor of the
            fit (not pickled); then each chunk of queries costs one kernel
            block and one triangular solve.

        Raises
        ------
        ValueError
            With ``return_std=True`` when ``rho = 0`` (no posterior variance
            exists).
        """
        if _dask.is_dask_array(X):  # issue 9: a dask array of the same row chunks
            return _dask.predict(self, X, _n_targets, return_std=return_std, noise_std=noise_std)
        Xn, radius = self._normalized_queries(X, return_radius=True)
        out = evaluate_tps(
            Xn,
            self._centers_n,
            self._coef_n,
            self._poly_coef_n,
            self.poly_powers_,
            chunk_bytes=DEFAULT_CHUNK_BYTES,
        )
        bad = ~np.isfinite(out).all(axis=1)
        if np.any(bad):
            self._raise_unrepresentable(radius, bad)
        if not return_std:
            return self._shape_out(out)
        std, _ = self._std_normalized(Xn, noise_std)
        return self._shape_out(out), self._shape_out(std)

    def predict_interval(
        self,
        X,
        *,
        kind="confidence",
        coverage=0.95,
        noise_std=None,
        n_bootstraps=200,
        random_state=None,
    ):
        """Pointwise intervals for the surface or for a new observation.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points, in the units of the training ``X``.
        kind : {"confidence", "prediction", "bootstrap"}, default="confidence"
            ``"confidence"``: Bayesian credible interval for the surface
            ``s(x)``, ``y_pred -+ z std`` with ``std`` from
            ``predict(X, return_std=True)``. ``"prediction"``: interval for a
            new observation of unit weight at ``x``,
            ``y_pred -+ z sqrt(std^2 + sigma^2)``. ``"bootstrap"``:
            percentile interval of ``n_bootstraps`` refits at the fitted
            ``rho`` with the bootstrap multiplicities of the distinct sites
            as weights (an interval for ``s(x)``, like ``"confidence"``).
        coverage : float, default=0.95
            Nominal pointwise coverage, in (0, 1).
        noise_std : float or array-like of shape (n_targets,), default=None
            Noise standard deviation to use instead of :attr:`noise_std_`
            (``"confidence"`` and ``"prediction"`` only).
        n_bootstraps : int, default=200
            Number of refits for ``kind="bootstrap"``.
        random_state : int, RandomState instance or None, default=None
            Draws of ``kind="bootstrap"``.

        Returns
        -------
        lower, upper : ndarrays of shape (n_queries,) or (n_queries, n_targets)
        """
        coverage = check_interval(kind, coverage, n_bootstraps)
        Xn = self._normalized_queries(X)
        if kind == "bootstrap":
            if isinstance(self._uq, LowRankPosterior):
                raise NotImplementedError(
                    "kind='bootstrap' refits the exact spline; it is not available for "
                    "the rank-reduced path (n_basis or centers given)."
                )
            counts = bootstrap_counts(
                self._centers_n.shape[0], int(n_bootstraps), check_random_state(random_state)
            )
            uq = self._uq
            preds = bootstrap_predictions(
                self._centers_n, uq.y, uq.w, uq.rho_n, self.poly_powers_, Xn, counts
            )
            lower, upper = percentile_band(preds, coverage)
        else:
            pred = evaluate_tps(
                Xn, self._centers_n, self._coef_n, self._poly_coef_n, self.poly_powers_
            )
            std, sigma = self._std_normalized(Xn, noise_std)
            lower, upper = normal_interval(pred, std, sigma, kind, coverage)
        return self._shape_out(lower), self._shape_out(upper)

    def predict_gradient(self, X):
        """Gradient of the fitted spline, exact (also at the training points).

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points, in the units of the training ``X``.

        Returns
        -------
        ndarray of shape (n_queries, n_features) or (n_queries, n_features, n_targets)
            In the units of ``y`` per unit of ``X``.
        """
        Xn = self._normalized_queries(X)
        g = evaluate_gradient(
            Xn, self._centers_n, self._coef_n, self._poly_coef_n, self.poly_powers_
        )
        return self._shape_out(g / self.scale_)

    def _second_derivatives(self, X, laplacian_only):
        Xn = self._normalized_queries(X)
        out, near = evaluate_hessian(
            Xn,
            self._centers_n,
            self._coef_n,
            self._poly_coef_n,
            self.poly_powers_,
            laplacian_only=laplacian_only,
        )
        if near.any():
            warnings.warn(near_center_message(near.sum(), near.size), UserWarning, stacklevel=3)
        return self._shape_out(out / self.scale_ / self.scale_)

    def predict_hessian(self, X):
        """Hessian of the fitted spline, away from the training points.

        The second derivatives of ``r^2 log r`` are singular (like
        ``log r``) at every center: queries within ``1e-8 * scale_`` of a
        training point get NaN and a ``UserWarning``.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points, in the units of the training ``X``.

        Returns
        -------
        ndarray of shape (n_queries, n_features, n_features) or
            (n_queries, n_features, n_features, n_targets)
        """
        return self._second_derivatives(X, laplacian_only=False)

    def predict_laplacian(self, X):
        """Laplacian (trace of the Hessian) of the fitted spline.

        NaN with a ``UserWarning`` within ``1e-8 * scale_`` of a training
        point, as for :meth:`predict_hessian`.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points, in the units of the training ``X``.

        Returns
        -------
        ndarray of shape (n_queries,) or (n_queries, n_targets)
        """
        return self._second_derivatives(X, laplacian_only=True)

    def _raise_unrepresentable(self, radius, rows):
        i = int(np.flatnonzero(rows)[0])
        more = int(rows.sum()) - 1
        where = "beyond the largest double" if not np.isfinite(radius[i]) else f"{radius[i]:.3g}"
        raise ValueError(
            f"The prediction at query point {i}{f' (and {more} more)' if more else ''} "
            f"cannot be represented: a coordinate lies {where} training spans "
            f"(scale_ = {self.scale_:.3g}) from the training centroid, where the kernel "
            "r^2 log r overflows a double. Predictions are computed for query points "
            f"within {MAX_QUERY_RADIUS:.0e} spans of the centroid."
        )

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.input_tags.sparse = False
        return tags
