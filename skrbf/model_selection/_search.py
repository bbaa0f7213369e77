"""Hyperparameter search by bootstrap leave-one-out error (Eq. 7), .632, .632+."""

import time
import warnings
from numbers import Integral

import numpy as np
from sklearn.base import BaseEstimator, MetaEstimatorMixin, _fit_context, clone
from sklearn.model_selection import ParameterGrid
from sklearn.utils import _safe_indexing
from sklearn.utils._param_validation import HasMethods, StrOptions, make_constraint
from sklearn.utils.metaestimators import available_if
from sklearn.utils.parallel import Parallel, delayed
from sklearn.utils.validation import check_is_fitted

from .._core._bootstrap import (
    OOBAccumulator,
    no_information_error,
    pointwise_loss,
    positive_splits,
    summarize,
    warn_never_out_of_bag,
)
from .._core._rho_cv import (
    CRITERIA,
    GENERAL_SOURCES,
    RhoPath,
    best_index,
    criterion_columns,
    criterion_names,
    rank_errors,
)
from .._input import LOSS_CONSTRAINT, NumberInterval, check_sample_weight, prepare_fit_input
from .._lowrank_fit import is_rank_reduced
from .._tps import ThinPlateSplineRegressor
from .._tps_cv import refit_available, warn_ill_conditioned
from ..exceptions import ConditioningWarning
from ._split import BootstrapLOOSplitter, check_bootstrap_splits
from ._validation import _fit_full, _fit_kwargs, _fit_predict, check_xy

__all__ = ["SEARCH_CRITERIA", "BootstrapLOOSearchCV"]

#: ``criterion=`` values: the criteria of the core table that any estimator
#: has (bootstrap and all-data fits; LOO and GCV need a smoother's hat matrix).
SEARCH_CRITERIA = criterion_names(sources=GENERAL_SOURCES)

#: Ranked columns of ``cv_results_``.
_RANKED_COLUMNS = criterion_columns(sources=GENERAL_SOURCES)


def check_param_grid_names(estimator, candidates, name="param_grid"):
    """Raise ``ValueError`` naming any grid key the estimator does not have."""
    valid = estimator.get_params(deep=True)
    for params in candidates:
        for key in params:
            if key not in valid:
                raise ValueError(
                    f"{name}: invalid parameter {key!r} for estimator "
                    f"{type(estimator).__name__}. Valid parameters are: "
                    f"{sorted(valid)!r}."
                )


def check_search_weights(sample_weight, X):
    """``sample_weight`` checked as :func:`~skrbf._input.prepare_fit_input` checks it.

    The same options and messages as every skrbf estimator (non-negative,
    finite, one per sample, :data:`~skrbf._input.ZERO_WEIGHT_MESSAGE` when
    all are zero), without validating ``X``: a general estimator may take
    any ``X``. Only its length is used.
    """
    return check_sample_weight(sample_weight, X)


def _expand(values, kept, fill):
    """Rows of the kept samples back among all samples, ``fill`` for the others."""
    out = np.full((kept.size,) + values.shape[1:], fill, dtype=values.dtype)
    out[kept] = values
    return out


def results_table(candidates, summary, split_errors):
    """``cv_results_`` in scikit-learn's format from per-candidate arrays.

    ``summary`` is :func:`~skrbf._core._bootstrap.summarize`'s dict: each of
    its columns becomes one entry.
    """
    n = len(candidates)
    results = {"params": candidates}
    names = sorted({k for c in candidates for k in c})
    for name in names:
        col = np.ma.MaskedArray(np.empty(n, dtype=object), mask=True)
        for i, c in enumerate(candidates):
            if name in c:
                col[i] = c[name]
        results[f"param_{name}"] = col
    for key, values in summary.items():
        results[key] = np.asarray(values, dtype=float)
    for k, errs in enumerate(split_errors):
        results[f"split{k}_error"] = np.asarray(errs, dtype=float)
    for key in _RANKED_COLUMNS:
        results[f"rank_{key}"] = rank_errors(results[key])
    return results


