"""Choosing rho along a path: the criterion table and the path computation.

Plain numpy. :class:`RhoPath` holds the all-data decomposition of one
smoothing problem; :meth:`RhoPath.evaluate` returns, for a whole grid of
rhos, every criterion of :data:`CRITERIA` in one :class:`RhoPathResult`.
:class:`skrbf.ThinPlateSplineCV` and the fast path of
:class:`skrbf.model_selection.BootstrapLOOSearchCV` both call it, and
:func:`~._multi.many_path_errors` evaluates the same criterion functions for
many small problems at once.

Adding a criterion is one entry of :data:`CRITERIA`: a closed-form one
(``source="path"`` or ``"full"``) supplies ``compute(fit, loss) -> ndarray (R,)`` reading
the :class:`FullPathFit` of the all-data decomposition.
"""

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._bootstrap import (
    BOOTSTRAP_COLUMNS,
    OOBAccumulator,
    losses_per_column,
    no_information_error,
    summarize,
)
from ._criteria import reml_criterion, weighted_rss
from ._fit import (
    check_unisolvent,
    group_sums,
    normalize,
    rho_to_normalized,
    rho_to_user,
    unique_rows,
)
from ._kernel import polynomial_matrix, polynomial_powers, tps_kernel
from ._path import (
    Grouped,
    Spectral,
    bootstrap_path,
    decompose,
    gcv_score,
    path_fit_criteria,
    path_polynomial,
    path_predict,
    rho_grid_from_spectrum,
)
from ._tolerances import singular_tolerance

__all__ = [
    "CRITERIA",
    "DEFAULT_N_RHOS",
    "Criterion",
    "FullPathFit",
    "RhoPath",
    "RhoPathResult",
    "best_index",
    "criterion_columns",
    "criterion_names",
    "path_result",
    "rank_errors",
]

#: Points in the default rho grid (``rhos=None``) of the rho-path searches.
DEFAULT_N_RHOS = 30


class FullPathFit(NamedTuple):
    """The all-data fit along a rho path, as closed-form criteria read it.

    Shapes with ``N`` samples, ``R`` rhos and ``t`` targets:

    y : (N, t)
        Targets per sample.
    w : (N,)
        Sample weights (zero-weight samples are predicted, never fitted).
    fitted : (N, R, t)
        The fit at each sample.
    loo : (N, R, t)
        Exact leave-one-out prediction at each sample (a distinct location is
        left out with all its copies; zero-weight samples get the fit).
    dof : (R,)
        Effective degrees of freedom ``trace(H)``.
    rhos : (R,)
        The rhos in the decomposition's (normalized) units.
    spectral : Spectral
        The eigendecomposition of the distinct positive-weight locations
        (for criteria that need the spectrum, e.g. REML).
    y_groups : (G, t)
        Weight-averaged targets of those locations (what ``spectral`` was
        made for); ``d`` their square-root weights ``(G,)``.
    points : index or None
        The samples the error means run over (``None``: all).
    """

    y: np.ndarray
    w: np.ndarray
    fitted: np.ndarray
    loo: np.ndarray
    dof: np.ndarray
    rhos: np.ndarray
    spectral: Spectral
    y_groups: np.ndarray
    d: np.ndarray
    points: object = None


def _mean_over_points(values, points):
    return (values if points is None else values[points]).mean(axis=0)


def _training_error(fit, loss):
    """Eq. 6: mean loss of the all-data fit."""
    return _mean_over_points(losses_per_column(loss, fit.y, fit.fitted), fit.points)


def _loo_point_errors(fit, loss):
    """Per-sample exact leave-one-out losses ``(N, R)`` (NaN where not averaged)."""
    losses = losses_per_column(loss, fit.y, fit.loo)
    if fit.points is None:
        return losses
    out = np.full(losses.shape, np.nan)
    out[fit.points] = losses[fit.points]
    return out


def _loo_error(fit, loss):
    """Exact leave-one-out error in closed form (Rippa's rule)."""
    return _mean_over_points(losses_per_column(loss, fit.y, fit.loo), fit.points)


