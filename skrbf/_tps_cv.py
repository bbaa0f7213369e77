"""ThinPlateSplineCV: the whole rho path from one decomposition per fit."""

import warnings
from numbers import Integral

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial import cKDTree
from scipy.stats import rankdata
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import HasMethods, Interval, StrOptions
from sklearn.utils.validation import _check_sample_weight, check_is_fitted, validate_data

from ._core._bootstrap import (
    OOBAccumulator,
    check_splits,
    draw_bootstrap,
    losses_per_column,
    no_information_error,
    summarise,
)
from ._core._fit import check_unisolvent, group_sums, normalize, unique_rows
from ._core._kernel import polynomial_matrix, polynomial_powers, tps_kernel
from ._core._path import (
    Grouped,
    bootstrap_path,
    decompose,
    gcv_score,
    path_fit_criteria,
    path_polynomial,
    path_predict,
    rho_grid_from_spectrum,
)
from ._tps import ThinPlateSplineRegressor, conditioning_message
from .exceptions import ConditioningWarning

__all__ = ["ThinPlateSplineCV", "h_rho_grid"]

#: criterion -> the cv_results_ column it ranks by
CV_CRITERIA = {
    "bootstrap_loo": "bootstrap_loo_error",
    "632": "error_632",
    "632plus": "error_632plus",
    "split_mean": "split_mean_error",
    "loo": "loo_error",
    "gcv": "gcv",
}
BOOTSTRAP_COLUMNS = (
    "bootstrap_loo_error",
    "error_632",
    "error_632plus",
    "split_mean_error",
    "relative_overfitting_rate",
)
DEFAULT_N_RHOS = 30