class BootstrapLOOSearchCV(MetaEstimatorMixin, BaseEstimator):
    """Exhaustive search over a parameter grid by bootstrap error estimates.

    Every candidate is fitted once on every bootstrap set and once on all
    data; from the same fits come the training error (Eq. 6), the bootstrap
    leave-one-out error (Eq. 7), the .632 and .632+ estimates and the
    per-split mean that ``GridSearchCV`` would report. Candidates are ranked
    by ``criterion`` and the best one, already fitted on all data, is kept.

    When the estimator is an exact :class:`~skrbf.ThinPlateSplineRegressor`
    (``n_basis``, ``centers`` and ``discretize`` unset) and only ``rho``
    varies, the search takes the fast path of
    :class:`~skrbf.ThinPlateSplineCV` (one decomposition per bootstrap set
    for every rho) and gives the same numbers as its general path.

    The same grid and splits can choose a different rho here than in
    :class:`~skrbf.ThinPlateSplineCV`: the search fits every clone with the
    rho it is given, on all data and on every bootstrap set alike (the
    paper's convention), while ``ThinPlateSplineCV`` by default fits
    bootstrap set ``b`` with ``rho * n_b / N`` (``scale_rho_by_size=True``,
    recorded in its ``cv_results_["rho_scaled_by_size"]``).
    ``ThinPlateSplineCV(scale_rho_by_size=False, loss="absolute")``
    reproduces this search exactly (the search keeps the paper's Eq. 7:
    absolute loss, unscaled rho; ``ThinPlateSplineCV``'s default loss is
    the squared one, measured in the :ref:`selection` user guide). See :ref:`rho_size_scaling`.

    Read more in the :ref:`User Guide <bootstrap>`.

    Parameters
    ----------
    estimator : estimator object
        A regressor with ``fit`` and ``predict``, possibly a ``Pipeline``
        (grid keys like ``"tps__rho"``).
    param_grid : dict or list of dicts
        As for ``GridSearchCV``.
    n_bootstraps : int, default=50
        Number of bootstrap sets ``B`` when ``cv`` is None.
    cv : BootstrapLOOSplitter, splitter or iterable, default=None
        The splits; ``None`` means
        ``BootstrapLOOSplitter(n_bootstraps, random_state=random_state)``,
        for a bare :class:`~skrbf.ThinPlateSplineRegressor` with
        ``polynomial_degree`` set to the largest degree of the grid (a
        bootstrap set too small to determine the polynomial is redrawn).
        Every test set must be non-empty and disjoint from its training set.
    criterion : {"bootstrap_loo", "632", "632plus", "split_mean"}, \
            default="bootstrap_loo"
        The error that ranks candidates: Eq. 7, .632, .632+ or the per-split
        mean (the names of :class:`~skrbf.ThinPlateSplineCV`). Its ``"loo"``,
        ``"gcv"`` and ``"reml"`` are not offered: they are closed forms of a
        linear smoother's hat matrix (or its spectrum), which a general
        estimator does not have.
    loss : {"absolute", "squared"} or callable, default="absolute"
        Per-sample loss; ``"absolute"`` is the paper's.
    refit : bool, default=True
        Keep the best candidate fitted on all data as ``best_estimator_``.
    n_jobs : int, default=None
        joblib workers over the (candidate, bootstrap set) fits (the fast
        path: over batches of bootstrap sets). ``None`` means 1 unless in a
        ``joblib.parallel_config`` context. Results do not depend on it.
    random_state : int, RandomState instance or None, default=None
        Seeds the bootstrap draws when ``cv`` is None.
    verbose : int, default=0
        Progress messages when > 0.

    Attributes
    ----------
    cv_results_ : dict of ndarray
        One entry per candidate: ``params``, ``param_<name>``,
        ``training_error``, ``bootstrap_loo_error``, ``error_632``,
        ``error_632plus``, ``split_mean_error``, ``no_information_error``,
        ``relative_overfitting_rate``, ``split<k>_error`` and
        ``rank_<error>`` for each error column.
    best_index_ : int
        Index of the best candidate in ``cv_results_``.
    best_params_ : dict
        Parameters of the best candidate.
    best_error_ : float
        Its ``criterion`` error (lower is better).
    best_score_ : float
        ``-best_error_``, scikit-learn's higher-is-better convention.
    best_estimator_ : estimator
        The best candidate fitted on all data (when ``refit``), on ``X`` as
        given (a DataFrame keeps its feature names).
    n_features_in_ : int
        Number of features seen during fit (from ``best_estimator_``).
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Feature names seen during fit, when ``X`` has string feature names
        (from ``best_estimator_``).
    n_splits_ : int
        Number of bootstrap sets used.
    point_errors_ : ndarray of shape (n_samples, n_candidates)
        Mean out-of-bag loss of each point for each candidate (NaN where a
        point was never out of bag).
    point_counts_ : ndarray of shape (n_samples,)
        Number of splits that left each point out.
    fast_path_ : bool
        Whether the ThinPlateSplineCV fast path was used.

    See Also
    --------
    skrbf.model_selection.bootstrap_loo_error : the estimates for one model.
    skrbf.ThinPlateSplineCV : the smoothing parameter, fast, with LOO and GCV.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf import ThinPlateSplineRegressor
    >>> from skrbf.model_selection import BootstrapLOOSearchCV
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(size=(60, 2))
    >>> y = np.sin(4 * X[:, 0]) + 0.2 * rng.normal(size=60)
    >>> search = BootstrapLOOSearchCV(
    ...     ThinPlateSplineRegressor(),
    ...     {"rho": [0.0, 1e-3, 1e-2, 1e-1], "degree": [1, 2]},
    ...     n_bootstraps=20,
    ...     random_state=0,
    ... ).fit(X, y)
    >>> sorted(search.best_params_)
    ['degree', 'rho']
    >>> bool(search.best_score_ == -search.cv_results_["bootstrap_loo_error"].min())
    True
    """

    _parameter_constraints: dict = {
        "estimator": [HasMethods(["fit", "predict"])],
        "param_grid": [dict, list],
        "n_bootstraps": [NumberInterval(Integral, 1, None, closed="left")],
        "cv": [None, HasMethods(["split"]), HasMethods(["__iter__"])],
        "criterion": [StrOptions(set(SEARCH_CRITERIA))],
        "loss": LOSS_CONSTRAINT,
        "refit": ["boolean"],
        "n_jobs": [Integral, None],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        estimator,
        param_grid,
        *,
        n_bootstraps=50,
        cv=None,
        criterion="bootstrap_loo",
        loss="absolute",
        refit=True,
        n_jobs=None,
        random_state=None,
        verbose=0,
    ):
        self.estimator = estimator
        self.param_grid = param_grid
        self.n_bootstraps = n_bootstraps
        self.cv = cv
        self.criterion = criterion
        self.loss = loss
        self.refit = refit
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.verbose = verbose

    def _splits(self, X, y, candidates):
        cv = self.cv
        if cv is None:
            cv = BootstrapLOOSplitter(
                self.n_bootstraps,
                random_state=self.random_state,
                polynomial_degree=_spline_degree(self.estimator, candidates),
            )
        return check_bootstrap_splits(cv, X, y)

    @_fit_context(prefer_skip_nested_validation=False)
    def fit(self, X, y, sample_weight=None):
        """Fit every candidate on every bootstrap set and rank them.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training points.
        y : array-like of shape (n_samples,) or (n_samples, n_targets)
            Targets.
        sample_weight : array-like of shape (n_samples,), default=None
            Passed to every fit of the estimator (its training-set part for
            a bootstrap fit); the errors are unweighted means over points,
            as in :class:`~skrbf.ThinPlateSplineCV`. The estimator's ``fit``
            must accept ``sample_weight``. A zero weight removes the sample
            (scikit-learn's convention): the bootstrap sets are drawn from
            the others, a given ``cv``'s splits are restricted to them (a
            split left without test samples is a ``ValueError``), and
            ``point_errors_`` / ``point_counts_`` are NaN / 0 for it.

        Returns
        -------
        self : BootstrapLOOSearchCV
            The fitted search.

        Raises
        ------
        ValueError
            For an empty ``param_grid``, a ``param_grid`` naming a parameter
            the estimator does not have, a ``cv`` yielding an empty test set
            or test points inside its training set, or bad parameters.
        """
        X, y = check_xy(X, y)
        candidates = list(ParameterGrid(self.param_grid))
        if not candidates:
            raise ValueError(
                f"param_grid has no candidates (got {self.param_grid!r}); give at least "
                "one, e.g. {'rho': [0.0, 1e-3]}."
            )
        check_param_grid_names(self.estimator, candidates)
        positive = None
        if sample_weight is not None:
            sample_weight = check_search_weights(sample_weight, X)
            positive = sample_weight > 0
        if positive is None or positive.all():
            splits = self._splits(X, y, candidates)
        else:  # a zero weight removes the sample (scikit-learn's convention)
            if self.cv is None:  # the bootstrap sets drawn from the kept samples
                splits = None
            else:  # the given splits, each restricted to the kept samples
                splits = positive_splits(check_bootstrap_splits(self.cv, X, y), positive)
            X, y = _safe_indexing(X, positive), _safe_indexing(y, positive)
            sample_weight = sample_weight[positive]
            if splits is None:
                splits = self._splits(X, y, candidates)
        y_arr = np.asarray(y)
        if self.verbose > 0:
            print(
                f"Fitting {len(candidates)} candidates on {len(splits)} bootstrap sets "
                f"and on all data, totalling {len(candidates) * (len(splits) + 1)} fits"
            )
        t0 = time.perf_counter()
        fast = _try_fast_path(self, X, y, sample_weight, candidates, splits)
        if fast is None:
            fast = self._general_path(X, y, sample_weight, y_arr, candidates, splits)
            fast_path = False
        else:
            fast_path = True
        acc, full_preds, full_fits = fast
        warn_never_out_of_bag(acc.counts, stacklevel=3)
        train_err = np.array([pointwise_loss(self.loss, y_arr, p).mean() for p in full_preds])
        gamma = np.array([no_information_error(self.loss, y_arr, p) for p in full_preds])
        summary = summarize(acc, train_err, gamma)
        split_errors = list(np.vstack(acc.split_errors))
        column = CRITERIA[self.criterion].column
        results = results_table(candidates, summary, split_errors)
        best = best_index(results[column], self.criterion)
        best_estimator = full_fits(best) if self.refit else None

        self.fast_path_ = fast_path
        self.cv_results_ = results
        self.best_index_ = best
        self.best_params_ = candidates[best]
        self.best_error_ = float(results[column][best])
        self.best_score_ = -self.best_error_
        self.n_splits_ = len(splits)
        point_errors, point_counts = acc.point_errors(), acc.counts.copy()
        if positive is not None and not positive.all():  # removed samples: never out of bag
            point_errors = _expand(point_errors, positive, np.nan)
            point_counts = _expand(point_counts, positive, 0)
        self.point_errors_ = point_errors
        self.point_counts_ = point_counts
        if best_estimator is not None:
            self.best_estimator_ = best_estimator
        elif "best_estimator_" in vars(self):
            del self.best_estimator_
        if self.verbose > 0:
            print(
                f"Done in {time.perf_counter() - t0:.2f} s; best {self.best_params_} "
                f"with {column} = {self.best_error_:.6g}"
            )
        return self

    @property
    def n_features_in_(self):
        """Number of features seen during fit (of ``best_estimator_``)."""
        check_is_fitted(self, "best_estimator_")
        return self.best_estimator_.n_features_in_

    @property
    def feature_names_in_(self):
        """Feature names seen during fit (of ``best_estimator_``), when ``X`` had them."""
        check_is_fitted(self, "best_estimator_")
        return self.best_estimator_.feature_names_in_

    def _general_path(self, X, y, sample_weight, y_arr, candidates, splits):
        n = y_arr.shape[0]
        bases = [clone(self.estimator).set_params(**c) for c in candidates]
        tasks = [(c, s) for c in range(len(candidates)) for s in range(len(splits))]
        parallel = Parallel(n_jobs=self.n_jobs, verbose=self.verbose)
        out = parallel(
            [delayed(_fit_predict)(bases[c], X, y, *splits[s], sample_weight) for c, s in tasks]
            + [delayed(_fit_full)(b, X, y, sample_weight) for b in bases]
        )
        acc = OOBAccumulator(n, len(candidates))
        n_split_tasks = len(tasks)
        for s, (_, test) in enumerate(splits):
            losses = np.column_stack(
                [
                    pointwise_loss(self.loss, y_arr[test], out[c * len(splits) + s])
                    for c in range(len(candidates))
                ]
            )
            acc.add(test, losses)
        fulls = out[n_split_tasks:]
        full_preds = [p for _, p in fulls]
        return acc, full_preds, lambda i: fulls[i][0]

    @available_if(refit_available("predict", "clone(estimator).set_params(**best_params_)"))
    def predict(self, X):
        """Predict with the best estimator, refitted on all data.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points.

        Returns
        -------
        ndarray
            ``best_estimator_.predict(X)``.
        """
        check_is_fitted(self, "best_estimator_")
        return self.best_estimator_.predict(X)

    @available_if(refit_available("score", "clone(estimator).set_params(**best_params_)"))
    def score(self, X, y, sample_weight=None):
        """Score of the best estimator (R^2 for regressors).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Test points.
        y : array-like of shape (n_samples,) or (n_samples, n_targets)
            True targets.
        sample_weight : array-like of shape (n_samples,), default=None
            Sample weights.

        Returns
        -------
        float
            ``best_estimator_.score(X, y)``.
        """
        check_is_fitted(self, "best_estimator_")
        return self.best_estimator_.score(X, y, sample_weight=sample_weight)


