"""One thin plate spline smoothing fit: merge, normalize, project, solve.

Plain numpy in, numpy out; the estimators call these functions.
"""

import functools
from math import comb
from typing import NamedTuple

import numpy as np
from scipy.linalg import blas, lapack

from ._kernel import (
    blas_context,
    n_polynomial_terms,
    polynomial_matrix,
    polynomial_powers,
    tps_kernel,
    tps_kernel_upper,
)
from ._linalg import (
    lift,
    linalg_solve_triangular,
    nullspace,
    project_vector,
    solve_projected,
)
from ._tolerances import RCOND_WARN, TINY, UNISOLVENT_RTOL

__all__ = [
    "MAX_QUERY_RADIUS",
    "RCOND_WARN",
    "Normalization",
    "TPSFit",
    "check_scale",
    "check_span",
    "check_unisolvent",
    "dense_fit_bytes",
    "fit_tps",
    "group_sums",
    "merge_duplicates",
    "normalize",
    "poly_coef_in_original_coordinates",
    "rho_to_normalized",
    "rho_to_user",
    "unique_rows",
]

#: Query points farther than this many training spans from the training
#: centroid get a ValueError from every estimator's ``predict``: there
#: ``phi(r) = r^2 log r`` is within a factor ~1e5 of the largest double and the
#: spline's sum overflows.
MAX_QUERY_RADIUS = 1e150

# RCOND_WARN is defined in ._tolerances (re-exported here for the estimators).


class Normalization(NamedTuple):
    """Isotropic shift and scale: ``x_normalized = (x - shift) / scale``."""

    shift: np.ndarray
    scale: float

    def apply(self, X):
        return (np.asarray(X, dtype=float) - self.shift) / self.scale


def rho_to_normalized(rho, scale, *, clip=True):
    """``rho / scale**2``: a rho in the units of ``X`` in normalized units.

    rho has units of length squared. Computed in numpy float64, so that no
    Python ``OverflowError``/``ZeroDivisionError`` arises. Past the float
    range the result is the largest float (``clip=True``, for the path
    computations, where every criterion must stay finite) or ``inf``
    (``clip=False``: :func:`fit_tps` returns the exact limit for it). Either
    way the fit is the weighted least-squares polynomial to rounding (any rho
    beyond the largest eigenvalue / eps is). Returns an ndarray of the shape
    of ``rho``.
    """
    scale = np.float64(scale)
    with np.errstate(over="ignore", under="ignore"):
        rho_n = np.asarray(rho, dtype=float) / scale / scale
    return np.minimum(rho_n, np.finfo(float).max) if clip else rho_n


def rho_to_user(rho_n, scale):
    """``rho_n * scale**2``: normalized rhos back in the units of ``X`` (no overflow error)."""
    scale = np.float64(scale)
    with np.errstate(over="ignore", under="ignore"):
        return np.asarray(rho_n, dtype=float) * scale * scale


def normalize(X, counts=None):
    """Shift to the centroid and scale by the largest distance from it.

    ``counts`` (optional, ``(n,)``): row ``i`` stands for ``counts[i]``
    repeated rows (the centroid is their weighted mean; the largest
    distance is over the distinct rows), without forming the repetitions.

    One scale for all axes keeps the kernel radial (a per-axis scale would
    change the model); the thin plate spline fit is exactly equivariant
    under this map when rho is divided by ``scale**2``. The centroid and the
    distances are computed without overflow or underflow (relative to the
    largest coordinate), so any finite coordinates with a positive, normal
    spread normalize exactly; a degenerate spread (all points equal) gets
    ``scale = 1``.

    Raises
    ------
    ValueError
        When the coordinates' offsets from their centroid overflow (points
        spread over more than about ``1.8e308``), or their spread underflows
        (below the smallest normal double, ``2.2e-308``).
    """
    X = np.asarray(X, dtype=float)
    if X.shape[0] == 0:
        return Normalization(np.zeros(X.shape[1]), 1.0)
    big = float(np.abs(X).max())
    if big == 0.0 or not np.isfinite(big):
        return Normalization(np.zeros(X.shape[1]), 1.0)
    if counts is None:
        shift = (X / big).mean(axis=0) * big
    else:
        c = np.asarray(counts, dtype=float)
        shift = (c @ (X / big)) / c.sum() * big
    with np.errstate(over="ignore", invalid="ignore"):
        D = X - shift
        span = float(np.abs(D).max())
    if not check_span(span):
        return Normalization(shift, 1.0)
    with np.errstate(over="ignore"):
        scale = float(span * np.sqrt(((D / span) ** 2).sum(axis=1).max()))
    return Normalization(shift, check_scale(scale))