def _gcv(fit, loss):
    """Generalized cross-validation (squared by definition, all samples)."""
    return gcv_score(fit.y, fit.fitted, fit.w, fit.dof, fit.rhos)


def _reml(fit, loss):
    """Negative restricted log-likelihood (:func:`._criteria.reml_criterion`).

    Noise variance profiled out per target, averaged over targets; the loss
    does not enter. The pure error of merged duplicates is the samples'
    weighted RSS minus the distinct sites' at the smallest rho of the path
    (where the sites' part is smallest).
    """
    sp = fit.spectral
    m = sp.R.shape[-1]
    n = int(np.count_nonzero(fit.w > 0))
    if n <= m or fit.rhos.size == 0:
        return np.full(fit.rhos.size, np.nan)
    r0 = np.zeros(fit.y.shape[1])
    if fit.y.shape[0] != fit.y_groups.shape[0]:
        j = int(np.argmin(fit.rhos))
        resid = fit.y - fit.fitted[:, j, :]
        samples = np.einsum("i,it->t", fit.w, resid * resid)
        sites = weighted_rss(sp.ev, sp.beta, fit.rhos[j : j + 1])[0]
        r0 = np.maximum(samples - sites, 0.0)
    v = reml_criterion(sp.ev, sp.beta, fit.rhos, n_samples=n, n_null=m, r0=r0)
    return v.mean(axis=-1)


@dataclass(frozen=True)
class Criterion:
    """One error criterion of the rho path.

    Attributes
    ----------
    name : str
        The value of ``criterion=`` that selects by it.
    column : str
        Its ``cv_results_`` column (ranked as ``rank_<column>``).
    role : {"select", "estimate"}
        ``"select"``: it may choose rho; ``"estimate"``: reported and ranked
        but never used to choose (the training error would always choose the
        interpolant).
    source : {"bootstrap", "full", "path"}
        ``"bootstrap"``: from the out-of-bag losses of bootstrap fits;
        ``"full"``: from the all-data fit's predictions (both for any
        estimator, as in ``BootstrapLOOSearchCV``); ``"path"``: closed form
        from the all-data decomposition of a linear smoother (its hat
        matrix), which a general estimator does not have.
    compute : callable or None
        ``compute(fit: FullPathFit, loss) -> ndarray (R,)``: how the rho path
        computes a ``"full"`` or ``"path"`` criterion (``None`` for the
        bootstrap ones, which come from :func:`~._bootstrap.summarize`).
    lower_is_better : bool
        Every criterion here is an error: lower is better.
    nan_rank : str
        How an undefined value ranks: ``"last"`` (after every defined value;
        NaN never chooses rho, e.g. GCV at ``rho = 0``).
    """

    name: str
    column: str
    role: str
    source: str
    compute: Callable | None = None
    lower_is_better: bool = True
    nan_rank: str = "last"


#: The one criterion table: ``criterion=`` name -> :class:`Criterion`.
#: ``ThinPlateSplineCV`` accepts every ``"select"`` entry;
#: ``BootstrapLOOSearchCV`` those with ``source`` ``"bootstrap"`` or ``"full"``
#: (the ``"path"`` ones need a linear smoother's hat matrix);
#: ``LocalTPSSmoother`` a subset of the ``"select"`` entries. Every entry is
#: ranked in ``cv_results_`` where it is computed.
CRITERIA = {
    c.name: c
    for c in (
        Criterion("bootstrap_loo", "bootstrap_loo_error", "select", "bootstrap"),
        Criterion("632", "error_632", "select", "bootstrap"),
        Criterion("632plus", "error_632plus", "select", "bootstrap"),
        Criterion("split_mean", "split_mean_error", "select", "bootstrap"),
        Criterion("loo", "loo_error", "select", "path", _loo_error),
        Criterion("gcv", "gcv", "select", "path", _gcv),
        Criterion("reml", "reml", "select", "path", _reml),
        Criterion("training", "training_error", "estimate", "full", _training_error),
    )
}


ALL_SOURCES = ("bootstrap", "full", "path")

#: What any estimator's bootstrap and all-data fits give (no hat matrix).
GENERAL_SOURCES = ("bootstrap", "full")


