"""ThinPlateSplineCV: the whole rho path from one decomposition per fit."""

import warnings
from functools import partial
from numbers import Integral

import numpy as np
from scipy.optimize import minimize_scalar
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import HasMethods, StrOptions
from sklearn.utils.metaestimators import available_if
from sklearn.utils.validation import check_is_fitted

from ._core._bootstrap import check_splits, draw_bootstrap, positive_splits, warn_never_out_of_bag
from ._core._criteria import effective_dof, noise_variance, pure_error, weighted_rss
from ._core._fit import check_target_magnitude, unrepresentable_grid_error
from ._core._path import polynomial_accept
from ._core._rho_cv import (
    CRITERIA,
    DEFAULT_N_RHOS,
    RhoPath,
    best_index,
    criterion_names,
    one_se_index,
    rank_errors,
)
from ._core._spacing import mean_nn_distance
from ._core._tolerances import RCOND_WARN
from ._dask import any_dask
from ._input import (
    LOSS_CONSTRAINT,
    NumberInterval,
    check_rhos,
    check_sample_weight,
    prepare_fit_input,
)
from ._lowrank_fit import check_discretize, is_rank_reduced
from ._tps import ThinPlateSplineRegressor, conditioning_message
from .exceptions import ConditioningWarning

__all__ = ["ThinPlateSplineCV", "h_rho_grid"]

#: ``criterion=`` values: every criterion of the core table that may choose rho.
CV_CRITERIA = criterion_names()
#: Why a fit on dask arrays refuses the bootstrap criteria.
DASK_BOOTSTRAP = (
    "criterion={criterion!r} refits every bootstrap set, which a fit on dask arrays "
    "does not do (the rows stay on the workers; only the k x k data factor and "
    "per-chunk sums come to this process). Use criterion='loo', 'gcv' or 'reml', "
    "or fit in-memory arrays."
)


def h_rho_grid(X, multipliers=(0.0, 0.05, 0.1, 0.5, 1.0, 5.0)):
    """The paper's rho grid, guided by the mean nearest-neighbor distance h.

    Liew, Ramli & Majid (2016, Sect. 3) choose rho "before and after" ``h``,
    the mean distance from each point to its nearest other point: for
    ``h = 0.1`` they list ``0, 0.005, 0.01, 0.05, ..., 0.5``. This returns
    ``multipliers * h``.

    Note that rho has units of length squared (scaling ``X`` by ``c``
    scales the equivalent rho by ``c**2``) while ``h`` is a length, so this
    grid is not scale-free; :class:`ThinPlateSplineCV`'s default grid is.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        The points (at least 2).
    multipliers : sequence of float, default=(0, 0.05, 0.1, 0.5, 1, 5)
        Multiples of ``h``.

    Returns
    -------
    ndarray
        ``np.asarray(multipliers) * h``.

    Raises
    ------
    ValueError
        For fewer than 2 points or non-finite values.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf import h_rho_grid
    >>> X = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1], [0.1, 0.1]])
    >>> h_rho_grid(X).round(4)  # h = 0.1
    array([0.   , 0.005, 0.01 , 0.05 , 0.1  , 0.5  ])
    """
    from sklearn.utils import check_array

    X = check_array(X, dtype=np.float64, ensure_min_samples=2)
    return np.asarray(multipliers, dtype=float) * mean_nn_distance(X)


def refit_available(attr, manual):
    """``available_if`` check: ``attr`` needs ``refit=True`` (as in ``GridSearchCV``).

    ``manual`` says how to refit by hand (for the message).
    """

    def check(search):
        if not search.refit:
            raise AttributeError(
                f"This {type(search).__name__} instance was initialized with "
                f"`refit=False`. {attr} is available only after refitting on the best "
                f"parameters. You can refit an estimator manually: {manual}."
            )
        return True

    return check


def _has_fixed_basis(search):
    """``available_if`` check: ``partial_fit`` exists only on the rank-reduced path."""
    if search.n_basis is None and search.centers is None:
        raise AttributeError(
            "partial_fit needs the rank-reduced path: set n_basis or centers "
            "(the exact spline has one basis function per point)."
        )
    return True