_OVERFLOW_MESSAGE = (
    "The coordinates of X span more than the largest double (their distances "
    "from the centroid overflow); rescale X."
)


def check_span(span):
    """The checks of :func:`normalize` on ``span``, the largest coordinate offset.

    ``span`` is ``max |X - shift|`` over all coordinates. Raises the
    ``ValueError`` of :func:`normalize` when it overflowed or is below the
    smallest normal double; returns ``False`` when it is 0 (all points equal:
    ``scale = 1``), ``True`` otherwise. For every computation of the
    normalization (in memory here, by chunks for Dask arrays).
    """
    if not np.isfinite(span):
        raise ValueError(_OVERFLOW_MESSAGE)
    if span == 0.0:
        return False
    if span < TINY:
        raise ValueError(
            f"The coordinates of X are spread over only {span:.3g}, below the "
            f"smallest normal double ({TINY:.3g}); rescale X."
        )
    return True


def check_scale(scale):
    """``scale`` (the largest distance from the centroid), or the ``ValueError``
    of :func:`normalize` when it overflowed."""
    if not np.isfinite(scale):
        raise ValueError(_OVERFLOW_MESSAGE)
    return scale


def unique_rows(X):
    """Distinct rows of ``X`` and the map ``X[i] == X_unique[inverse[i]]``.

    When all rows are distinct they are returned as given, in the caller's
    order (``inverse`` is then ``arange(n)``); otherwise sorted. The common
    case (no duplicates) is detected by one ``lexsort`` and a comparison of
    neighbors, several times faster than ``np.unique(axis=0)``.
    """
    n = X.shape[0]
    if n > 1:
        order = np.lexsort(X.T[::-1])
        Xs = X[order]
        if not np.any(np.all(Xs[1:] == Xs[:-1], axis=1)):
            return X, np.arange(n)
    else:
        return X, np.arange(n)
    Xu, inverse = np.unique(X, axis=0, return_inverse=True)
    return Xu, inverse.reshape(-1)


def group_sums(inverse, w, y, n_groups):
    """Summed weights and weight-averaged targets of each group.

    ``inverse`` maps samples to groups; groups with zero total weight get
    zero targets. Returns ``(w_groups (n_groups,), y_groups (n_groups, t))``.
    """
    wg = np.bincount(inverse, weights=w, minlength=n_groups)
    yg = np.zeros((n_groups, y.shape[1]))
    np.add.at(yg, inverse, w[:, None] * y)
    positive = wg > 0
    yg[positive] /= wg[positive, None]
    return wg, yg


def merge_duplicates(X, y, w):
    """Merge exact duplicate rows of ``X``.

    Weights are summed and targets weight-averaged, which leaves the
    weighted least-squares data term unchanged up to a constant: the
    smoothing problem on the merged points has the same solution.

    Returns
    -------
    X_unique, y_unique, w_unique, inverse
        ``X[i] == X_unique[inverse[i]]``.
    """
    Xu, inverse = unique_rows(X)
    if Xu.shape[0] == X.shape[0]:
        return X, y, w, inverse
    wu, yu = group_sums(inverse, w, y, Xu.shape[0])
    return Xu, yu, wu, inverse