def criterion_names(*, sources=ALL_SOURCES):
    """Names of the criteria that may choose rho, from the given sources."""
    return [c.name for c in CRITERIA.values() if c.role == "select" and c.source in sources]


def criterion_columns(*, sources=ALL_SOURCES):
    """``cv_results_`` columns of every criterion (both roles) from the given sources."""
    return [c.column for c in CRITERIA.values() if c.source in sources]


def rank_errors(values):
    """Ranks (1 = best, ties share the lowest rank), NaN ranked last."""
    values = np.asarray(values, dtype=float)
    nan = np.isnan(values)
    v = np.where(nan, np.inf, values).reshape(-1)
    # "min" ranking: 1 + the number of strictly smaller values (as
    # scipy.stats.rankdata(method="min"), without its per-call overhead)
    ranks = (np.searchsorted(np.sort(v), v, side="left") + 1).astype(np.int32)
    ranks[nan] = np.int32(np.count_nonzero(~nan) + 1)
    return ranks


def best_index(values, name):
    """Index of the best value (NaN never chosen); ``ValueError`` if all are NaN."""
    values = np.asarray(values, dtype=float)
    if values.size == 0 or np.all(np.isnan(values)):
        raise ValueError(
            f"criterion {name!r} is undefined on every candidate of the grid (NaN at every "
            "rho). Typically the fits interpolate the data whatever rho, e.g. with no more "
            "distinct points than the polynomial has terms (nothing is left to estimate the "
            "error from), or GCV on a grid of rho = 0 only; use more points, a lower degree, "
            "positive rhos or another criterion."
        )
    return int(np.nanargmin(values))


def one_se_index(values, point_errors, rhos, name):
    """The "1-SE rule": index of the largest rho within one standard error of the minimum.

    ``values`` ``(R,)`` is the criterion along ``rhos`` and ``point_errors``
    ``(N, R)`` its per-point terms (NaN where a point has none, e.g. never
    out of bag). The standard error is that of the mean of the per-point
    terms at the minimum, ``std(ddof=1) / sqrt(n)`` over its finite terms.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf._core._rho_cv import one_se_index
    >>> pe = np.array([[1.0, 1.1, 3.0], [3.0, 3.1, 5.0]])
    >>> one_se_index(pe.mean(axis=0), pe, np.array([0.1, 1.0, 10.0]), "loo")
    1
    """
    j = best_index(values, name)
    terms = point_errors[:, j]
    terms = terms[np.isfinite(terms)]
    se = np.std(terms, ddof=1) / np.sqrt(terms.size) if terms.size > 1 else 0.0
    values = np.asarray(values, dtype=float)
    with np.errstate(invalid="ignore"):
        ok = np.flatnonzero(values <= values[j] + se)
    return int(ok[np.argmax(np.asarray(rhos)[ok])])


class RhoPathResult(NamedTuple):
    """Every criterion of one smoothing problem along a rho grid.

    Shapes with ``N`` samples, ``R`` rhos, ``t`` targets and ``B`` splits.

    Attributes
    ----------
    rhos : ndarray (R,)
        The grid, in the units of ``X``.
    errors : dict of str -> ndarray (R,)
        One entry per :data:`CRITERIA` column, plus ``no_information_error``
        and ``relative_overfitting_rate``; the bootstrap columns are NaN when
        no splits were given.
    effective_dof : ndarray (R,)
        ``trace(H)`` of the all-data fit.
    fitted_values : ndarray (N, R, t)
        The all-data fit at every sample.
    rcond : ndarray (R,)
        Reciprocal condition number of the all-data system at each rho
        (``(ev_min + rho) / (ev_max + rho)`` of the projected kernel matrix;
        0 where numerically singular).
    oob : OOBAccumulator or None
        Out-of-bag losses of the splits (``None`` without splits):
        ``oob.point_errors()`` ``(N, R)``, ``oob.counts`` ``(N,)``,
        ``oob.split_errors`` ``B x (R,)``.
    n_splits : int
        ``B`` (0 without splits).
    size_scaled : bool
        Whether bootstrap set ``b`` was fitted with ``rho * n_b / N``.
    loo_point_errors : ndarray (N, R) or None
        The exact leave-one-out loss of each sample (mean over targets),
        ``None`` where the path does not hold per-sample terms (the
        rank-reduced path streams their sums).
    """

    rhos: np.ndarray
    errors: dict
    effective_dof: np.ndarray
    fitted_values: np.ndarray
    rcond: np.ndarray
    oob: OOBAccumulator | None
    n_splits: int
    size_scaled: bool
    loo_point_errors: np.ndarray | None = None

    @property
    def point_errors(self):
        """Mean out-of-bag loss per sample and rho ``(N, R)``, or ``None``."""
        return None if self.oob is None else self.oob.point_errors()


