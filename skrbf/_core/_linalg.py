"""Null-space projection and factorizations for the smoothing system.

The thin plate spline smoothing system (the paper's Eq. 5, with weights)

    [[0, P^T], [P, A + rho W^-1]] [a; lam] = [0; y]

is solved without ever factorizing the indefinite saddle-point matrix.
With ``D = W^(1/2)`` and ``lam = D mu`` it becomes the unit-weight system for
``A~ = D A D``, ``P~ = D P`` and ``y~ = D y``. The constraint ``P~^T mu = 0``
says ``mu = Q2 c`` for an orthonormal basis ``Q2`` of the null space of
``P~^T``: the trailing columns of the full Householder ``Q`` of ``P~``. Then

    (Q2^T A~ Q2 + rho I) c = Q2^T y~,

a symmetric positive definite system (the kernel is conditionally positive
definite of order 2 and the points are unisolvent), and the polynomial part
follows from ``P~ a = y~ - (A~ + rho I) mu``.

``Q`` is never formed: it is kept in the compact WY form ``Q = I - Y T Y^T``
(``Y`` the unit lower trapezoidal Householder vectors, ``T`` upper
triangular), so projecting the ``n x n`` matrix is one rank-``2m`` update.
Every function accepts leading batch dimensions.
"""

from typing import NamedTuple

import numpy as np
from scipy import linalg
from scipy.linalg import blas, lapack

from ._tolerances import RCOND_WARN, rho_is_polynomial_limit, singular_tolerance

__all__ = [
    "NullSpace",
    "lift",
    "nullspace",
    "polynomial_part",
    "project_blocks",
    "project_vector",
    "projected_system",
    "solve_projected",
]


class NullSpace(NamedTuple):
    """Compact WY form of the full Householder Q of ``P`` (shape ``(..., n, m)``).

    Attributes
    ----------
    Y : ndarray of shape (..., n, m)
        Householder vectors, unit lower trapezoidal.
    T : ndarray of shape (..., m, m)
        Upper triangular factor with ``Q = I - Y T Y^T``.
    R : ndarray of shape (..., m, m)
        Upper triangular factor of ``P = Q[:, :m] R``.
    """

    Y: np.ndarray
    T: np.ndarray
    R: np.ndarray


def nullspace(P):
    """Householder QR of ``P`` in compact WY form (batched)."""
    P = np.asarray(P, dtype=float)
    n, m = P.shape[-2:]
    if P.ndim == 2 and n >= m > 0:
        # LAPACK dgeqrf directly: the routine numpy's qr(mode="raw") calls
        # (the same bits), without its Python overhead (matters for small fits).
        h, tau, _, _ = lapack.dgeqrf(P)
    else:
        h, tau = np.linalg.qr(P, mode="raw")
        h = np.swapaxes(h, -1, -2)  # (..., n, m), LAPACK's column-major result
    R = np.triu(h[..., :m, :])
    Y = np.tril(h, -1)
    idx = np.arange(m)
    Y[..., idx, idx] = 1.0
    # dlarft, forward and columnwise: T[:k, k] = -tau_k T[:k, :k] Y[:, :k]^T y_k
    YtY = np.swapaxes(Y, -1, -2) @ Y
    T = np.zeros(P.shape[:-2] + (m, m))
    for k in range(m):
        T[..., k, k] = tau[..., k]
        if k:
            T[..., :k, k] = -tau[..., k, None] * np.einsum(
                "...ij,...j->...i", T[..., :k, :k], YtY[..., :k, k]
            )
    return NullSpace(Y, T, R)


def _apply_qt(ns, V):
    """``Q^T V`` for ``V`` of shape ``(..., n, k)``."""
    Yt = np.swapaxes(ns.Y, -1, -2)
    return V - ns.Y @ (np.swapaxes(ns.T, -1, -2) @ (Yt @ V))