def check_unisolvent(Xn, degree, *, what="points", P=None):
    """Raise ``ValueError`` unless the rows determine a degree-``degree`` polynomial.

    ``P`` is the polynomial matrix of ``Xn`` when the caller has it already.
    """
    n, d = Xn.shape
    m = n_polynomial_terms(d, degree)
    if n < m:
        got = "one sample location" if n == 1 else f"{n} distinct {what}"
        raise ValueError(
            f"A thin plate spline with degree={degree} in {d} dimension(s) needs at "
            f"least {m} distinct {what} with positive weight; got {got}. Rows that are "
            "equal in floating point (e.g. after a large offset) count once."
        )
    if P is None:
        P = polynomial_matrix(Xn, polynomial_powers(d, degree))
    # the singular values of P are those of its triangular QR factor (m x m)
    s = lapack.dgesdd(np.triu(lapack.dgeqrf(P)[0][:m]), compute_uv=0)[1]
    if s[-1] <= UNISOLVENT_RTOL * s[0]:
        shape = "on a line or plane" if degree == 1 else "on a conic or quadric"
        raise ValueError(
            f"The {n} distinct {what} do not determine a polynomial of degree "
            f"{degree}: they lie (numerically) {shape} of lower dimension, e.g. "
            "collinear in 2-D or coplanar in 3-D. Use more spread-out points or "
            f"{'degree=1' if degree == 2 else 'fewer features'}."
        )
    return m


class TPSFit(NamedTuple):
    """Coefficients of one fit, in normalized coordinates.

    ``s(x) = poly_coef^T p(xn) + sum_j coef_j phi(|xn - centers_j|)`` with
    ``xn`` the normalized query.
    """

    coef: np.ndarray  # (n, t)
    poly_coef: np.ndarray  # (m, t)
    rcond: float
    method: str


def fit_tps(Xn, y, w, rho_n, powers, K=None, *, P=None):
    """Solve the weighted smoothing system on distinct, normalized points.

    Parameters
    ----------
    Xn : ndarray of shape (n, d)
        Distinct centers, already normalized.
    y : ndarray of shape (n, t)
    w : ndarray of shape (n,)
        Positive weights.
    rho_n : float
        Smoothing parameter in normalized units (``rho / scale**2``); may be
        ``inf``. Once it exceeds the largest eigenvalue of the projected
        system divided by machine epsilon the result is the limit: the
        weighted least-squares polynomial (``coef = b / rho_n``, ``0`` for
        ``inf``), with ``method == "limit"``.
    powers : ndarray of shape (m, d)
    K : ndarray of shape (n, n), optional
        Precomputed kernel matrix of ``Xn`` (otherwise only the blocks the
        solve needs are evaluated, with no full ``n x n`` copy).
    P : ndarray of shape (n, m), optional
        Precomputed ``polynomial_matrix(Xn, powers)`` (not modified).

    Returns
    -------
    TPSFit
    """
    with blas_context(Xn.shape[0]):
        return _fit_tps(Xn, y, w, rho_n, powers, K, P)


