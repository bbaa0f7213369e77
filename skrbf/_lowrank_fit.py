"""Estimator-side glue of the rank-reduced thin plate spline (``n_basis=k``).

:class:`~skrbf.ThinPlateSplineRegressor` and :class:`~skrbf.ThinPlateSplineCV`
call these functions when ``n_basis`` or ``centers`` is given; the numerical
work is in :mod:`skrbf._core._lowrank`.
"""

import warnings
from numbers import Integral
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree
from sklearn.utils import check_array, check_random_state
from sklearn.utils.validation import validate_data

from ._core import _lowrank as lr
from ._core._fit import (
    TPSFit,
    check_unisolvent,
    coefficients_in_original_units,
    normalize,
    rho_to_normalized,
    rho_to_user,
)
from ._core._fit import unique_rows as _unique_rows
from ._core._kernel import n_polynomial_terms, polynomial_powers
from ._core._memory import memory_budget
from ._core._tolerances import RCOND_WARN
from ._input import _check_y, _numeric_y, check_sample_weight
from .exceptions import ConditioningWarning

__all__ = [
    "CANDIDATES_PER_BASIS",
    "HOLD_DESIGN_BYTES",
    "MAX_CANDIDATES",
    "MIN_CANDIDATES",
    "ONE_PASS_CRITERIA",
    "KCheck",
    "LowRankProblem",
    "binned_problem",
    "check_discretize",
    "check_one_pass",
    "default_bins",
    "discretize_grid",
    "fit_at_rho",
    "k_check",
    "k_check_rows",
    "lowrank_basis",
    "n_candidates",
    "prepare_binned",
    "prepare_k_check",
    "prepare_lowrank",
    "stream_update",
    "validate_lowrank_input",
]

#: The N x k design is held in memory (for the second pass over the rows and
#: the bootstrap sets) when it takes at most this many bytes and a quarter of
#: skrbf's memory budget (:mod:`._core._memory`); otherwise it is recomputed
#: chunk by chunk.
HOLD_DESIGN_BYTES = 256 * 2**20
#: Candidate centres per basis function of the eigen-truncated basis, ...
CANDIDATES_PER_BASIS = 2
#: ... at least this many (but at most 4 per basis function) ...
MIN_CANDIDATES = 200
#: ... and at most this many (the eigendecomposition is cubic).
MAX_CANDIDATES = 2000
#: With criterion "gcv" or "reml", the row-based columns of ``cv_results_``
#: are computed only up to this many samples (NaN beyond): the pass costs
#: about what the data factor does and those criteria do not need it.
ROW_PASS_MAX = 5000
#: Rows used by the k-check (a random subsample beyond this).
K_CHECK_ROWS = 5000
#: Criteria computed from the data factor alone, in one pass over the data
#: (what ``partial_fit`` can offer): the rest need the rows again.
ONE_PASS_CRITERIA = ("gcv", "reml")
NEEDS_THE_DATA = (
    "criterion={criterion!r} needs the whole data again (exact leave-one-out and "
    "the training error make a second pass over the rows; the bootstrap criteria "
    "refit every bootstrap set), but {where}. Use criterion='gcv' or "
    "criterion='reml' (the effective dof is reported too), or fit in-memory arrays."
)
STREAM_KEEPS = "partial_fit sees each batch once and keeps only the k x k data factor"


def check_one_pass(criterion, where=STREAM_KEEPS):
    """``ValueError`` unless ``criterion`` is computed from the data factor alone."""
    if criterion not in ONE_PASS_CRITERIA:
        raise ValueError(NEEDS_THE_DATA.format(criterion=criterion, where=where))


def validate_lowrank_input(estimator, X, y, sample_weight, *, reset=True):
    """Validate ``(X, y, sample_weight)`` without merging duplicates.

    The same checks and messages as :func:`skrbf._input.prepare_fit_input`
    (duplicates need no merging here: repeated rows add the same terms to
    the data factor). Returns ``X``, 2-D ``y``, ``w`` and whether ``y`` was
    1-D; zero-weight samples are kept.
    """
    X, y = validate_data(
        estimator, X, _check_y(y), reset=reset, multi_output=True, y_numeric=True,
        dtype=np.float64,
    )  # fmt: skip
    y = _numeric_y(np.asarray(y))
    w = check_sample_weight(sample_weight, X)
    y_1d = y.ndim == 1
    return X, (y.reshape(-1, 1) if y_1d else y), w, y_1d