def path_result(
    rhos,
    errors,
    *,
    effective_dof,
    fitted_values,
    rcond,
    n_samples,
    splits,
    pieces,
    size_scaling,
    loo_point_errors=None,
):
    """The :class:`RhoPathResult` of one evaluation, bootstrap columns included.

    ``errors`` holds the closed-form columns plus ``training_error`` and
    ``no_information_error``; the bootstrap columns (Eq. 7, .632, .632+, split
    mean) are added from the out-of-bag ``(test, losses)`` ``pieces`` of the
    bootstrap fits over ``splits``, or NaN when there are no splits (``splits``
    and ``pieces`` None). Serves the
    exact path and the rank-reduced one.
    """
    acc = None
    if splits is None:
        for key in BOOTSTRAP_COLUMNS:
            errors[key] = np.full(rhos.size, np.nan)
    else:
        acc = OOBAccumulator(n_samples, rhos.size)
        for test, losses in pieces:
            acc.add(test, losses)
        s = summarize(acc, errors["training_error"], errors["no_information_error"])
        for key in BOOTSTRAP_COLUMNS:
            errors[key] = s[key]
    return RhoPathResult(
        rhos=rhos,
        errors=errors,
        effective_dof=effective_dof,
        fitted_values=fitted_values,
        rcond=rcond,
        oob=acc,
        n_splits=0 if splits is None else len(splits),
        size_scaled=bool(size_scaling) and splits is not None,
        loo_point_errors=loo_point_errors,
    )