def dense_fit_bytes(n, n_targets=1, n_terms=3):
    """Peak memory (bytes) of :func:`fit_tps` on ``n`` distinct points.

    The ``(n - m)^2`` projected system (the kernel block is evaluated into
    it and factorized in place) plus the scratch of the kernel's row blocks
    (at most half the matrix) and the ``O(n (m + t))`` vectors.
    """
    k = max(n - n_terms, 0)
    return 8 * (k * k + k * k // 2 + n * (6 * n_terms + 4 * n_targets + 8))


def _kernel_blocks(Xn, m, d, K=None):
    """Kernel rows of the first ``m`` points and the trailing block, weighted.

    Returns ``(Ks, Kb)``: ``Ks = D K[:m, :] D`` (C order) and the trailing
    ``D K[m:, m:] D`` as a Fortran-ordered array of which only the upper
    triangle is valid (:func:`~._kernel.tps_kernel_upper`), ready for
    in-place BLAS/LAPACK.
    """
    if K is not None:
        Ks = np.array(K[:m, :])
        Kb = np.array(K[m:, m:], order="F")
    else:
        Ks = tps_kernel(Xn[:m], Xn)
        # only its upper triangle is valid, and read below
        Kb = tps_kernel_upper(Xn[m:], weights=None if d is None else d[m:])
        if d is not None:
            Ks *= d[:m, None]
            Ks *= d[None, :]
        return Ks, Kb
    if d is not None:
        Ks *= d[:m, None]
        Ks *= d[None, :]
        Kb *= d[m:, None]
        Kb *= d[None, m:]
    return Ks, Kb


def _projected_blocks(ns, Ks, Kb):
    """``Q2^T K Q2`` (in place of ``Kb``, upper triangle) and ``Q1^T K Q2``.

    With ``Q = I - Y T Y^T``: ``Q^T K Q = K - Z Y^T - Y Z^T`` for
    ``Z = K Y T - Y S / 2``, ``S = T^T Y^T K Y T``; ``K Y`` is assembled from
    the strip ``Ks = K[:m]`` and the block ``Kb = K[m:, m:]``.
    """
    m = ns.Y.shape[-1]
    Y, T = ns.Y, ns.T
    KY = np.empty_like(Y)
    KY[:m] = Ks @ Y
    KY[m:] = Ks[:, m:].T @ Y[:m]
    if Kb.size:
        KY[m:] += blas.dsymm(1.0, Kb, Y[m:], side=0, lower=0)  # reads Kb's upper triangle
    W = KY @ T
    S = T.T @ (Y.T @ W)
    Z = W - 0.5 * (Y @ S)
    G12 = Ks[:, m:] - Z[:m] @ Y[m:].T - Y[:m] @ Z[m:].T
    G22 = Kb
    if G22.size:
        G22 = blas.dsyr2k(-1.0, Z[m:], Y[m:], beta=1.0, c=G22, trans=0, lower=0, overwrite_c=1)
    return G22, G12


def _fit_tps(Xn, y, w, rho_n, powers, K, P=None):
    m = powers.shape[0]
    unit = bool(np.all(w == 1.0))
    d = None if unit else np.sqrt(w)
    if P is None:
        P = polynomial_matrix(Xn, powers)
    yt = y
    if d is not None:
        P = P * d[:, None]
        yt = y * d[:, None]
    ns = nullspace(P)
    h1, b = project_vector(ns, yt)
    blocks = {}

    def make_G():
        Ks, Kb = _kernel_blocks(Xn, m, d, K)
        G22, blocks["G12"] = _projected_blocks(ns, Ks, Kb)
        return G22

    sol = solve_projected(make_G, b, rho_n)
    # P~ a = y~ - (K~ + rho I) mu with mu = Q2 c; Q1^T of it: R a = Q1^T y~ - G12 c
    # (Q1^T mu = 0), which stays exact in the limit rho -> inf.
    a = linalg_solve_triangular(ns.R, h1 - blocks["G12"] @ sol.c)
    mu = lift(ns, sol.c)
    coef = mu if d is None else d[:, None] * mu
    return TPSFit(coef, a, sol.rcond, sol.method)


@functools.lru_cache(maxsize=32)
def _expansion_plan(powers_key):
    """The terms of :func:`_change_of_variables` for one set of exponents.

    ``powers_key`` is ``tuple(map(tuple, powers))``. Returns, for every
    normalized monomial ``t`` and every monomial ``q`` of its binomial
    expansion: ``(row q, column t, ((comb(p_j, q_j), p_j - q_j), ...), sum(q))``.
    """
    index = {p: i for i, p in enumerate(powers_key)}
    plan = []
    for t, p in enumerate(powers_key):
        for q in np.ndindex(*[k + 1 for k in p]):
            factors = tuple((comb(pj, qj), pj - qj) for pj, qj in zip(p, q, strict=True))
            plan.append((index[q], t, factors, sum(q)))
    return tuple(plan)


def _change_of_variables(powers, shift, scale):
    """Matrix ``C`` with ``p_n((x - shift) / scale) = p(x)`` for ``p = C @ a_n``.

    Row ``q`` (a monomial of ``x``), column ``t`` (a monomial of the
    normalized coordinates): the binomial expansion of
    ``prod_j ((x_j - s_j) / c)^{p_tj}``, computed as products of
    ``(-s_j / c)`` and ``1 / c`` so that no power of ``c`` overflows first.
    """
    m = powers.shape[0]
    C = np.zeros((m, m))
    # numpy scalars (not Python floats): overflow gives inf, as the caller expects
    ratio = list(-np.asarray(shift, dtype=float) / scale)
    scale = np.float64(scale)
    for q, t, factors, n_div in _expansion_plan(tuple(map(tuple, powers.tolist()))):
        coef = 1.0
        for j, (binom, k) in enumerate(factors):
            coef *= binom * ratio[j] ** k
        for _ in range(n_div):
            coef /= scale
        C[q, t] += coef
    return C


def poly_coef_in_original_coordinates(fit, Xn, norm, powers):
    """Polynomial coefficients for monomials of the original coordinates.

    In original units the RBF weights are ``coef / scale**2`` and the
    polynomial is ``p_n((x - shift) / scale) - log(scale) sum_j coef_j |xn_j|^2``
    (the ``r^2 log(scale)`` part of the kernel's change of scale reduces to a
    constant under the side conditions). Its monomial coefficients follow by
    the exact binomial change of variables.
    """
    const = np.log(norm.scale) * (fit.coef * (Xn**2).sum(axis=1)[:, None]).sum(axis=0)
    a = fit.poly_coef.copy()
    a[0] -= const
    return _change_of_variables(powers, norm.shift, norm.scale) @ a


def coefficients_in_original_units(fit, Xn, norm, powers):
    """``(rbf_coef, poly_coef)`` of ``fit`` in the units of ``X``.

    The RBF weights are ``coef / scale**2`` and the polynomial's
    coefficients :func:`poly_coef_in_original_coordinates`; ``Xn`` are the
    (normalized) centres of ``fit``.

    Raises
    ------
    ValueError
        When they are not representable (the span of ``X`` far outside
        about ``1e-154`` to ``1e154``), naming the span and the remedy.
    """
    scale = np.float64(norm.scale)
    with np.errstate(over="ignore", under="ignore", invalid="ignore", divide="ignore"):
        rbf = fit.coef / scale / scale
        poly = poly_coef_in_original_coordinates(fit, Xn, norm, powers)
    if not (np.all(np.isfinite(rbf)) and np.all(np.isfinite(poly))):
        raise ValueError(
            f"The coordinates of X span {norm.scale:.3g} (largest distance from "
            "their centroid): the spline's coefficients in the units of X (RBF "
            "weights scale as 1 / span**2) overflow. Spans between about 1e-154 "
            "and 1e154 are always representable; rescale X, and rho by the square "
            "of the same factor."
        )
    return rbf, poly


#: The criteria of ``ThinPlateSplineCV`` square residuals of the size of ``y``:
#: a largest ``|y|`` between ``1 / TARGET_MAGNITUDE_LIMIT`` and this keeps them
#: (and their sums over 10^7 rows) away from float64's overflow and underflow.
TARGET_MAGNITUDE_LIMIT = 1e150


def check_target_magnitude(largest):
    """Raise ``ValueError`` unless the largest ``|y|`` keeps the criteria representable.

    ``largest`` is ``max |y|`` over the rows (0, all targets zero, is fine).
    The criteria square residuals, so beyond about ``1e150`` they overflow
    and below about ``1e-150`` they underflow to zero or lose their digits,
    and the rho they choose would be wrong without a sign.

    Examples
    --------
    >>> check_target_magnitude(3.0)
    >>> check_target_magnitude(1e-200)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: The largest |y| is 1e-200: ...
    """
    largest = float(largest)
    if largest == 0.0 or 1 / TARGET_MAGNITUDE_LIMIT <= largest <= TARGET_MAGNITUDE_LIMIT:
        return
    raise ValueError(
        f"The largest |y| is {largest:.3g}: the criteria that choose rho square "
        "residuals of that size, which over- or underflow in float64. Targets up to "
        f"about {TARGET_MAGNITUDE_LIMIT:g} and down to about {1 / TARGET_MAGNITUDE_LIMIT:g} "
        "always work; rescale y (the fitted spline scales with it), or fit "
        "ThinPlateSplineRegressor at a fixed rho."
    )


def unrepresentable_grid_error(scale):
    """The ``ValueError`` for a default rho grid that over- or underflows in the units of ``X``.

    A scale-free grid of normalized rhos is ``rho_n * scale**2`` in the
    units of ``X``; for spans far outside ``1e-154`` to ``1e154`` it is all
    ``inf`` or all 0.
    """
    return ValueError(
        f"The coordinates of X span {float(scale):.3g} (largest distance from "
        "their centroid): the default rho grid (rho scales as span**2) is not "
        "representable in the units of X. Spans between about 1e-154 and "
        "1e154 always work; rescale X, or pass rhos."
    )