def _check_n_basis(n_basis, m, degree, d):
    if n_basis is None:
        return None
    if not isinstance(n_basis, Integral) or isinstance(n_basis, bool) or n_basis <= m:
        raise ValueError(
            f"n_basis must be an integer greater than the {m} polynomial terms of "
            f"degree={degree} in {d} dimension(s), or None for the exact spline; "
            f"got n_basis={n_basis!r}."
        )
    return int(n_basis)


class LowRankProblem(NamedTuple):
    """Everything one rank-reduced fit needs, built once per ``fit``."""

    basis: lr.Basis
    source: lr.RowSource
    pencil: lr.Pencil
    norm: object
    powers: np.ndarray
    centers: np.ndarray  # original coordinates
    n_basis: int
    factor: object = None  # the streamed data factor (for partial_fit)
    check: object = None  # (RowSource, RandomState state): k-check rows drawn already (Dask)
    cells: object = None  # BinnedDesign of a discretized fit (the source's rows are cells)


class BinnedDesign(NamedTuple):
    """What a discretized fit was computed from: the grid, its bins and occupied cells."""

    grid: lr.Grid
    bins: int
    n_cells: int
    keys: np.ndarray  # the occupied cells' ids, sorted (the rows of the source)


def prepare_lowrank(X, y, w, *, degree, n_basis, centers, random_state, hold=None):
    """Centres, basis, streamed factor and pencil of a rank-reduced fit.

    ``X (N, d)``, ``y (N, t)``, ``w (N,)`` validated (zero weights allowed).
    The normalisation and the centres are computed from the rows with
    positive weight only, deterministically given ``random_state``.

    Raises
    ------
    ValueError
        For ``n_basis`` not above the polynomial size, ``centers`` of the
        wrong shape or not determining the polynomial, more basis functions
        than given centres, or data that do not determine the polynomial.
    """
    pos = w > 0
    Xp = X if pos.all() else X[pos]
    norm = normalize(Xp)
    basis, powers, C_orig = lowrank_basis(
        lambda idx: Xp if idx is None else Xp[idx], Xp.shape[0], X.shape[1], norm,
        degree=degree, n_basis=n_basis, centers=centers, random_state=random_state,
    )  # fmt: skip
    Xn = norm.apply(X)
    if hold is None:
        budget = memory_budget()
        limit = HOLD_DESIGN_BYTES if budget is None else min(HOLD_DESIGN_BYTES, budget // 4)
        hold = 8 * X.shape[0] * basis.n_basis <= limit
    source = lr.RowSource(basis, Xn, y, w, hold=hold)
    factor = lr.accumulate(source)
    pc = lr.pencil(factor, basis)
    return LowRankProblem(basis, source, pc, norm, powers, C_orig, basis.n_basis, factor)


#: ``discretize="auto"``: ``ceil(BINS_PER_SQRT_K * sqrt(n_basis))`` bins along
#: the widest axis (see :ref:`large_n` for the measurement behind it).
BINS_PER_SQRT_K = 12.0
DISCRETIZE_NEEDS_N_BASIS = (
    "discretize={discretize!r} rounds the points onto a grid for the rank-reduced "
    "spline; set n_basis=k (or centers). The exact spline (n_basis=None) has one "
    "basis function per point and is not discretized."
)
DISCRETIZE_ONE_PASS = (
    "criterion={criterion!r} needs the rows themselves ({what}), which a "
    "discretized fit (discretize={discretize!r}) replaces by per-cell sums{where}. "
    "Use criterion='gcv' or criterion='reml'{loo}, or discretize=None."
)
#: The criteria of a discretized fit in memory (exact leave-one-out leaves a
#: cell out with all its rows) and on dask arrays (one pass).
DISCRETIZE_CRITERIA = ("gcv", "reml", "loo")
#: The parameters a ``partial_fit`` stream is built with (basis, polynomial,
#: the centres' draw): changing one between batches is a ``ValueError``.
STREAM_PARAMS = ("degree", "n_basis", "centers", "discretize", "random_state")


def _frozen(name, value):
    """A parameter's value as a stream remembers it (arrays copied)."""
    if name == "centers" and value is not None:
        return np.array(value, dtype=float, copy=True)
    return value


def _same(name, old, new):
    if name == "centers" and (old is None or new is None):
        return old is None and new is None
    if name == "centers":
        try:
            new = np.asarray(new, dtype=float)
        except (TypeError, ValueError):
            return False
        return old.shape == new.shape and bool(np.array_equal(old, new))
    if name == "random_state" and not (new is None or isinstance(new, Integral)):
        return old is new  # a generator instance: the same object
    return bool(old == new)


def _shown(name, value):
    if value is None:
        return "None"
    return f"an array of shape {np.shape(value)}" if name == "centers" else repr(value)


def stream_params(estimator):
    """The :data:`STREAM_PARAMS` of ``estimator`` at its first ``partial_fit``."""
    return {n: _frozen(n, getattr(estimator, n)) for n in STREAM_PARAMS}


def check_stream_params(estimator, saved):
    """``ValueError`` naming a :data:`STREAM_PARAMS` entry changed since ``saved``.

    The stream's basis, polynomial part and data factor were built with the
    first call's values; a later ``partial_fit`` cannot honour new ones.
    """
    for name in STREAM_PARAMS:
        value = getattr(estimator, name)
        if not _same(name, saved[name], value):
            raise ValueError(
                f"{name} changed since the first partial_fit of this stream (from "
                f"{_shown(name, saved[name])} to {_shown(name, value)}); the basis "
                "and the data factor were built with the first value. Call fit on all "
                "the data, or start a new stream: partial_fit on a fresh estimator "
                "(sklearn.base.clone) or after fit."
            )


DISCRETIZE_STREAM = (
    "partial_fit does not support discretize={discretize!r}: the grid and the cell "
    "sites (weighted centroids) are defined by all the data, which partial_fit never "
    "sees at once. Use fit (in memory, or on a dask array, whose chunks are reduced "
    "to per-cell sums on the workers), or discretize=None."
)


def is_rank_reduced(estimator):
    """Whether ``estimator``'s parameters ask for the rank-reduced spline.

    ``n_basis`` or ``centers`` set (on :class:`~skrbf.ThinPlateSplineRegressor`
    and :class:`~skrbf.ThinPlateSplineCV`); otherwise the exact spline, one
    basis function per distinct point.

    Examples
    --------
    >>> from skrbf import ThinPlateSplineRegressor as R
    >>> from skrbf._lowrank_fit import is_rank_reduced
    >>> is_rank_reduced(R()), is_rank_reduced(R(n_basis=50)), is_rank_reduced(R(centers=[[0, 0]]))
    (False, True, True)
    """
    return estimator.n_basis is not None or estimator.centers is not None


def check_discretize(discretize, n_basis, centers, criterion=None, *, dask=False):
    """``ValueError`` when ``discretize`` cannot serve this fit; returns it.

    In memory the criteria :data:`DISCRETIZE_CRITERIA`; on dask arrays
    (``dask=True``) the one-pass ones.
    """
    if discretize is None:
        return None
    if n_basis is None and centers is None:
        raise ValueError(DISCRETIZE_NEEDS_N_BASIS.format(discretize=discretize))
    allowed = ONE_PASS_CRITERIA if dask else DISCRETIZE_CRITERIA
    if criterion is not None and criterion not in allowed:
        boot = criterion not in ("loo", "training")
        raise ValueError(
            DISCRETIZE_ONE_PASS.format(
                criterion=criterion,
                discretize=discretize,
                what="the bootstrap sets are sets of samples"
                if boot
                else "exact leave-one-out and the training error per sample",
                where="" if boot else " on dask arrays",
                loo="" if dask else " (or 'loo', which leaves a cell out)",
            )
        )
    return discretize


def default_bins(k):
    """``discretize="auto"``: bins along the widest axis for ``k`` basis functions."""
    return int(np.ceil(BINS_PER_SQRT_K * np.sqrt(k)))


def discretize_grid(lo, hi, discretize, n_basis, centers):
    """``(grid, bins)``: the grid of ``discretize`` on the box ``[lo, hi]``.

    ``bins`` along the widest axis (:func:`default_bins` of ``n_basis``, or
    of the number of ``centers``, for ``"auto"``;
    :func:`~skrbf._core._lowrank.make_grid`); the same in memory and on dask
    arrays.
    """
    if discretize == "auto":
        bins = default_bins(n_basis if n_basis is not None else len(centers))
    else:
        bins = int(discretize)
    return lr.make_grid(lo, hi, bins), bins


def prepare_binned(X, y, w, *, degree, n_basis, centers, random_state, discretize):
    """The problem of a discretized rank-reduced fit of in-memory ``(X, y, w)``.

    The grid spans the rows with positive weight (:func:`_core._lowrank.make_grid`
    with the bins of ``discretize``); see :func:`binned_problem`.
    """
    pos = w > 0
    Xp = X if pos.all() else X[pos]
    grid, bins = discretize_grid(*lr.column_range(Xp), discretize, n_basis, centers)
    cells = lr.cell_stats(grid, X, y, w)
    return binned_problem(
        grid, bins, cells, degree=degree, n_basis=n_basis, centers=centers,
        random_state=random_state,
    )  # fmt: skip


def binned_problem(grid, bins, cells, *, degree, n_basis, centers, random_state):
    """The rank-reduced problem of the data with every point replaced by its cell's site.

    ``cells`` (:class:`~skrbf._core._lowrank.Cells`, rows of positive weight)
    give each occupied cell its site ``s_c`` (the weighted centroid of its
    points), summed weight ``W_c``, weighted mean target ``ybar_c`` and sum
    of squares ``m2_c`` about it. The fit is the ordinary rank-reduced fit of
    the rows ``(s_c(i), y_i, w_i)``: its Gram is ``sum_c W_c z(s_c) z(s_c)^T``,
    its ``Z^T W y`` is ``sum_c W_c ybar_c z(s_c)``, and the residual sums of
    squares gain the pure error ``sum_c m2_c``; ``n`` stays the number of
    rows. The normalisation is that of the replaced rows, and the centres are
    chosen among the distinct sites (by position in cell order, as among the
    rows of an ordinary fit), so the design is evaluated once per occupied
    cell and nothing depends on the order or chunking of the rows.
    """
    sites = lr.cell_sites(grid, cells)
    ybar = lr.cell_means(cells)
    norm = normalize(sites, counts=cells.count)
    d = sites.shape[1]
    basis, powers, C_orig = lowrank_basis(
        lambda idx: sites if idx is None else sites[idx], sites.shape[0], d, norm,
        degree=degree, n_basis=n_basis, centers=centers, random_state=random_state,
    )  # fmt: skip
    budget = memory_budget()
    limit = HOLD_DESIGN_BYTES if budget is None else min(HOLD_DESIGN_BYTES, budget // 4)
    hold = 8 * sites.shape[0] * basis.n_basis <= limit
    source = lr.RowSource(basis, norm.apply(sites), ybar, cells.w, hold=hold)
    factor = lr.accumulate(source)
    # tri=None: the triangle no longer holds r0, so it is not for merging
    factor = factor._replace(
        r0=factor.r0 + cells.m2.sum(axis=0), n=int(cells.count.sum()), tri=None
    )
    pc = lr.pencil(factor, basis)
    info = BinnedDesign(grid, int(bins), int(sites.shape[0]), cells.key)
    return LowRankProblem(
        basis, source, pc, norm, powers, C_orig, basis.n_basis, factor, cells=info
    )


def n_candidates(k):
    """Candidate centres of the eigen-truncated basis with ``k`` functions.

    ``CANDIDATES_PER_BASIS * k``, at least ``MIN_CANDIDATES`` (but at most
    ``4 k``) and at most ``MAX_CANDIDATES``; see :ref:`large_n` for the
    measurement behind it.
    """
    n = max(int(CANDIDATES_PER_BASIS * k), min(4 * k, MIN_CANDIDATES))
    return max(k, min(n, MAX_CANDIDATES))


def lowrank_basis(rows, n_pos, d, norm, *, degree, n_basis, centers, random_state):
    """The basis of a rank-reduced fit from the rows with positive weight.

    ``rows(idx)`` returns the rows (original coordinates) at positions
    ``idx`` (a sorted index array, or ``None`` for all) among the ``n_pos``
    rows with positive weight; only a random pool of ``8 x`` the candidates
    is read, so the same function serves in-memory, streamed and Dask data,
    and the centres do not depend on any chunking: the pool is drawn from
    ``random_state`` by position, its distinct rows are normalised by the
    pool's own :func:`normalize` for the farthest-point choice, and the
    centres are those rows as given. ``norm`` is the data's normalisation
    (the basis lives in its coordinates).

    Returns
    -------
    basis : Basis
    powers : ndarray of shape (m, d)
    centers : ndarray of shape (n_centers, d), original coordinates
    """
    m = n_polynomial_terms(d, degree)
    k = _check_n_basis(n_basis, m, degree, d)
    powers = polynomial_powers(d, degree)
    rng = check_random_state(random_state)
    if centers is not None:
        C = check_array(centers, dtype=np.float64, input_name="centers")
        if C.shape[1] != d:
            raise ValueError(
                f"centers must have shape (n_centers, {d}) like X; got shape {C.shape}."
            )
        C_orig = _unique_rows(C)[0]
        Cn = norm.apply(C_orig)
        if Cn.shape[0] < C.shape[0]:
            warnings.warn(
                f"centers has {C.shape[0] - Cn.shape[0]} duplicate rows; they were merged.",
                UserWarning,
                stacklevel=4,
            )
        check_unisolvent(Cn, degree, what="centers")
        if k is None:
            k = Cn.shape[0]
        if k > Cn.shape[0]:
            raise ValueError(
                f"n_basis={k} is larger than the {Cn.shape[0]} distinct centers given; "
                "use n_basis <= len(centers) (a smaller n_basis truncates the basis on them)."
            )
    else:
        n_cand = n_candidates(k)
        size = 8 * n_cand
        if size >= n_pos:
            Xd = _unique_rows(rows(None))[0]
        else:
            Xd = _unique_rows(rows(np.sort(rng.choice(n_pos, size=size, replace=False))))[0]
            if Xd.shape[0] < n_cand:
                Xd = _unique_rows(rows(None))[0]
        Xs = normalize(Xd).apply(Xd)  # the pool's own frame: the same for every chunking
        check_unisolvent(Xs, degree)
        if k > Xd.shape[0]:
            warnings.warn(
                f"n_basis={k} is larger than the {Xd.shape[0]} distinct points with "
                f"positive weight; using n_basis={Xd.shape[0]} (the exact spline).",
                UserWarning,
                stacklevel=4,
            )
            k = Xd.shape[0]
        n_cand = min(n_cand, Xd.shape[0])
        C_orig = Xd[lr.select_centers(Xs, n_cand, rng)]
        Cn = norm.apply(C_orig)
    return lr.make_basis(Cn, powers, k), powers, C_orig


def fit_at_rho(prob, rho_n):
    """The spline at one rho (normalised units) as regressor fields.

    Returns a dict with the fields of the regressor's fitted state
    (``centers_n``, ``coef_n``, ``poly_coef_n``, ``centers``, ``shift``,
    ``scale``, ``powers``, ``rcond``, ``rbf_coef``, ``poly_coef``) and
    ``effective_dof``.
    """
    pf = lr.path(prob.pencil, np.array([rho_n]))
    lam, a = lr.spline_coefficients(prob.basis, pf.theta[:, 0, :])
    fit = TPSFit(lam, a, float(pf.rcond[0]), "lowrank")
    norm = prob.norm
    rbf, poly = coefficients_in_original_units(fit, prob.basis.centers, norm, prob.powers)
    return {
        "centers_n": prob.basis.centers,
        "coef_n": lam,
        "poly_coef_n": a,
        "centers": prob.centers,
        "shift": norm.shift,
        "scale": norm.scale,
        "powers": prob.powers,
        "rcond": float(pf.rcond[0]),
        "rbf_coef": rbf,
        "poly_coef": poly,
        "effective_dof": float(pf.dof[0]),
        "path": pf,
    }


def warn_conditioning(rcond, rho, stacklevel=3):
    """The rank-reduced :class:`ConditioningWarning` below ``RCOND_WARN``."""
    if rcond < RCOND_WARN:
        warnings.warn(
            f"The rank-reduced thin plate spline system at rho={rho:g} is "
            f"ill-conditioned (rcond ~ {rcond:.1e}); directions below the rounding "
            "level were dropped (minimum-norm solution). Use rho > 0 or fewer basis "
            "functions.",
            ConditioningWarning,
            stacklevel=stacklevel,
        )


def k_check_rows(n_pos, random_state):
    """Positions (among the ``n_pos`` rows of positive weight) the k-check reads.

    ``None`` (all) up to ``K_CHECK_ROWS``, else a sorted random subsample;
    returns ``(positions, rng)`` with the generator after the draw (it then
    draws the permutations).
    """
    rng = check_random_state(random_state)
    if n_pos <= K_CHECK_ROWS:
        return None, rng
    return np.sort(rng.choice(n_pos, K_CHECK_ROWS, replace=False)), rng


def k_check(prob, pf, j, random_state=None, n_permutations=200):
    """mgcv-style check that ``n_basis`` was large enough.

    On at most ``K_CHECK_ROWS`` rows (a random subsample), the k-index is
    the mean squared difference of the residuals of nearest-neighbour
    points divided by twice their variance: about 1 when the residuals
    hold no spatial pattern, below 1 when smooth structure was left in them
    (``k`` too small or ``rho`` too large). The p-value is the fraction of
    random permutations of the residuals with a k-index at or below it.
    ``adequate`` is False when the effective dof exceeds 90% of ``n_basis``
    while the k-index is below 1 with p < 0.05: then increase ``n_basis``
    (e.g. double it) and compare.

    Returns
    -------
    dict
        ``n_basis``, ``effective_dof``, ``k_index``, ``p_value``,
        ``adequate``.
    """
    return prepare_k_check(prob, pf, j, random_state, n_permutations).result()


def prepare_k_check(prob, pf, j, random_state=None, n_permutations=200):
    """The :func:`k_check` of the fit ``pf[j]``, as a :class:`KCheck` computed on first use.

    The rows are drawn (and, when the design is held, the fit at them taken)
    now; the residuals' nearest neighbours and the permutations wait for
    :meth:`KCheck.result`. The permutations come from the generator's
    state after the draw of the rows, so the result is the same whenever it
    is computed. With a ``RandomState`` instance (or ``None``: numpy's
    global one) the whole check is computed now, so the caller's generator
    advances at fit time as it always did.
    """
    if prob.check is not None:  # the rows were drawn (and gathered) already
        src, state = prob.check
        rows = np.arange(src.n)
        eager = False
    else:
        src = prob.source
        pos = np.flatnonzero(src.w > 0)
        sub, rng = k_check_rows(pos.size, random_state)
        rows = pos if sub is None else pos[sub]
        state = rng.get_state()
        eager = not isinstance(random_state, Integral)
    theta = pf.theta[:, j, :]
    if src.Z is not None:  # the design is held: the fit at the rows costs O(k) each
        fitted, check_src = lr.fitted_rows(src, theta, rows), None
    else:
        fitted = None
        check_src = lr.RowSource(src.basis, src.Xn[rows], src.y[rows], src.w[rows])
    kc = KCheck(
        src.Xn[rows], src.y[rows], fitted, check_src, theta, state, float(pf.dof[j]),
        prob.n_basis, n_permutations,
    )  # fmt: skip
    if eager:
        kc.result()
    return kc


class KCheck:
    """The inputs of one :func:`k_check` and, once computed, its result."""

    def __init__(self, X, y, fitted, source, theta, state, edf, n_basis, n_permutations):
        self.X, self.y, self.fitted, self.source, self.theta = X, y, fitted, source, theta
        self.state, self.edf, self.n_basis = state, edf, n_basis
        self.n_permutations = n_permutations
        self._result = None

    def result(self):
        """The k-check dict (computed once)."""
        if self._result is None:
            self._result = self._compute()
            self.X = self.y = self.fitted = self.source = self.theta = None  # not needed now
        return self._result

    def _compute(self):
        fitted = self.fitted
        if fitted is None:
            # the fit at one rho is the design times its coefficients
            fitted = lr.fitted_rows(self.source, self.theta)
        resid = (self.y - fitted).mean(axis=1)
        X = self.X
        nn = cKDTree(X).query(X, k=2)[1][:, 1]
        var = np.mean((resid - resid.mean()) ** 2)
        if var <= 0 or resid.size < 3:
            kidx, p = np.nan, np.nan
        else:
            rng = np.random.RandomState()
            rng.set_state(self.state)
            kidx = _k_index(resid, nn, var)
            # one permutation at a time: its few arrays stay in cache
            n_perm = self.n_permutations
            perm = np.array([_k_index(rng.permutation(resid), nn, var) for _ in range(n_perm)])
            p = float((1 + np.sum(perm <= kidx)) / (1 + n_perm))
        edf, k = self.edf, self.n_basis
        adequate = not (edf > 0.9 * k and np.isfinite(kidx) and kidx < 1.0 and p < 0.05)
        return {
            "n_basis": k, "effective_dof": edf, "k_index": kidx, "p_value": p,
            "adequate": adequate,
        }  # fmt: skip


def _k_index(resid, nn, var):
    """Half the mean squared difference of nearest-neighbour residuals over their variance."""
    d = resid - resid[nn]
    return float(0.5 * np.dot(d, d) / d.size / var)


class LowRankRhoPath:
    """The rank-reduced counterpart of :class:`skrbf._core._rho_cv.RhoPath`.

    The same interface (``scale``, ``default_grid``, ``evaluate`` returning
    a :class:`~skrbf._core._rho_cv.RhoPathResult`), so
    :class:`~skrbf.ThinPlateSplineCV` picks the path by ``n_basis`` and
    everything after (selection, refinement, ranking) is shared. The data
    are streamed once into the factor; the criteria of
    :data:`~skrbf._core._rho_cv.CRITERIA` are computed with the same
    definitions (the closed-form ones through a
    :class:`~skrbf._core._rho_cv.FullPathFit` of the rank-reduced fit), plus
    ``reml``. Without the row pass (``gcv`` or ``reml`` chosen and more than
    ``ROW_PASS_MAX`` samples) the row-based columns are NaN and
    ``fitted_values`` is ``None``.
    """

    def __init__(
        self, X, y, w, degree, *, n_basis, centers, random_state, criterion, prob=None,
        row_pass=None, discretize=None,
    ):  # fmt: skip
        self.X = X
        self.degree = degree
        self.discretize = check_discretize(discretize, n_basis, centers, criterion)
        # a pass over rows held elsewhere (dask chunks on the workers):
        # row_pass(pencil, path, loss) -> (training_error, loo_error)
        self.row_pass = row_pass
        # The row pass (training error, exact LOO, no-information error) is
        # O(N k R): made when the criterion needs it, or for small N; never
        # for streamed data (X is None: the rows are gone) or a discretized
        # fit (its rows are cells).
        self.rows = X is not None and (
            criterion not in ONE_PASS_CRITERIA or X.shape[0] <= ROW_PASS_MAX
        )
        self.y, self.w = y, w  # the rows (a discretized fit's source holds cells)
        if prob is None and discretize is not None:
            prob = prepare_binned(
                X, y, w, degree=degree, n_basis=n_basis, centers=centers,
                random_state=random_state, discretize=discretize,
            )  # fmt: skip
        elif prob is None:
            # without a second pass the design is not held (one pass, no copy)
            prob = prepare_lowrank(
                X, y, w, degree=degree, n_basis=n_basis, centers=centers,
                random_state=random_state, hold=None if self.rows else False,
            )  # fmt: skip
        self.prob = prob
        self.scale = self.prob.norm.scale
        self.random_state = random_state
        self.n_basis = n_basis
        self.centers = centers
        self._group_of = None
        self._cell_of = None

    @classmethod
    def streamed(
        cls, prob, degree, *, n_basis, centers, random_state, criterion, row_pass=None,
        discretize=None,
    ):  # fmt: skip
        """The path of a factor accumulated by ``partial_fit`` or on dask chunks.

        Without ``row_pass`` (``partial_fit``: no rows kept) only the
        one-pass criteria (:data:`ONE_PASS_CRITERIA`, and the effective dof)
        are computed and the row-based columns are NaN; with it (dask: the
        rows stay on the workers) the training error and exact leave-one-out
        come from ``row_pass(pencil, path, loss)`` (the no-information
        error, which needs every fitted value at once, stays NaN).
        """
        if row_pass is None:
            check_one_pass(criterion)
        return cls(
            None, None, None, degree, n_basis=n_basis, centers=centers,
            random_state=random_state, criterion=criterion, prob=prob, row_pass=row_pass,
            discretize=discretize,
        )  # fmt: skip

    def default_grid(self, n_rhos):
        """:func:`skrbf._core._lowrank.rho_grid` in the units of ``X``."""
        return rho_to_user(lr.rho_grid(self.prob.pencil, n_rhos), self.scale)

    def _groups(self):
        if self._group_of is None:
            self._group_of = _unique_rows(self.X)[1]
        return self._group_of

    def _cells(self):
        """Each row's cell among the occupied ones (``-1``: none), and a source of the rest."""
        if self._cell_of is None:
            info = self.prob.cells
            keys = lr.cell_keys(info.grid, self.X)
            j = np.minimum(np.searchsorted(info.keys, keys), info.keys.size - 1)
            cell_of = np.where(info.keys[j] == keys, j, -1)
            out = cell_of < 0
            others = None
            if out.any():
                Xo = self.prob.norm.apply(self.X[out])
                others = lr.RowSource(self.prob.basis, Xo, self.y[out], self.w[out])
            self._cell_of = (cell_of, others)
        return self._cell_of

    def _row_criteria(self, pf, rhos_n, loss):
        prob = self.prob
        if prob.cells is None:
            return lr.path_criteria(
                prob.source, prob.pencil, pf, rhos_n, loss,
                self._groups() if self.rows else None, rows=self.rows,
            )  # fmt: skip
        if not self.rows:
            return lr.path_criteria(prob.source, prob.pencil, pf, rhos_n, loss, rows=False)
        cell_of, others = self._cells()
        return lr.binned_path_criteria(
            prob.source, prob.pencil, pf, rhos_n, loss, self.y, self.w, cell_of, others
        )

    def evaluate(self, rhos, *, loss="absolute", splits=None, size_scaling=False, n_jobs=None):
        """Every criterion along ``rhos`` (units of ``X``); see ``RhoPath.evaluate``."""
        from ._core._rho_cv import CRITERIA, FullPathFit, path_result

        prob = self.prob
        rhos = np.asarray(rhos, dtype=float).reshape(-1)
        rhos_n = rho_to_normalized(rhos, self.scale)
        pf = lr.path(prob.pencil, rhos_n)
        res = self._row_criteria(pf, rhos_n, loss)
        if self.row_pass is not None:
            res["training_error"], res["loo_error"] = self.row_pass(prob.pencil, pf, loss)
        errors = {}
        nan = np.full(rhos.size, np.nan)
        fitted = res["fitted_values"]
        if fitted is not None:
            y_rows, w_rows = (self.y, self.w) if prob.cells is not None else (None, None)
            src = prob.source
            fit = FullPathFit(
                src.y if y_rows is None else y_rows, src.w if w_rows is None else w_rows,
                fitted, res["loo_values"], pf.dof, rhos_n, None, None, None,
            )  # fmt: skip
        for c in CRITERIA.values():
            if c.compute is None:
                continue
            if c.column == "gcv":  # O(k) per rho, the same formula on all samples
                errors[c.column] = np.where(rhos_n > 0, res["gcv"], np.nan)
            elif c.column == "reml":
                errors[c.column] = res["reml"]
            elif fitted is not None and c.column in ("training_error", "loo_error"):
                errors[c.column] = np.asarray(c.compute(fit, loss), dtype=float)
            elif self.row_pass is not None and c.column in ("training_error", "loo_error"):
                errors[c.column] = res[c.column]  # the same means, summed chunk by chunk
            else:
                errors[c.column] = nan.copy()
        errors["reml"] = res["reml"]
        errors["no_information_error"] = res["no_information_error"]
        pieces = None
        if splits is not None:
            if self.X is None:  # pragma: no cover - check_one_pass rejected it
                raise ValueError(NEEDS_THE_DATA.format(criterion="bootstrap", where="no rows"))
            pieces = lr.lowrank_bootstrap(
                prob.source, prob.basis, splits, rhos_n, loss,
                size_scaling=size_scaling, n_jobs=n_jobs,
            )  # fmt: skip
        return path_result(
            rhos,
            errors,
            effective_dof=pf.dof,
            fitted_values=fitted,
            rcond=pf.rcond,
            n_samples=prob.source.n,
            splits=splits,
            pieces=pieces,
            size_scaling=size_scaling,
        )

    def refit(self, rho, estimator, y_1d):
        """``best_estimator_`` at ``rho`` from the same factor (no pass over the data)."""
        from ._tps import ThinPlateSplineRegressor

        reg = ThinPlateSplineRegressor(
            rho=rho, degree=self.degree, n_basis=self.n_basis, centers=self.centers,
            random_state=self.random_state, discretize=self.discretize,
        )  # fmt: skip
        for name in ("n_features_in_", "feature_names_in_"):
            if hasattr(estimator, name):
                setattr(reg, name, getattr(estimator, name))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditioningWarning)  # the grid warned
            reg._set_lowrank(self.prob, float(rho_to_normalized(rho, self.scale)), y_1d)
        return reg


def stream_update(prob, X, y, w):
    """``prob`` with the batch ``(X, y, w)`` folded into its factor (same basis).

    The batch is normalised with ``prob``'s normalisation; the returned
    problem's ``source`` is the batch (what the k-check reads).
    """
    Xn = prob.norm.apply(X)
    source = lr.RowSource(prob.basis, Xn, y, w)
    factor = lr.merge_factors(prob.factor, lr.accumulate(source))
    pc = lr.pencil(factor, prob.basis)
    return prob._replace(source=source, pencil=pc, factor=factor)
