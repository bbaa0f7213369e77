"""One thin plate spline smoothing fit: merge, normalize, project, solve.

Plain numpy in, numpy out; the estimators call these functions.
"""

from typing import NamedTuple

import numpy as np

from ._kernel import (
    blas_context,
    n_polynomial_terms,
    polynomial_matrix,
    polynomial_powers,
    tps_kernel,
)
from ._linalg import (
    lift,
    nullspace,
    polynomial_part,
    project_vector,
    projected_system,
    solve_projected,
)
from ._tolerances import RCOND_WARN, UNISOLVENT_RTOL

__all__ = [
    "RCOND_WARN",
    "Normalization",
    "TPSFit",
    "check_unisolvent",
    "fit_tps",
    "group_sums",
    "merge_duplicates",
    "normalize",
    "poly_coef_in_original_coordinates",
    "unique_rows",
]

# RCOND_WARN is defined in ._tolerances (re-exported here for the estimators).


class Normalization(NamedTuple):
    """Isotropic shift and scale: ``x_normalized = (x - shift) / scale``."""

    shift: np.ndarray
    scale: float

    def apply(self, X):
        return (np.asarray(X, dtype=float) - self.shift) / self.scale


def normalize(X):
    """Shift to the centroid and scale by the largest distance from it.

    One scale for all axes keeps the kernel radial (a per-axis scale would
    change the model); the thin plate spline fit is exactly equivariant
    under this map when rho is divided by ``scale**2``.
    """
    shift = X.mean(axis=0)
    scale = float(np.sqrt(((X - shift) ** 2).sum(axis=1).max())) if X.shape[0] else 1.0
    if not np.isfinite(scale) or scale <= 0.0:
        scale = 1.0
    return Normalization(shift, scale)


def unique_rows(X):
    """Distinct rows of ``X`` and the map ``X[i] == X_unique[inverse[i]]``.

    When all rows are distinct they are returned as given, in the caller's
    order (``inverse`` is then ``arange(n)``); otherwise sorted.
    """
    Xu, inverse = np.unique(X, axis=0, return_inverse=True)
    if Xu.shape[0] == X.shape[0]:
        return X, np.arange(X.shape[0])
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


def check_unisolvent(Xn, degree, *, what="points"):
    """Raise ``ValueError`` unless the rows determine a degree-``degree`` polynomial."""
    n, d = Xn.shape
    m = n_polynomial_terms(d, degree)
    if n < m:
        raise ValueError(
            f"A thin plate spline with degree={degree} in {d} dimension(s) needs at "
            f"least {m} distinct {what} with positive weight; got n_samples = {n}."
        )
    P = polynomial_matrix(Xn, polynomial_powers(d, degree))
    s = np.linalg.svd(P, compute_uv=False)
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


def fit_tps(Xn, y, w, rho_n, powers, K=None):
    """Solve the weighted smoothing system on distinct, normalized points.

    Parameters
    ----------
    Xn : ndarray of shape (n, d)
        Distinct centres, already normalized.
    y : ndarray of shape (n, t)
    w : ndarray of shape (n,)
        Positive weights.
    rho_n : float
        Smoothing parameter in normalized units (``rho / scale**2``).
    powers : ndarray of shape (m, d)
    K : ndarray of shape (n, n), optional
        Precomputed kernel matrix of ``Xn``.

    Returns
    -------
    TPSFit
    """
    with blas_context(Xn.shape[0]):
        return _fit_tps(Xn, y, w, rho_n, powers, K)


def _fit_tps(Xn, y, w, rho_n, powers, K):
    if K is None:
        K = tps_kernel(Xn)
    unit = bool(np.all(w == 1.0))
    d = np.ones_like(w) if unit else np.sqrt(w)
    P = polynomial_matrix(Xn, powers)
    if not unit:
        P *= d[:, None]
        K = K * d[:, None] * d[None, :]
    yt = y * d[:, None]
    ns = nullspace(P)
    _, b = project_vector(ns, yt)
    sol = solve_projected(lambda: projected_system(ns, K), b, rho_n)
    mu = lift(ns, sol.c)
    a = polynomial_part(ns, yt - K @ mu - rho_n * mu)
    return TPSFit(d[:, None] * mu, a, sol.rcond, sol.method)


def poly_coef_in_original_coordinates(fit, Xn, norm, powers):
    """Polynomial coefficients for monomials of the original coordinates.

    In original units the RBF weights are ``coef / scale**2`` and the
    polynomial is ``p_n((x - shift) / scale) - log(scale) sum_j coef_j |xn_j|^2``
    (the ``r^2 log(scale)`` part of the kernel's change of scale reduces to a
    constant under the side conditions). Its monomial coefficients are
    recovered by least squares on the centres.
    """
    const = np.log(norm.scale) * (fit.coef * (Xn**2).sum(axis=1)[:, None]).sum(axis=0)
    values = polynomial_matrix(Xn, powers) @ fit.poly_coef - const[None, :]
    Xo = Xn * norm.scale + norm.shift
    Po = polynomial_matrix(Xo, powers)
    coef, *_ = np.linalg.lstsq(Po, values, rcond=None)
    return coef