class ThinPlateSplineCV(RegressorMixin, BaseEstimator):
    """Thin plate spline smoothing with rho chosen over a whole path.

    One kernel matrix of all points; per fit (all data, and each bootstrap
    set, which uses a slice of it) one eigendecomposition of the projected
    kernel matrix serves every rho, so a path of ``R`` rhos on ``B``
    bootstrap sets costs ``B + 1`` decompositions and matrix-vector work,
    not ``R * (B + 1)`` solves. Small bootstrap sets are stacked and
    decomposed in batches. Every criterion is computed from the same
    decompositions:

    - ``"bootstrap_loo"``: the paper's Eq. 7 (Efron's ``Err(1)``);
    - ``"632"`` and ``"632plus"``: Efron & Tibshirani's (1997) estimators;
    - ``"split_mean"``: the mean of per-split errors (what ``GridSearchCV``
      reports);
    - ``"loo"``: exact leave-one-out in closed form (Rippa's rule,
      ``e_i = mu_i / (sum_k U_ik^2 / (ev_k + rho))``; no refits). When
      ``X`` has exact duplicate rows, a distinct location is left out with
      all its copies (leaving out one copy would leave its twin behind to
      predict it);
    - ``"gcv"``: generalized cross-validation (Craven & Wahba),
      ``n ||(I - H) y||^2 / trace(I - H)^2``;
    - ``"reml"``: the negative restricted log-likelihood of the mixed-model
      form of the spline (Wahba 1985; Wood 2011), the noise variance
      profiled out per target (mean over targets); finite at ``rho = 0`` on
      distinct sites, and with merged duplicates their pure error enters
      (see :mod:`skrbf._core._criteria`; it equals fields'
      ``Tps(method="REML")`` profile likelihood with ``rho = 8 pi lambda``).

    The training error (Eq. 6) is always reported. The bootstrap criteria
    need the bootstrap fits; ``"loo"``, ``"gcv"`` and ``"reml"`` do not pay for them,
    and then the bootstrap columns of ``cv_results_`` are NaN and
    ``bootstrap_computed_`` is False.

    Read more in the :ref:`User Guide <bootstrap>`.

    Parameters
    ----------
    rhos : array-like of float, int or None, default=None
        The smoothing parameters to try (``>= 0``). ``None`` or an int
        ``R`` gives a data-driven grid of 30 (or ``R``) values: 0, then
        log-spaced from a tenth of the smallest eigenvalue of the projected
        kernel matrix (near interpolation) to 100 times the largest (near
        the least-squares polynomial), so it is scale-free: scaling ``X`` by
        ``c`` scales the grid by ``c**2`` and gives the same chosen fit.
        See :func:`h_rho_grid` for the paper's h-based grid.
    degree : {1, 2}, default=1
        Degree of the polynomial part.
    criterion : {"bootstrap_loo", "632", "632plus", "split_mean", "loo", \
            "gcv", "reml"}, default="bootstrap_loo"
        The error that chooses rho. Which ones choose well (and why
        ``"632"`` and ``"632plus"`` are estimates of the prediction error,
        not choosers) is measured in the :ref:`selection` user guide.
    n_bootstraps : int, default=50
        Number of bootstrap sets when ``cv`` is None.
    cv : splitter or iterable, default=None
        Bootstrap splits. ``None`` draws ``n_bootstraps`` sets exactly as
        ``BootstrapLOOSplitter(n_bootstraps, random_state=random_state,
        polynomial_degree=degree)`` does: a set whose distinct points cannot
        determine the polynomial part (possible for small ``N``, above all
        with ``degree=2``) is drawn again, deterministically (see the
        splitter for the probabilities). A
        :class:`~skrbf.model_selection.BootstrapLOOSplitter` (or any
        splitter, or an iterable of ``(train, test)`` pairs) gives the
        splits used; a split whose training set cannot determine the
        polynomial, or whose test set overlaps its training set, is a
        ``ValueError`` naming it.
    loss : {"absolute", "squared"} or callable, default="squared"
        Per-sample loss of every criterion but GCV (which is squared by
        definition). The default is the setting that chose best on average
        in the truth-known benchmark of the :ref:`selection` user guide;
        ``"absolute"`` is the paper's (and
        :class:`~skrbf.model_selection.BootstrapLOOSearchCV`'s) and chose
        better on data with gross outliers there.
    scale_rho_by_size : bool, default=True
        Fit bootstrap set ``b`` with ``rho * n_b / N`` (``n_b`` the number
        of distinct samples drawn for it). Eq. 5's data term is a sum, not a
        mean (the paper's criterion carries a ``1/N`` that Eq. 5 drops), so
        the same rho smooths a 63% bootstrap set more than the full data,
        and plain Eq. 7 favors too small a rho for the full fit. On Franke
        data with known truth the scaled choice is closer to the rho that
        minimizes the true error (measured in the user guide,
        :ref:`rho_size_scaling`), so it is the default. ``False`` reproduces
        the paper exactly. This is why
        :class:`~skrbf.model_selection.BootstrapLOOSearchCV`, which fits
        every clone with the rho it is given, can choose a different rho
        from the same grid and splits; it equals
        ``scale_rho_by_size=False, loss="absolute"``. ``cv_results_["rho_scaled_by_size"]``
        records the setting.
    refine : bool, default=False
        After the grid, minimize the criterion over ``log(rho)`` between the
        best grid point's neighbors among the grid's distinct values in
        increasing order (bounded Brent search; the grid may be given in any
        order). Past the ends of the grid: when the best is the smallest
        positive rho (or ``rho = 0``), down to a thousandth of the smallest
        positive rho; when it is the largest, up to ten times it. The
        refined rho is kept only when its criterion is below the grid's
        best. Needs two distinct rhos (a one-point grid is a
        ``ValueError``), and ``selection="min"``.
    selection : {"min", "1se"}, default="min"
        How rho is read off the criterion curve. ``"min"``: the grid point
        with the smallest criterion. ``"1se"``: the "one standard error
        rule", the largest rho whose criterion is within one standard error
        of the minimum, the standard error that of the mean of the
        per-point terms at the minimum (:attr:`point_errors_` for
        ``"bootstrap_loo"``, the exact leave-one-out losses for ``"loo"``);
        only for those two criteria, and on the rank-reduced path only for
        ``"bootstrap_loo"``. It chooses smoother fits; in the truth-known
        benchmark of the :ref:`selection` user guide it chose *worse* fits
        than ``"min"`` on average, so it is an option, not the default.
    refit : bool, default=True
        Refit a :class:`ThinPlateSplineRegressor` with the chosen rho on all
        data as ``best_estimator_``. With ``False`` there is no ``predict``
        (an ``AttributeError``, as for ``GridSearchCV``).
    n_jobs : int, default=None
        joblib workers over batches of bootstrap sets; ``None`` means 1
        unless in a ``joblib.parallel_config`` context. Inside each batch
        BLAS runs on one thread (threadpoolctl), so workers never
        oversubscribe the cores. Results do not depend on it.
    random_state : int, RandomState instance or None, default=None
        Seeds the bootstrap draws when ``cv`` is None, and the choice of
        centres of the rank-reduced path.
    n_basis : int or None, default=None
        ``None``: the exact spline. An int ``k``: the rank-reduced thin
        plate spline with ``k`` basis functions (see
        :class:`ThinPlateSplineRegressor` and :ref:`large_n`): the data are
        streamed once into a ``k x k`` factor and one decomposition serves
        every rho and criterion (``"gcv"`` and ``"reml"`` in ``O(k)`` per
        rho; exact LOO and the training error from a second pass over the
        rows, NaN with ``"gcv"`` or ``"reml"`` beyond 5,000 samples; the
        bootstrap criteria fit each set's own factor).
        ``best_estimator_`` is built from the same factor, without a refit.
        Then ``fit`` also accepts ``dask.array`` inputs (the factor is
        computed chunk by chunk on the workers; criteria ``"gcv"``,
        ``"reml"`` and ``"loo"``, exact leave-one-out by a second pass over
        the chunks), and ``partial_fit`` streams batches.
    centers : array-like of shape (n_centers, n_features), default=None
        Fixed centres of the rank-reduced basis (``n_basis`` then defaults
        to their number). There may be more of them than samples (as for
        :class:`ThinPlateSplineRegressor`): the directions of the basis that
        the rows do not see are fully penalised, and the criteria are those
        of the fits the regressor makes.
    discretize : int, "auto" or None, default=None
        Bin the points of the rank-reduced fit on a grid and evaluate the
        design once per occupied cell (see
        :class:`ThinPlateSplineRegressor` and :ref:`large_n`): the search
        equals the one on the points replaced by their cells' sites
        (weighted centroids). Criteria ``"gcv"``, ``"reml"`` and, in
        memory, ``"loo"`` (a cell left out with all its points); not the
        bootstrap criteria, nor ``partial_fit``.

    Attributes
    ----------
    rho_ : float
        The chosen smoothing parameter.
    rhos_ : ndarray
        The grid that was searched (original units).
    cv_results_ : dict of ndarray
        One entry per grid rho: ``param_rho``, ``params``,
        ``training_error``, ``bootstrap_loo_error``, ``split_mean_error``,
        ``error_632``, ``error_632plus``, ``relative_overfitting_rate``,
        ``no_information_error``, ``loo_error``, ``gcv`` (NaN at
        ``rho = 0``, where it is undefined), ``reml`` (the negative
        restricted log-likelihood), ``effective_dof``
        (``trace(H)``), ``rho_scaled_by_size`` (whether the bootstrap fits
        used ``rho * n_b / N``) and ``rank_<column>`` for the criteria (NaN
        ranks last).
    best_index_ : int
        Index of the grid rho chosen (before refinement; with
        ``selection="1se"`` the 1-SE choice, not the minimum).
    best_error_ : float
        The criterion at ``rho_``.
    best_score_ : float
        ``-best_error_`` (higher is better).
    best_estimator_ : ThinPlateSplineRegressor
        Refitted with ``rho_`` (when ``refit``) on ``X`` as given (a
        DataFrame keeps its feature names, checked on predict).
    bootstrap_computed_ : bool
        Whether bootstrap fits were made (the bootstrap columns are NaN
        otherwise).
    n_splits_ : int
        Number of bootstrap sets used (0 when none).
    point_errors_ : ndarray of shape (n_samples, n_rhos)
        Mean out-of-bag loss of each point for each rho (when bootstrap
        fits were made); the samples of positive weight only, in their
        order (a zero weight removes the sample).
    effective_dof_ : float
        ``trace(H)`` of the all-data fit at ``rho_`` (as fields reports it).
    noise_std_ : float or ndarray of shape (n_targets,)
        Noise standard deviation estimate at ``rho_``,
        ``sqrt(RSS / (n - effective_dof_))`` (weighted RSS; with merged
        duplicates their pure error included), see :ref:`uncertainty`.
    n_basis_ : int
        Number of basis functions of the rank-reduced path (only then).
    n_cells_ : int
        Number of occupied grid cells (only with ``discretize``).
    n_features_in_ : int
        Number of features seen during fit.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Feature names, when ``X`` has string feature names.

    See Also
    --------
    ThinPlateSplineRegressor : The smoother for a fixed rho.
    skrbf.model_selection.BootstrapLOOSearchCV : Search any estimator.

    Examples
    --------
    >>> from skrbf import ThinPlateSplineCV
    >>> from skrbf.datasets import make_franke
    >>> X, y = make_franke(200, noise=0.05, random_state=0)
    >>> cv = ThinPlateSplineCV(n_bootstraps=20, random_state=0).fit(X, y)
    >>> bool(cv.rho_ > 0)
    True
    >>> cv.cv_results_["bootstrap_loo_error"].shape  # the default grid
    (30,)
    >>> bool(cv.cv_results_["training_error"][0] < 1e-8)  # rho = 0 interpolates
    True
    """

    _parameter_constraints: dict = {
        "rhos": [None, NumberInterval(Integral, 2, None, closed="left"), "array-like"],
        "degree": [NumberInterval(Integral, 1, 2, closed="both")],
        "criterion": [StrOptions(set(CV_CRITERIA))],
        "n_bootstraps": [NumberInterval(Integral, 1, None, closed="left")],
        "cv": [None, HasMethods(["split"]), HasMethods(["__iter__"])],
        "loss": LOSS_CONSTRAINT,
        "scale_rho_by_size": ["boolean"],
        "refine": ["boolean"],
        "selection": [StrOptions({"min", "1se"})],
        "refit": ["boolean"],
        "n_jobs": [Integral, None],
        "random_state": ["random_state"],
        "n_basis": [None, NumberInterval(Integral, 1, None, closed="left")],
        "centers": [None, "array-like"],
        "discretize": [
            None,
            StrOptions({"auto"}),
            NumberInterval(Integral, 1, None, closed="left"),
        ],
    }

    def __init__(
        self,
        rhos=None,
        *,
        degree=1,
        criterion="bootstrap_loo",
        n_bootstraps=50,
        cv=None,
        loss="squared",
        scale_rho_by_size=True,
        refine=False,
        selection="min",
        refit=True,
        n_jobs=None,
        random_state=None,
        n_basis=None,
        centers=None,
        discretize=None,
    ):
        self.rhos = rhos
        self.degree = degree
        self.criterion = criterion
        self.n_bootstraps = n_bootstraps
        self.cv = cv
        self.loss = loss
        self.scale_rho_by_size = scale_rho_by_size
        self.refine = refine
        self.selection = selection
        self.refit = refit
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.n_basis = n_basis
        self.centers = centers
        self.discretize = discretize

    # ------------------------------------------------------------------ fit
    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, sample_weight=None):
        """Evaluate every criterion along the rho path and choose rho.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training points.
        y : array-like of shape (n_samples,) or (n_samples, n_targets)
            Targets.
        sample_weight : array-like of shape (n_samples,), default=None
            Non-negative weights used in every fit (errors are unweighted
            means over points). A zero weight removes the sample, as in
            scikit-learn: it is neither fitted nor scored by any criterion
            (the fit equals the one without it; a given ``cv`` loses it from
            its sets, renumbered among the kept samples).

        Returns
        -------
        self : ThinPlateSplineCV
            The fitted search.

        Raises
        ------
        ValueError
            For bad input (as :class:`ThinPlateSplineRegressor`), a negative
            rho in ``rhos``, or a ``cv`` with an empty test set.
        """
        self.__dict__.pop("_stream", None)  # partial_fit starts afresh after fit
        self.__dict__.pop("_largest_y", None)
        self._check_selection()
        dask = any_dask(X, y, sample_weight)
        check_discretize(self.discretize, self.n_basis, self.centers, self.criterion, dask=dask)
        if dask:
            return self._fit_dask(X, y, sample_weight)
        lowrank = is_rank_reduced(self)
        if lowrank:  # the rank-reduced path (issue 9): same interface
            from ._lowrank_fit import LowRankRhoPath, validate_lowrank_input

            # no merging of duplicates (O(N log N)): the factor does not need it
            Xv, yv, wv, y_1d = validate_lowrank_input(self, X, y, sample_weight)
            positive = wv > 0
            X_all, y_all = Xv, yv
            if not positive.all():  # a zero weight removes the sample
                Xv, yv, wv = Xv[positive], yv[positive], wv[positive]
        else:
            inp = prepare_fit_input(self, X, y, sample_weight)  # zero weights removed
            Xv, yv, wv, y_1d = inp.X, inp.y, inp.w, inp.y_1d
            positive = check_sample_weight(sample_weight, X) > 0  # validated: cheap
            X_all, y_all = X, y
        check_target_magnitude(np.abs(yv).max())
        rhos = self._given_rhos()
        criterion = CRITERIA[self.criterion]
        if lowrank:
            path = LowRankRhoPath(
                Xv, yv, wv, self.degree, n_basis=self.n_basis, centers=self.centers,
                random_state=self.random_state, criterion=self.criterion,
                discretize=self.discretize,
            )  # fmt: skip
        else:
            path = RhoPath(Xv, yv, wv, self.degree, locations=inp.centers, group_of=inp.group_of)
        splits = None
        if criterion.source == "bootstrap":
            if self.cv is None:
                rng = check_random_state(self.random_state)
                accept = polynomial_accept(Xv, self.degree, wv)
                splits = draw_bootstrap(
                    Xv.shape[0], self.n_bootstraps, rng, accept=accept, degree=self.degree
                )
            else:
                splits = positive_splits(check_splits(self.cv, X_all, y_all), positive)
        refit = partial(_refit, self.degree, X=X, y=y, sample_weight=sample_weight)
        return self._search(path, rhos, splits, y_1d, lowrank, refit)

    @available_if(_has_fixed_basis)
    def partial_fit(self, X, y, sample_weight=None):
        """Fold a batch into the rank-reduced fit and choose rho again (fixed basis).

        For data that do not fit in memory. Each call streams one batch
        into the ``k x k`` data factor (the basis is fixed by the first
        call: ``centers`` when given, otherwise ``n_basis`` centres chosen
        from the first batch, whose normalisation is kept), then evaluates
        the one-pass criteria along the rho grid from the factor alone and
        sets every fitted attribute as :meth:`fit` does. After the last
        batch the result equals ``fit`` on all the batches with the same
        centres, to rounding. Needs ``n_basis`` or ``centers``, and
        ``criterion="gcv"`` or ``"reml"``: exact leave-one-out, the training
        error and the bootstrap criteria need the data again, so their
        columns of ``cv_results_`` are NaN (and choosing by them is a
        ``ValueError``). The search's own parameters (``rhos``,
        ``criterion`` among the two, ``loss``, ``refine``) may change between
        batches (each call searches again); the parameters the stream is
        built with (``degree``, ``n_basis``, ``centers``, ``discretize``,
        ``random_state``) may not: changing one is a ``ValueError`` naming
        it. Calling :meth:`fit` discards the stream, and a ``partial_fit``
        after ``fit`` starts a new stream with the next batch (the data
        given to ``fit`` are not part of it).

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
        self : ThinPlateSplineCV
            The search, fitted to every batch so far.

        Raises
        ------
        ValueError
            For a criterion that needs the data again, bad input (as
            :meth:`fit`), a batch whose features or targets differ from
            the first batch's, or a parameter of the stream changed since
            its first batch.

        Examples
        --------
        >>> import numpy as np
        >>> from skrbf import ThinPlateSplineCV
        >>> from skrbf.datasets import make_franke
        >>> X, y = make_franke(3000, noise=0.05, random_state=0)
        >>> cv = ThinPlateSplineCV(criterion="gcv", centers=X[:200], n_basis=60)
        >>> for batch in np.array_split(np.arange(3000), 3):  # e.g. read from disk
        ...     cv = cv.partial_fit(X[batch], y[batch])
        >>> one_shot = ThinPlateSplineCV(criterion="gcv", centers=X[:200], n_basis=60)
        >>> one_shot = one_shot.fit(X, y)
        >>> bool(np.isclose(cv.rho_, one_shot.rho_, rtol=1e-10))
        True
        >>> bool(np.allclose(cv.predict(X[:5]), one_shot.predict(X[:5]), rtol=1e-10))
        True
        >>> bool(np.isnan(cv.cv_results_["loo_error"]).all())  # needs the data again
        True
        """
        from ._lowrank_fit import (
            DISCRETIZE_STREAM,
            LowRankRhoPath,
            check_one_pass,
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
        check_one_pass(self.criterion)
        X, y2, w, y_1d = validate_lowrank_input(self, X, y, sample_weight, reset=first)
        # the largest |y| of every batch so far (rows of positive weight: a zero
        # weight removes the row), as fit on their concatenation checks it
        largest_y = max(0.0 if first else self._largest_y, float(np.abs(y2[w > 0]).max(initial=0)))
        check_target_magnitude(largest_y)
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
        path = LowRankRhoPath.streamed(
            prob, self.degree, n_basis=self.n_basis, centers=self.centers,
            random_state=self.random_state, criterion=self.criterion,
        )  # fmt: skip
        self._search(path, self._given_rhos(), None, y_1d, True, None, stacklevel=3)
        self._stream = prob._replace(source=None)  # keep the factor, not the batch
        if first:
            self._stream_params = stream_params(self)
        self._y_1d = y_1d
        self._largest_y = largest_y
        return self

    def _fit_dask(self, X, y, sample_weight):
        """``fit`` on dask arrays: the rank-reduced factor computed on the workers."""
        from ._dask import lowrank_problem
        from ._lowrank_fit import ONE_PASS_CRITERIA, ROW_PASS_MAX, LowRankRhoPath

        if CRITERIA[self.criterion].source == "bootstrap":
            raise ValueError(DASK_BOOTSTRAP.format(criterion=self.criterion))
        # the second pass over the chunks when the criterion needs it, or for
        # as few samples as in memory (the same cv_results_ columns)
        rows = self.criterion not in ONE_PASS_CRITERIA or np.shape(X)[0] <= ROW_PASS_MAX
        rows = rows and self.discretize is None  # the rows of a discretized fit are cells
        prob, y_1d, *row_pass = lowrank_problem(
            self, X, y, sample_weight, degree=self.degree, n_basis=self.n_basis,
            centers=self.centers, random_state=self.random_state, rows=rows,
            discretize=self.discretize, check_target=True,
        )  # fmt: skip
        path = LowRankRhoPath.streamed(
            prob, self.degree, n_basis=self.n_basis, centers=self.centers,
            random_state=self.random_state, criterion=self.criterion,
            row_pass=row_pass[0] if row_pass else None, discretize=self.discretize,
        )  # fmt: skip
        return self._search(path, self._given_rhos(), None, y_1d, True, None, stacklevel=5)

    def _check_selection(self):
        """``ValueError`` for a ``selection`` the criterion cannot serve (before any work).

        Also for ``refine=True`` on a given grid without two distinct rhos.
        """
        rhos = self._given_rhos()
        if self.refine and rhos is not None and np.unique(rhos).size < 2:
            raise ValueError(REFINE_ONE_POINT.format(n=np.unique(rhos).size))
        if self.selection == "min":
            return
        if self.criterion not in ("bootstrap_loo", "loo"):
            raise ValueError(
                f"selection='1se' needs a criterion with per-point terms "
                f"('bootstrap_loo' or 'loo'), got criterion={self.criterion!r}."
            )
        if self.refine:
            raise ValueError("refine=True needs selection='min' (it refines the minimum).")
        if self.criterion == "loo" and is_rank_reduced(self):
            raise ValueError(
                "selection='1se' with criterion='loo' needs the per-point leave-one-out "
                "losses, which the rank-reduced path does not hold (it streams their "
                "sums); use selection='min' or criterion='bootstrap_loo'."
            )

    def _point_terms(self, res):
        """The per-point terms of the criterion (for the 1-SE rule)."""
        return res.point_errors if self.criterion == "bootstrap_loo" else res.loo_point_errors

    def _given_rhos(self):
        """``rhos`` validated, or ``None`` for the default grid."""
        rhos = self.rhos
        return None if rhos is None or isinstance(rhos, Integral) else check_rhos(rhos)

    def _search(self, path, rhos, splits, y_1d, lowrank, refit, *, stacklevel=4):
        """Evaluate ``path`` along ``rhos``, choose rho and assign the fitted state.

        ``refit(rho, warned_rho)`` fits the exact ``best_estimator_``; the
        rank-reduced one is built from ``path``'s factor.
        """
        criterion = CRITERIA[self.criterion]
        if rhos is None:
            rhos = path.default_grid(DEFAULT_N_RHOS if self.rhos is None else int(self.rhos))
            inner = rhos[1:]
            if not np.any(np.isfinite(inner) & (inner > 0)):  # all inf, or all 0
                raise unrepresentable_grid_error(path.scale)
        evaluate = partial(
            path.evaluate,
            loss=self.loss,
            splits=splits,
            size_scaling=self.scale_rho_by_size,
            n_jobs=self.n_jobs,
        )
        res = evaluate(rhos)
        warned_rho = warn_ill_conditioned(res, stacklevel=stacklevel)
        if res.oob is not None:
            warn_never_out_of_bag(res.oob.counts, stacklevel=stacklevel)
        values = res.errors[criterion.column]
        if self.selection == "1se":
            best_index_ = one_se_index(values, self._point_terms(res), rhos, self.criterion)
        else:
            best_index_ = best_index(values, self.criterion)
        rho, best = float(rhos[best_index_]), float(values[best_index_])
        if self.refine:
            rho, best = _refine(evaluate, rhos, best_index_, criterion.column, rho, best)
        results = dict(res.errors)
        results["effective_dof"] = res.effective_dof
        results["param_rho"] = np.ma.MaskedArray(rhos.astype(object), mask=False)
        results["params"] = [{"rho": float(r)} for r in rhos]
        results["rho_scaled_by_size"] = np.full(rhos.size, res.size_scaled)
        for c in CRITERIA.values():
            results[f"rank_{c.column}"] = rank_errors(results[c.column])
        effective_dof, noise_std = _dof_and_noise(path, rho)
        best_estimator = None
        if self.refit and lowrank:
            best_estimator = path.refit(rho, self, y_1d)
        elif self.refit:
            # the caller's X (a DataFrame keeps its feature names in the refit)
            best_estimator = refit(rho=rho, warned_rho=warned_rho)

        self.rhos_ = rhos
        self.rho_ = rho
        self.best_index_ = best_index_
        self.best_error_ = best
        self.best_score_ = -best
        self.cv_results_ = results
        self.bootstrap_computed_ = res.oob is not None
        self.n_splits_ = res.n_splits
        self.effective_dof_ = effective_dof
        if noise_std is not None and y_1d:
            noise_std = float(noise_std[0])
        _set_or_clear(self, "point_errors_", res.point_errors)
        _set_or_clear(self, "best_estimator_", best_estimator)
        _set_or_clear(self, "n_basis_", path.prob.n_basis if lowrank else None)
        cells = path.prob.cells if lowrank else None
        _set_or_clear(self, "n_cells_", None if cells is None else cells.n_cells)
        _set_or_clear(self, "noise_std_", noise_std)
        return self

    # -------------------------------------------------------------- predict
    @available_if(refit_available("predict", "ThinPlateSplineRegressor(rho=cv.rho_)"))
    def predict(self, X, return_std=False, noise_std=None):
        """Predict with the refitted spline, optionally with its posterior std.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points.
        return_std : bool, default=False
            Also return the posterior standard deviation of the fitted
            surface at the chosen ``rho_`` (treated as fixed); see
            :meth:`ThinPlateSplineRegressor.predict`.
        noise_std : float or array-like of shape (n_targets,), default=None
            Noise standard deviation to use instead of the estimate
            ``best_estimator_.noise_std_``.

        Returns
        -------
        y_pred : ndarray of shape (n_queries,) or (n_queries, n_targets)
            ``best_estimator_.predict(X)``.
        y_std : ndarray of the same shape, only with ``return_std=True``

        Raises
        ------
        AttributeError
            With ``refit=False`` (as ``GridSearchCV``), before or after fit.
        sklearn.exceptions.NotFittedError
            Before fit.
        """
        check_is_fitted(self, "best_estimator_")
        if not return_std:
            return self.best_estimator_.predict(X)
        return self.best_estimator_.predict(X, return_std=True, noise_std=noise_std)

    @available_if(refit_available("predict_interval", "ThinPlateSplineRegressor(rho=cv.rho_)"))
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
        """Pointwise intervals of the refitted spline at the chosen ``rho_``.

        ``best_estimator_.predict_interval``: see
        :meth:`ThinPlateSplineRegressor.predict_interval` for ``kind``
        (``"confidence"``, ``"prediction"`` or ``"bootstrap"``: refits at
        ``rho_`` with bootstrap multiplicities as weights) and the other
        parameters.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points.
        kind : {"confidence", "prediction", "bootstrap"}, default="confidence"
            The interval (see :meth:`ThinPlateSplineRegressor.predict_interval`).
        coverage : float, default=0.95
            Nominal coverage.
        noise_std : float or array-like of shape (n_targets,), default=None
            Noise standard deviation instead of the estimate.
        n_bootstraps : int, default=200
            Bootstrap refits for ``kind="bootstrap"``.
        random_state : int, RandomState instance or None, default=None
            Seeds those refits.

        Returns
        -------
        lower, upper : ndarrays of shape (n_queries,) or (n_queries, n_targets)
        """
        check_is_fitted(self, "best_estimator_")
        return self.best_estimator_.predict_interval(
            X,
            kind=kind,
            coverage=coverage,
            noise_std=noise_std,
            n_bootstraps=n_bootstraps,
            random_state=random_state,
        )

    @available_if(refit_available("predict_gradient", "ThinPlateSplineRegressor(rho=cv.rho_)"))
    def predict_gradient(self, X):
        """Exact gradient of the refitted spline: ``best_estimator_.predict_gradient(X)``.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points.

        Returns
        -------
        ndarray of shape (n_queries, n_features) or (n_queries, n_features, n_targets)
        """
        check_is_fitted(self, "best_estimator_")
        return self.best_estimator_.predict_gradient(X)

    @available_if(refit_available("predict_hessian", "ThinPlateSplineRegressor(rho=cv.rho_)"))
    def predict_hessian(self, X):
        """Hessian of the refitted spline: ``best_estimator_.predict_hessian(X)``.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points.

        Returns
        -------
        ndarray of shape (n_queries, n_features, n_features) or
            (n_queries, n_features, n_features, n_targets)
        """
        check_is_fitted(self, "best_estimator_")
        return self.best_estimator_.predict_hessian(X)

    @available_if(refit_available("predict_laplacian", "ThinPlateSplineRegressor(rho=cv.rho_)"))
    def predict_laplacian(self, X):
        """Laplacian of the refitted spline: ``best_estimator_.predict_laplacian(X)``.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points.

        Returns
        -------
        ndarray of shape (n_queries,) or (n_queries, n_targets)
        """
        check_is_fitted(self, "best_estimator_")
        return self.best_estimator_.predict_laplacian(X)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.input_tags.sparse = False
        return tags


def _dof_and_noise(path, rho):
    """``trace(H)`` and the noise std per target of the all-data fit at ``rho``.

    From the spectral form of :mod:`skrbf._core._criteria`: the exact path's
    eigendecomposition (plus the pure error of merged duplicates), or the
    rank-reduced path's pencil (whose residual outside the span includes it).
    """
    with np.errstate(over="ignore", under="ignore"):
        rho_n = np.array([rho]) / np.float64(path.scale) / path.scale
    rho_n = np.minimum(rho_n, np.finfo(float).max)  # the polynomial limit, finite
    pencil = getattr(getattr(path, "prob", None), "pencil", None)
    if pencil is not None:
        ev, q, m, r0, n = pencil.ev, pencil.q, pencil.n_unpenalised, pencil.r0, pencil.n
    else:
        sp = path.spectral
        data = path.data
        ev, q, m = sp.ev, sp.beta, sp.R.shape[-1]
        r0, n = pure_error(data.group_of, data.w, data.y, data.K.shape[0])
    dof = effective_dof(ev, rho_n, m)
    var = noise_variance(weighted_rss(ev, q, rho_n, r0), n, dof)[0]
    return float(dof[0]), np.sqrt(var)


def _set_or_clear(est, name, value):
    """Set a fitted attribute, or remove a stale one when there is no value."""
    if value is not None:
        setattr(est, name, value)
    elif name in vars(est):
        delattr(est, name)


def warn_ill_conditioned(result, *, stacklevel=2):
    """One :class:`ConditioningWarning` for the ill-conditioned rhos of a path.

    ``result`` is a :class:`~skrbf._core._rho_cv.RhoPathResult`. The
    all-data system at ``rho`` is ill-conditioned when its reciprocal
    condition number is below the regressor's threshold ``RCOND_WARN``; the
    warning names the largest such rho (every smaller one is worse). Returns
    that rho, or ``None`` when the whole grid is well conditioned.
    """
    bad = result.rcond < RCOND_WARN
    if not np.any(bad):
        return None
    j = int(np.flatnonzero(bad)[np.argmax(result.rhos[bad])])
    rho = float(result.rhos[j])
    warnings.warn(
        conditioning_message(float(result.rcond[j]), rho),
        ConditioningWarning,
        stacklevel=stacklevel + 1,
    )
    return rho


def _refit(degree, rho, X, y, sample_weight, warned_rho):
    """``ThinPlateSplineRegressor(rho)`` on all data.

    A :class:`ConditioningWarning` of the refit that the grid already
    reported (``rho <= warned_rho``) is not repeated; every other warning
    passes through.
    """
    est = ThinPlateSplineRegressor(rho=rho, degree=degree)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        est.fit(X, y, sample_weight=sample_weight)
    for w in caught:
        repeated = (
            issubclass(w.category, ConditioningWarning)
            and warned_rho is not None
            and rho <= warned_rho
        )
        if not repeated:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return est


#: How far the refinement searches past the grid's ends (factors of the grid rho).
REFINE_BELOW, REFINE_ABOVE = 1e-3, 10.0


def refine_bounds(rhos, j):
    """The interval ``(lo, hi)`` that ``refine=True`` searches around ``rhos[j]``.

    The neighbours of ``rhos[j]`` among the distinct grid values in
    increasing order (the grid may be given in any order). Below the
    smallest positive value (no positive neighbour below, also when the best
    is ``rho = 0``) the search goes down to ``REFINE_BELOW`` (a thousandth)
    times the smallest positive grid value; above the largest, up to
    ``REFINE_ABOVE`` (ten) times it. Needs two distinct values (a
    ``ValueError`` otherwise).

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf._tps_cv import refine_bounds
    >>> rhos = np.array([1.0, 0.01, 1e-4])
    >>> [float(b) for b in refine_bounds(rhos, 1)]  # 0.01: between 1e-4 and 1
    [0.0001, 1.0]
    >>> [float(b) for b in refine_bounds(rhos, 0)]  # the largest: up to 10x
    [0.01, 10.0]
    >>> [float(b) for b in refine_bounds(np.array([0.0, 0.1, 1.0]), 0)]  # rho = 0
    [0.0001, 0.1]
    """
    grid = np.unique(rhos)  # sorted, distinct
    if grid.size < 2:
        raise ValueError(REFINE_ONE_POINT.format(n=grid.size))
    i = int(np.searchsorted(grid, rhos[j]))
    smallest = float(grid[grid > 0].min())  # two distinct values >= 0: one is positive
    lo = float(grid[i - 1]) if i > 0 and grid[i - 1] > 0 else REFINE_BELOW * smallest
    hi = float(grid[i + 1]) if i + 1 < grid.size else REFINE_ABOVE * float(grid[i])
    return lo, hi


#: ``refine=True`` on a grid without two distinct values.
REFINE_ONE_POINT = (
    "refine=True searches between the best grid rho's neighbours and needs at "
    "least two distinct rhos; got {n}. Give a grid (or rhos=None) or refine=False."
)


def _refine(evaluate, rhos, j, column, rho, best):
    """Bounded Brent search over ``log(rho)`` in :func:`refine_bounds` of ``rhos[j]``.

    The refined rho replaces the grid's only when its criterion is smaller.
    """
    lo, hi = refine_bounds(rhos, j)
    res = minimize_scalar(
        lambda t: float(evaluate(np.array([np.exp(t)])).errors[column][0]),
        bounds=(np.log(lo), np.log(hi)),
        method="bounded",
        options={"xatol": 1e-3},
    )
    if res.success and res.fun < best:
        return float(np.exp(res.x)), float(res.fun)
    return rho, best