def project_vector(ns, V):
    """``Q^T V`` split as ``(Q1^T V, Q2^T V)``; ``V`` has shape ``(..., n, k)``."""
    m = ns.Y.shape[-1]
    W = _apply_qt(ns, V)
    return W[..., :m, :], W[..., m:, :]


def lift(ns, C):
    """``Q2 C`` for ``C`` of shape ``(..., n - m, k)``: back to ``n`` rows."""
    m = ns.Y.shape[-1]
    Ym = ns.Y[..., m:, :]
    head = -ns.Y[..., :m, :] @ (ns.T @ (np.swapaxes(Ym, -1, -2) @ C))
    tail = C - Ym @ (ns.T @ (np.swapaxes(Ym, -1, -2) @ C))
    return np.concatenate([head, tail], axis=-2)


def project_blocks(ns, K):
    """``Q2^T K Q2`` and ``Q1^T K Q2`` for symmetric ``K`` of shape ``(..., n, n)``.

    With ``Q = I - Y T Y^T``: ``Q^T K Q = K - Z Y^T - Y Z^T`` where
    ``Z = K Y T - Y S / 2`` and ``S = T^T Y^T K Y T`` (symmetric). Only the
    trailing ``(n - m)`` columns are formed: the null-space block and the
    block coupling it to the polynomial part.
    """
    m = ns.Y.shape[-1]
    Y, T = ns.Y, ns.T
    Yt = np.swapaxes(Y, -1, -2)
    W = (K @ Y) @ T
    S = np.swapaxes(T, -1, -2) @ (Yt @ W)
    Z = W - 0.5 * (Y @ S)
    Zt = np.swapaxes(Z, -1, -2)
    G22 = K[..., m:, m:] - Z[..., m:, :] @ Yt[..., :, m:] - Y[..., m:, :] @ Zt[..., :, m:]
    G12 = K[..., :m, m:] - Z[..., :m, :] @ Yt[..., :, m:] - Y[..., :m, :] @ Zt[..., :, m:]
    return G22, G12


def polynomial_part(ns, resid):
    """Polynomial coefficients ``a`` from ``P a = resid`` (consistent system).

    ``resid`` has shape ``(..., n, k)``; returns shape ``(..., m, k)``.
    """
    head, _ = project_vector(ns, resid)
    return linalg_solve_triangular(ns.R, head)


def linalg_solve_triangular(R, B):
    """Solve ``R X = B`` for upper triangular ``R`` (batched)."""
    if R.ndim == 2:
        # LAPACK trtrs directly: what scipy.linalg.solve_triangular calls, without
        # its Python overhead (a fixed cost of every small fit)
        # (for C-ordered R the transposed system, as scipy does: the same bits)
        if R.flags.f_contiguous:
            X, info = lapack.dtrtrs(R, B, lower=0)
        else:
            X, info = lapack.dtrtrs(R.T, B, lower=1, trans=1)
        if info == 0 and B.size:
            return X
        return linalg.solve_triangular(R, B, lower=False, check_finite=False)  # raises
    # Batched: numpy's solve is fine for the tiny m x m factors.
    return np.linalg.solve(R, B)


def projected_system(ns, K):
    """``Q2^T K Q2`` for one symmetric ``K`` (not batched), upper triangle only.

    The same rank-``2m`` update as :func:`project_blocks`, applied in place
    to a Fortran-ordered copy of the trailing block with BLAS ``syr2k``.
    Only the upper triangle of the result is valid.
    """
    m = ns.Y.shape[-1]
    Y, T = ns.Y, ns.T
    W = (K @ Y) @ T
    S = T.T @ (Y.T @ W)
    Z = W - 0.5 * (Y @ S)
    G = np.array(K[m:, m:], order="F")
    if G.size:
        G = blas.dsyr2k(-1.0, Z[m:], Y[m:], beta=1.0, c=G, trans=0, lower=0, overwrite_c=1)
    return G