def h_rho_grid(X, multipliers=(0.0, 0.05, 0.1, 0.5, 1.0, 5.0)):
    """The paper's rho grid, guided by the mean nearest-neighbour distance h.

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
    dist, _ = cKDTree(X).query(X, k=2)
    return np.asarray(multipliers, dtype=float) * float(dist[:, 1].mean())


def _group_samples(X, w):
    """Distinct locations of ``X`` and the sample -> location map."""
    Xu, group_of = unique_rows(X)
    return Xu, group_of, Xu.shape[0] == X.shape[0] and bool(np.all(w == 1.0))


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
    - ``"gcv"``: generalised cross-validation (Craven & Wahba),
      ``n ||(I - H) y||^2 / trace(I - H)^2``.

    The training error (Eq. 6) is always reported. The bootstrap criteria
    need the bootstrap fits; ``"loo"`` and ``"gcv"`` do not pay for them,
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
            "gcv"}, default="bootstrap_loo"
        The error that chooses rho.
    n_bootstraps : int, default=50
        Number of bootstrap sets when ``cv`` is None.
    cv : splitter or iterable, default=None
        Bootstrap splits. ``None`` draws ``n_bootstraps`` sets exactly as
        ``BootstrapLOOSplitter(n_bootstraps, random_state=random_state)``
        does; a :class:`~skrbf.model_selection.BootstrapLOOSplitter` (or any
        splitter, or an iterable of ``(train, test)`` pairs) gives the
        splits used.
    loss : {"absolute", "squared"} or callable, default="absolute"
        Per-sample loss of every criterion but GCV (which is squared by
        definition).
    scale_rho_by_size : bool, default=True
        Fit bootstrap set ``b`` with ``rho * n_b / N`` (``n_b`` the number
        of distinct samples drawn for it). Eq. 5's data term is a sum, not a
        mean (the paper's criterion carries a ``1/N`` that Eq. 5 drops), so
        the same rho smooths a 63% bootstrap set more than the full data,
        and plain Eq. 7 favours too small a rho for the full fit. Measured
        on Franke data with known truth (``benchmarks/measure_rho_scaling.py``,
        25 seeds, N = 100 and 200, noise 0.02-0.2) the scaled choice is
        closer to the rho that minimises the true error at every noise
        level (mean excess true error 0.0-5.0% against 1.3-6.3% unscaled),
        so it is the default. ``False`` reproduces the paper (and
        ``BootstrapLOOSearchCV``) exactly.
    refine : bool, default=False
        After the grid, minimise the criterion over ``log(rho)`` between the
        best grid point's neighbours (bounded Brent search).
    refit : bool, default=True
        Refit a :class:`ThinPlateSplineRegressor` with the chosen rho on all
        data as ``best_estimator_``.
    n_jobs : int, default=None
        joblib workers over batches of bootstrap sets. Results do not
        depend on it.
    random_state : int, RandomState instance or None, default=None
        Seeds the bootstrap draws when ``cv`` is None.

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
        ``rho = 0``, where it is undefined), ``effective_dof``
        (``trace(H)``) and ``rank_<column>`` for the criteria.
    best_index_ : int
        Index of the grid rho chosen (before refinement).
    best_error_ : float
        The criterion at ``rho_``.
    best_score_ : float
        ``-best_error_`` (higher is better).
    best_estimator_ : ThinPlateSplineRegressor
        Refitted with ``rho_`` (when ``refit``).
    bootstrap_computed_ : bool
        Whether bootstrap fits were made (the bootstrap columns are NaN
        otherwise).
    n_splits_ : int
        Number of bootstrap sets used (0 when none).
    point_errors_ : ndarray of shape (n_samples, n_rhos)
        Mean out-of-bag loss of each point for each rho (when bootstrap
        fits were made).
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
        "rhos": [None, Interval(Integral, 2, None, closed="left"), "array-like"],
        "degree": [Interval(Integral, 1, 2, closed="both")],
        "criterion": [StrOptions(set(CV_CRITERIA))],
        "n_bootstraps": [Interval(Integral, 1, None, closed="left")],
        "cv": [None, HasMethods(["split"]), HasMethods(["__iter__"])],
        "loss": [StrOptions({"absolute", "squared"}), callable],
        "scale_rho_by_size": ["boolean"],
        "refine": ["boolean"],
        "refit": ["boolean"],
        "n_jobs": [Integral, None],
        "random_state": ["random_state"],
    }

    def __init__(
        self,
        rhos=None,
        *,
        degree=1,
        criterion="bootstrap_loo",
        n_bootstraps=50,
        cv=None,
        loss="absolute",
        scale_rho_by_size=True,
        refine=False,
        refit=True,
        n_jobs=None,
        random_state=None,
    ):
        self.rhos = rhos
        self.degree = degree
        self.criterion = criterion
        self.n_bootstraps = n_bootstraps
        self.cv = cv
        self.loss = loss
        self.scale_rho_by_size = scale_rho_by_size
        self.refine = refine
        self.refit = refit
        self.n_jobs = n_jobs
        self.random_state = random_state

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
            means over points).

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
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        w = _check_sample_weight(sample_weight, X, dtype=np.float64, ensure_non_negative=True)
        y2 = y.reshape(-1, 1) if y.ndim == 1 else y
        user_rhos = self._user_rhos()
        Xu, group_of, trivial = _group_samples(X, w)
        wg = np.bincount(group_of, weights=w, minlength=Xu.shape[0])
        fitted = wg > 0
        if not fitted.any():
            raise ValueError("sample_weight is zero for every sample; one must be positive.")
        norm = normalize(Xu[fitted])
        Xn = norm.apply(Xu)
        check_unisolvent(Xn[fitted], self.degree)
        powers = polynomial_powers(X.shape[1], self.degree)
        data = Grouped(tps_kernel(Xn), polynomial_matrix(Xn, powers), group_of, y2, w, trivial)
        full = _FullPath(data, wg, fitted)
        if user_rhos is None:
            n_rhos = DEFAULT_N_RHOS if self.rhos is None else int(self.rhos)
            rhos_n = rho_grid_from_spectrum(full.sp.ev, n_rhos)
        else:
            rhos_n = user_rhos / norm.scale**2
        self._warn_conditioning(full, rhos_n, norm)
        results = self._evaluate(data, full, rhos_n, X, y2)
        column = CV_CRITERIA[self.criterion]
        values = results[column]
        if np.all(np.isnan(values)):
            raise ValueError(f"criterion {self.criterion!r} is undefined on every rho of the grid.")
        self.best_index_ = int(np.nanargmin(values))
        rho_n, best = rhos_n[self.best_index_], float(values[self.best_index_])
        if self.refine:
            rho_n, best = self._refine(data, full, rhos_n, values, X, y2, rho_n, best)
        self.rhos_ = user_rhos if user_rhos is not None else rhos_n * norm.scale**2
        refined = rho_n != rhos_n[self.best_index_]
        self.rho_ = float(rho_n * norm.scale**2 if refined else self.rhos_[self.best_index_])
        self.best_error_ = best
        self.best_score_ = -best
        results["param_rho"] = np.ma.MaskedArray(self.rhos_.astype(object), mask=False)
        results["params"] = [{"rho": float(r)} for r in self.rhos_]
        for key in ("training_error", "loo_error", "gcv", *BOOTSTRAP_COLUMNS[:4]):
            v = results[key]
            filled = np.where(np.isnan(v), np.inf, v)
            results[f"rank_{key}"] = rankdata(filled, method="min").astype(np.int32)
        self.cv_results_ = results
        if self.refit:
            self.best_estimator_ = ThinPlateSplineRegressor(rho=self.rho_, degree=self.degree)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConditioningWarning)  # warned above
                self.best_estimator_.fit(X, y, sample_weight=sample_weight)
        return self

    def _user_rhos(self):
        if self.rhos is None or isinstance(self.rhos, Integral):
            return None
        rhos = np.asarray(self.rhos, dtype=float).reshape(-1)
        if rhos.size == 0 or not np.all(np.isfinite(rhos)) or np.any(rhos < 0):
            raise ValueError(
                f"rhos must be a non-empty array of finite values >= 0; got {self.rhos!r}."
            )
        return rhos

    def _splits(self, X, y2):
        if self.cv is None:
            rng = check_random_state(self.random_state)
            return draw_bootstrap(X.shape[0], self.n_bootstraps, rng)
        return check_splits(self.cv, X, y2)

    def _warn_conditioning(self, full, rhos_n, norm):
        ev = full.sp.ev
        tol = ev.size * np.finfo(float).eps * max(np.abs(ev).max(initial=0.0), 1e-300)
        low = rhos_n + ev.min(initial=np.inf) <= tol
        if np.any(low):
            rho = float(rhos_n[low].max() * norm.scale**2)
            warnings.warn(conditioning_message(0.0, rho), ConditioningWarning, stacklevel=3)

    def _evaluate(self, data, full, rhos_n, X, y2):
        res = full.criteria(rhos_n, self.loss)
        self._fitted_values = res.pop("fitted_values")
        need_boot = self.criterion not in ("loo", "gcv")
        self.bootstrap_computed_ = need_boot
        self.n_splits_ = 0
        nan = np.full(rhos_n.size, np.nan)
        for key in BOOTSTRAP_COLUMNS:
            res[key] = nan.copy()
        if need_boot:
            splits = self._splits(X, y2)
            acc = self._bootstrap(data, splits, rhos_n)
            s = summarise(acc, res["training_error"], res["no_information_error"])
            for key in BOOTSTRAP_COLUMNS:
                res[key] = s[key]
            self.n_splits_ = len(splits)
            self.point_errors_ = acc.point_errors()
            self._oob = acc
            self._cached_splits = splits
        return res

    def _bootstrap(self, data, splits, rhos_n):
        pieces = bootstrap_path(
            data,
            splits,
            rhos_n,
            self.loss,
            size_scaling=self.scale_rho_by_size,
            n_jobs=self.n_jobs,
        )
        acc = OOBAccumulator(data.y.shape[0], rhos_n.size)
        for test, losses in pieces:
            acc.add(test, losses)
        missing = int(np.sum(acc.counts == 0))
        if missing:
            warnings.warn(
                f"{missing} of {acc.counts.size} points were in every bootstrap set and are "
                "left out of the bootstrap leave-one-out mean (Eq. 7). Use more bootstrap sets.",
                UserWarning,
                stacklevel=4,
            )
        return acc

    def _criterion_at(self, data, full, rho_n):
        """The chosen criterion at one rho (normalised units)."""
        r = np.array([rho_n])
        res = full.criteria(r, self.loss)
        res.pop("fitted_values")
        column = CV_CRITERIA[self.criterion]
        if column in res:
            return float(res[column][0])
        acc = self._bootstrap(data, self._cached_splits, r)
        s = summarise(acc, res["training_error"], res["no_information_error"])
        return float(s[column][0])

    def _refine(self, data, full, rhos_n, values, X, y2, rho_n, best):
        j = self.best_index_
        positive = rhos_n > 0
        lo = rhos_n[j - 1] if j > 0 and rhos_n[j - 1] > 0 else None
        hi = rhos_n[j + 1] if j + 1 < rhos_n.size else None
        if lo is None:
            lo = (rhos_n[positive].min() if positive.any() else 1.0) * 1e-3
        if hi is None:
            hi = rhos_n[j] * 10.0 if rhos_n[j] > 0 else lo * 1e3
        res = minimize_scalar(
            lambda t: self._criterion_at(data, full, float(np.exp(t))),
            bounds=(np.log(lo), np.log(hi)),
            method="bounded",
            options={"xatol": 1e-3},
        )
        if res.success and res.fun < best:
            return float(np.exp(res.x)), float(res.fun)
        return rho_n, best

    # -------------------------------------------------------------- predict
    def predict(self, X):
        """Predict with the refitted spline.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
            Query points.

        Returns
        -------
        ndarray of shape (n_queries,) or (n_queries, n_targets)
            ``best_estimator_.predict(X)``.
        """
        check_is_fitted(self, "best_estimator_")
        return self.best_estimator_.predict(X)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.input_tags.sparse = False
        return tags


class _FullPath:
    """The all-data decomposition and its criteria along a rho path."""

    def __init__(self, data, wg, fitted):
        self.data = data
        self.wg = wg
        self.fitted = fitted
        idx = np.flatnonzero(fitted)
        self.idx = idx
        G = wg.size
        self.yg = group_sums(data.group_of, data.w, data.y, G)[1][idx]
        unit = bool(np.all(wg[idx] == 1.0))
        self.d = np.ones(idx.size) if unit else np.sqrt(wg[idx])
        K = data.K if idx.size == G else data.K[np.ix_(idx, idx)]
        self.sp = decompose(K, data.P[idx], self.yg, None if unit else self.d)

    def criteria(self, rhos_n, loss):
        """Training error, gamma, exact LOO, GCV and dof for each rho."""
        data = self.data
        pf = path_fit_criteria(self.sp, self.yg, rhos_n)
        G = self.wg.size
        if self.idx.size == G:
            S, L = pf.fitted, pf.loo
        else:  # zero-weight locations: predicted by the fit, never left out
            rest = np.flatnonzero(~self.fitted)
            a = path_polynomial(self.sp, pf.coef)
            Kq = data.K[np.ix_(rest, self.idx)]
            S = np.empty((G,) + pf.fitted.shape[1:])
            S[self.idx] = pf.fitted
            S[rest] = path_predict(self.sp, pf.coef, a, Kq, data.P[rest])
            L = S.copy()
            L[self.idx] = pf.loo
        pred = S[data.group_of]  # (N, R, t)
        gamma = no_information_error(loss, data.y, np.transpose(pred, (0, 2, 1)))
        return {
            "training_error": losses_per_column(loss, data.y, pred).mean(axis=0),
            "no_information_error": np.atleast_1d(gamma),
            "loo_error": losses_per_column(loss, data.y, L[data.group_of]).mean(axis=0),
            "gcv": gcv_score(data.y, pred, data.w, pf.dof, rhos_n),
            "effective_dof": pf.dof,
            "fitted_values": pred,
        }