class RhoPath:
    """The all-data decomposition of one smoothing problem, for any rho grid.

    Exact duplicate rows of ``X`` are merged into distinct locations (their
    weights summed); coordinates are shifted and scaled as in the regressor
    (``scale``), so a rho in the units of ``X`` is ``rho / scale**2`` inside.

    Parameters
    ----------
    X : ndarray of shape (N, d)
    y : ndarray of shape (N, t)
    w : ndarray of shape (N,)
        Non-negative sample weights, one positive at least.
    degree : int
    locations, group_of : ndarray, optional
        The distinct rows of ``X`` and the sample -> row map, when the caller
        has them already (``unique_rows(X)`` otherwise).

    Raises
    ------
    ValueError
        When every weight is zero, or the positive-weight points do not
        determine the polynomial.
    """

    def __init__(self, X, y, w, degree, *, locations=None, group_of=None):
        if locations is None:
            locations, group_of = unique_rows(X)
        Xu = locations
        trivial = Xu.shape[0] == X.shape[0] and bool(np.all(w == 1.0))
        wg = np.bincount(group_of, weights=w, minlength=Xu.shape[0])
        fitted = wg > 0
        if not fitted.any():
            raise ValueError("sample_weight is zero for every sample; one must be positive.")
        norm = normalize(Xu[fitted])
        Xn = norm.apply(Xu)
        check_unisolvent(Xn[fitted], degree)
        powers = polynomial_powers(X.shape[1], degree)
        self.degree = degree
        self.scale = norm.scale
        self.data = Grouped(
            tps_kernel(Xn), polynomial_matrix(Xn, powers), group_of, y, w, trivial, degree
        )
        self._wg = wg
        self._fitted = fitted
        self._idx = np.flatnonzero(fitted)
        G = wg.size
        self._yg = group_sums(group_of, w, y, G)[1][self._idx]
        unit = bool(np.all(wg[self._idx] == 1.0))
        self._d = np.ones(self._idx.size) if unit else np.sqrt(wg[self._idx])
        K = self.data.K if self._idx.size == G else self.data.K[np.ix_(self._idx, self._idx)]
        self.spectral = decompose(K, self.data.P[self._idx], self._yg, None if unit else self._d)

    def default_grid(self, n_rhos):
        """A scale-free grid of ``n_rhos`` rhos (units of ``X``); see ``rho_grid_from_spectrum``."""
        return self.to_user_units(rho_grid_from_spectrum(self.spectral.ev, n_rhos))

    def to_user_units(self, rhos_n):
        """Normalized rhos in the units of ``X`` (:func:`~._fit.rho_to_user`)."""
        return rho_to_user(rhos_n, self.scale)

    def to_normalized_units(self, rhos):
        """Rhos in the units of ``X`` normalized (:func:`~._fit.rho_to_normalized`)."""
        return rho_to_normalized(rhos, self.scale)

    def rcond(self, rhos_n):
        """Reciprocal condition number of ``G + rho I`` for each (normalized) rho."""
        ev = self.spectral.ev
        if ev.size == 0:
            return np.ones(np.size(rhos_n))
        top = np.abs(ev).max() + rhos_n
        low = ev.min() + rhos_n
        with np.errstate(divide="ignore", invalid="ignore"):
            rc = np.where(top > 0, np.maximum(low, 0.0) / top, 0.0)
        return np.where(rc <= singular_tolerance(ev.size), 0.0, rc)

    def full_fit(self, rhos_n):
        """The :class:`FullPathFit` for rhos in normalized units."""
        data = self.data
        sp = self.spectral
        pf = path_fit_criteria(sp, self._yg, rhos_n)
        G = self._wg.size
        if self._idx.size == G:
            S, L = pf.fitted, pf.loo
        else:  # zero-weight locations: predicted by the fit, never left out
            rest = np.flatnonzero(~self._fitted)
            a = path_polynomial(sp, pf.coef)
            Kq = data.K[np.ix_(rest, self._idx)]
            S = np.empty((G,) + pf.fitted.shape[1:])
            S[self._idx] = pf.fitted
            S[rest] = path_predict(sp, pf.coef, a, Kq, data.P[rest])
            L = S.copy()
            L[self._idx] = pf.loo
        g = data.group_of
        return FullPathFit(data.y, data.w, S[g], L[g], pf.dof, rhos_n, sp, self._yg, self._d)

    def evaluate(self, rhos, *, loss="absolute", splits=None, size_scaling=False, n_jobs=None):
        """Every criterion along ``rhos`` (units of ``X``).

        Parameters
        ----------
        rhos : ndarray of shape (R,)
        loss : str or callable
        splits : list of (train, test) or None
            Bootstrap splits (sample indices); ``None`` skips the bootstrap
            fits and leaves the bootstrap columns NaN.
        size_scaling : bool
            Fit split ``b`` with ``rho * len(train_b) / N``.
        n_jobs : int or None
            joblib workers over the bootstrap fits (see
            :func:`~._path.bootstrap_paths`).

        Returns
        -------
        RhoPathResult
        """
        rhos = np.asarray(rhos, dtype=float).reshape(-1)
        rhos_n = self.to_normalized_units(rhos)
        fit = self.full_fit(rhos_n)
        errors = {
            c.column: np.asarray(c.compute(fit, loss), dtype=float)
            for c in CRITERIA.values()
            if c.compute is not None
        }
        gamma = no_information_error(loss, fit.y, np.transpose(fit.fitted, (0, 2, 1)))
        errors["no_information_error"] = np.atleast_1d(gamma)
        pieces = None
        if splits is not None:
            pieces = bootstrap_path(
                self.data, splits, rhos_n, loss, size_scaling=size_scaling, n_jobs=n_jobs
            )
        return path_result(
            rhos,
            errors,
            effective_dof=fit.dof,
            fitted_values=fit.fitted,
            rcond=self.rcond(rhos_n),
            n_samples=self.data.y.shape[0],
            splits=splits,
            pieces=pieces,
            size_scaling=size_scaling,
            loo_point_errors=_loo_point_errors(fit, loss),
        )