class ProjectedSolve(NamedTuple):
    """Solution ``c`` of ``(G + rho I) c = b`` and how it was obtained."""

    c: np.ndarray
    rcond: float
    method: str


def solve_projected(make_G, b, rho):
    """Solve the SPD system ``(G + rho I) c = b`` (single, not batched).

    ``make_G()`` returns a fresh Fortran-ordered ``G`` of which only the
    upper triangle is read (see :func:`projected_system`); it is overwritten
    by its Cholesky factor and built again only for the fallback.

    When ``rho`` is beyond the largest eigenvalue of ``G`` divided by machine
    epsilon (:func:`~._tolerances.rho_is_polynomial_limit`; ``rho = inf``
    included) ``G + rho I`` is ``rho I`` to rounding: ``c = b / rho``
    (method ``"limit"``, rcond 1), never NaN. Otherwise Cholesky (LAPACK
    ``potrf``). Since ``G`` is positive semi-definite, its largest eigenvalue
    is at most its trace, and the reciprocal condition number of
    ``G + rho I`` is at least ``rho / (tr G + rho)``: when that bound already
    reaches :data:`~._tolerances.RCOND_WARN` it is returned as ``rcond`` (no
    warning can be due; it costs ``O(k)``); otherwise the 1-norm condition
    estimate of ``pocon`` is computed (about a tenth of the Cholesky's time,
    with the 1-norm bounded from the triangle). If the factorization fails
    or the reciprocal condition number is at most
    :func:`~._tolerances.singular_tolerance` the system is numerically
    singular and a truncated eigendecomposition gives the minimum-norm
    solution instead.

    Returns
    -------
    ProjectedSolve
        ``rcond`` is the estimated reciprocal condition number, or the lower
        bound above when that exceeds ``RCOND_WARN`` (0 when the matrix is
        numerically singular); ``method`` is ``"cholesky"``,
        ``"eigh"`` or ``"limit"``.
    """
    M = make_G()
    k = M.shape[0]
    if k == 0:
        return ProjectedSolve(np.zeros_like(b), 1.0, "cholesky")
    diag = M.flat[:: k + 1]
    # G is positive semi-definite: its trace bounds its largest eigenvalue
    # (O(k), and tighter than a norm of the triangle for these kernels).
    top = max(float(diag.sum()), 0.0)
    if rho_is_polynomial_limit(rho, top):
        return ProjectedSolve(b / rho, 1.0, "limit")
    # Every eigenvalue of G + rho I lies in [rho, top + rho]: its reciprocal
    # condition number is at least this.
    bound = rho / (top + rho) if top + rho > 0 else 0.0
    anorm = None
    if bound < RCOND_WARN:  # the estimate will be needed: the 1-norm, before potrf
        anorm = lapack.dlantr("1", M) + lapack.dlantr("I", M) + rho  # >= ||G + rho I||_1
    M.flat[:: k + 1] += rho
    c, info = lapack.dpotrf(M, lower=0, overwrite_a=1, clean=0)
    rcond = 0.0
    if info == 0:
        if anorm is None:
            rcond = bound  # guaranteed well conditioned: no estimate needed
        else:
            rcond, info = lapack.dpocon(c, anorm)
            if info != 0 or not np.isfinite(rcond):  # pragma: no cover - LAPACK error
                rcond = 0.0
    if rcond > singular_tolerance(k):
        x, info = lapack.dpotrs(c, b, lower=0)
        return ProjectedSolve(x, rcond, "cholesky")
    # Numerically singular: minimum-norm solution from the eigendecomposition,
    # discarding eigenvalues below the rounding level of the largest.
    M = make_G()
    M.flat[:: k + 1] += rho
    w, V = linalg.eigh(M, lower=False, check_finite=False, overwrite_a=True)
    tol = singular_tolerance(k, np.abs(w).max())
    keep = w > tol
    c = V[:, keep] @ ((V[:, keep].T @ b) / w[keep, None])
    return ProjectedSolve(c, 0.0, "eigh")