def _spline_degree(estimator, candidates):
    """The largest polynomial degree of a bare ThinPlateSplineRegressor's candidates.

    ``None`` for any other estimator (its needs are unknown to skrbf).
    """
    if type(estimator) is not ThinPlateSplineRegressor:
        return None
    degrees = [c.get("degree", estimator.degree) for c in candidates]
    if not all(isinstance(d, Integral) and not isinstance(d, bool) and d >= 1 for d in degrees):
        return None  # the candidate fits report the bad degree
    return int(max(degrees))


def _try_fast_path(search, X, y, sample_weight, candidates, splits):
    """Run a rho-only grid of a bare ThinPlateSplineRegressor on the rho path.

    Returns what the general path returns, ``(acc, full_preds, full_fit)``,
    or ``None`` when the fast path does not apply (another estimator, a
    rank-reduced or binned regressor, other parameters in the grid, or rho
    values the regressor would reject, which the general path then
    reports). The bootstrap sets are fitted with the
    rho of each candidate itself (no size scaling), as the general path's
    clones are. The all-data system's :class:`ConditioningWarning` is
    issued once, as :class:`~skrbf.ThinPlateSplineCV` issues it.
    """
    est = search.estimator
    if type(est) is not ThinPlateSplineRegressor or not candidates:
        return None
    # The rho path below is the exact spline's: a rank-reduced or binned
    # regressor is another model (or, binned without n_basis, an error its
    # own fit reports), left to the general path.
    if is_rank_reduced(est) or est.discretize is not None:
        return None
    if any(set(c) != {"rho"} for c in candidates):
        return None
    rhos = [c["rho"] for c in candidates]
    # The regressor's own rho constraint; rho = inf is left to the general path.
    accepts = [make_constraint(c) for c in ThinPlateSplineRegressor._parameter_constraints["rho"]]
    if not all(any(c.is_satisfied_by(r) for c in accepts) and np.isfinite(r) for r in rhos):
        return None
    # The regressor's own input preparation (on a throwaway clone).
    inp = prepare_fit_input(clone(est), X, y, sample_weight)
    path = RhoPath(inp.X, inp.y, inp.w, est.degree, locations=inp.centers, group_of=inp.group_of)
    res = path.evaluate(
        np.asarray(rhos, dtype=float),
        loss=search.loss,
        splits=splits,
        size_scaling=False,  # the general path refits with rho itself
        n_jobs=search.n_jobs,
    )
    warned_rho = warn_ill_conditioned(res, stacklevel=4)
    fitted = res.fitted_values  # (n_samples, R, t)
    full_preds = [fitted[:, r, 0] if inp.y_1d else fitted[:, r, :] for r in range(len(rhos))]

    def full_fit(i):
        with warnings.catch_warnings():
            if warned_rho is not None and rhos[i] <= warned_rho:  # already reported
                warnings.simplefilter("ignore", ConditioningWarning)
            return clone(est).set_params(rho=rhos[i]).fit(X, y, **_fit_kwargs(sample_weight))

    return res.oob, full_preds, full_fit
