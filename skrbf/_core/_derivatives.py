r"""Exact derivatives of a thin plate spline, evaluated in chunks.

Plain numpy in, numpy out. For

.. math::

    s(x) = p(x) + \sum_j \lambda_j \phi(|x - c_j|), \qquad
    \phi(r) = r^2 \log r,

with ``t = r^2`` the kernel is ``phi = t log(t) / 2`` and

.. math::

    \nabla_x \phi(|x - c|) = (\log t + 1)\,(x - c), \qquad
    \partial_k \partial_l \phi(|x - c|)
        = (\log t + 1)\,\delta_{kl} + 2\,\frac{(x - c)_k (x - c)_l}{t}.

The gradient tends to 0 as ``r -> 0`` (``r log r -> 0``): ``phi`` is
continuously differentiable in every dimension, and the gradient at a centre
is exactly the limit (the centre's own term is 0). The second derivatives
have a logarithmic singularity at every centre (the Laplacian of the
centre's own term is ``d (log t + 1) + 2``): within
:data:`CENTRE_TOL` of a centre (in the coordinates of ``centers``) the
Hessian and the Laplacian are returned as NaN. Coordinate differences are
formed exactly (no expansion of ``|x - c|^2``), so the results keep their
accuracy close to the centres.

All functions work in the coordinates of ``centers``; an estimator that
normalises ``x_n = (x - shift) / scale`` divides gradients by ``scale`` and
second derivatives by ``scale**2`` (chain rule).
"""

import numpy as np

from ._kernel import DEFAULT_CHUNK_BYTES, polynomial_matrix, run_chunks
from ._tolerances import TINY_SQDIST

__all__ = [
    "CENTRE_TOL",
    "evaluate_gradient",
    "evaluate_hessian",
    "near_center_message",
    "polynomial_derivative_matrix",
    "stacked_gradient",
]

#: Distance to the nearest centre (in the coordinates of the centres, i.e.
#: relative to the data extent for an estimator's normalised coordinates)
#: below which second derivatives are reported as NaN: the log singularity
#: makes them meaningless there.
CENTRE_TOL = 1e-8


def polynomial_derivative_matrix(X, powers, axes):
    """Derivatives of the monomials at the rows of ``X``.

    Parameters
    ----------
    X : ndarray of shape (n, d)
    powers : ndarray of shape (m, d)
        Exponents of the monomials.
    axes : tuple of int
        Differentiate once along each listed axis (repeats allowed), e.g.
        ``(k,)`` for ``d/dx_k`` and ``(k, l)`` for ``d^2/dx_k dx_l``.

    Returns
    -------
    ndarray of shape (n, m)
    """
    powers = np.array(powers, dtype=np.int64)
    factor = np.ones(powers.shape[0])
    for k in axes:
        factor *= powers[:, k]
        powers[:, k] = np.maximum(powers[:, k] - 1, 0)
    return polynomial_matrix(X, powers) * factor[None, :]


def _chunk_rows(n_centers, per_entry, chunk_bytes):
    return max(1, int(chunk_bytes // (8 * per_entry * max(n_centers, 1))))


def _differences(Xq, centers):
    diff = Xq[:, None, :] - centers[None, :, :]
    d2 = np.einsum("qjk,qjk->qj", diff, diff)
    return diff, d2


def _gradient_factor(d2):
    """``log t + 1`` from squared distances ``t`` (in place): ``grad phi = factor * (x - c)``.

    ``t`` is clipped at ``TINY_SQDIST``, so at a centre the factor is finite
    and its product with the zero difference is exactly 0.
    """
    L = np.log(np.maximum(d2, TINY_SQDIST, out=d2), out=d2)
    L += 1.0
    return L


def evaluate_gradient(
    Xq, centers, coef, poly_coef, powers, *, chunk_bytes=DEFAULT_CHUNK_BYTES, n_threads=None
):
    """Gradient of ``s(x) = p(x) + sum_j coef_j phi(|x - c_j|)`` in chunks.

    Parameters
    ----------
    Xq : ndarray of shape (n_queries, n_features)
        Query points (in the same coordinates as ``centers``).
    centers : ndarray of shape (n_centers, n_features)
    coef : ndarray of shape (n_centers, n_targets)
    poly_coef : ndarray of shape (n_terms, n_targets)
    powers : ndarray of shape (n_terms, n_features)
    chunk_bytes : int
        Scratch memory per chunk: about ``n_features + 2`` float arrays of
        ``n_chunk x n_centers``; the peak is about ``n_threads`` times this.
    n_threads : int or None
        Threads over chunks; ``None`` means one per CPU, at most 4.

    Returns
    -------
    ndarray of shape (n_queries, n_features, n_targets)
        Exact, also at a centre (the centre's own term is 0 there).
    """
    Xq = np.asarray(Xq, dtype=float)
    n_q, d = Xq.shape
    t = coef.shape[1]
    out = np.empty((n_q, d, t))
    if n_q == 0:
        return out
    rows = _chunk_rows(centers.shape[0], d + 2, chunk_bytes)

    def work(start):
        stop = min(start + rows, n_q)
        xq = Xq[start:stop]
        diff, d2 = _differences(xq, centers)
        L = _gradient_factor(d2)
        for k in range(d):
            g = (L * diff[:, :, k]) @ coef
            g += polynomial_derivative_matrix(xq, powers, (k,)) @ poly_coef
            out[start:stop, k] = g

    run_chunks(work, list(range(0, n_q, rows)), n_threads)
    return out


def stacked_gradient(Xq, centers, coef, poly_coef, powers):
    """Gradients of many splines, each at its own query points.

    Spline ``p`` is ``s_p(x) = sum_m poly_coef[p, m] x^powers[m] + sum_j
    coef[p, j] phi(|x - centers[p, j]|)`` (one target).

    Parameters
    ----------
    Xq : ndarray of shape (P, q, d)
        Query points of each spline.
    centers : ndarray of shape (P, k, d)
    coef : ndarray of shape (P, k)
    poly_coef : ndarray of shape (P, m)
    powers : ndarray of shape (m, d)

    Returns
    -------
    ndarray of shape (P, q, d)
        Exact, also at a centre (as :func:`evaluate_gradient`).
    """
    Xq = np.asarray(Xq, dtype=float)
    diff = Xq[:, :, None, :] - centers[:, None, :, :]  # (P, q, k, d)
    L = _gradient_factor(np.einsum("pqkd,pqkd->pqk", diff, diff))
    L *= coef[:, None, :]
    out = np.einsum("pqk,pqkd->pqd", L, diff)
    for k in range(Xq.shape[-1]):
        D = polynomial_derivative_matrix(Xq, powers, (k,))  # (P, q, m)
        out[..., k] += np.einsum("pqm,pm->pq", D, poly_coef)
    return out


def evaluate_hessian(
    Xq,
    centers,
    coef,
    poly_coef,
    powers,
    *,
    laplacian_only=False,
    centre_tol=CENTRE_TOL,
    chunk_bytes=DEFAULT_CHUNK_BYTES,
    n_threads=None,
):
    """Hessian (or Laplacian) of the spline away from the centres, in chunks.

    Parameters
    ----------
    Xq, centers, coef, poly_coef, powers
        As in :func:`evaluate_gradient`.
    laplacian_only : bool, default=False
        Return the trace of the Hessian only.
    centre_tol : float, default=CENTRE_TOL
        Queries closer than this to a centre get NaN.
    chunk_bytes, n_threads
        As in :func:`evaluate_gradient`.

    Returns
    -------
    values : ndarray of shape (n_queries, n_features, n_features, n_targets)
        or (n_queries, n_targets) when ``laplacian_only``.
    near : ndarray of bool, shape (n_queries,)
        Queries within ``centre_tol`` of a centre (their rows are NaN).
    """
    Xq = np.asarray(Xq, dtype=float)
    n_q, d = Xq.shape
    t = coef.shape[1]
    out = np.empty((n_q, t) if laplacian_only else (n_q, d, d, t))
    near = np.zeros(n_q, dtype=bool)
    if n_q == 0:
        return out, near
    rows = _chunk_rows(centers.shape[0], d + 3, chunk_bytes)
    tol2 = float(centre_tol) ** 2

    def work(start):
        stop = min(start + rows, n_q)
        xq = Xq[start:stop]
        diff, d2 = _differences(xq, centers)
        close = d2 <= tol2
        near_q = close.any(axis=1)
        near[start:stop] = near_q
        # Singular terms are replaced by 0 here; their rows become NaN below.
        d2 = np.where(close, 1.0, d2)
        L = np.log(d2) + 1.0
        inv = 2.0 / d2
        diag = L @ coef  # (q, t): the delta_kl term
        if laplacian_only:
            lap = d * diag + 2.0 * (np.where(close, 0.0, 1.0) @ coef)
            for k in range(d):
                lap += polynomial_derivative_matrix(xq, powers, (k, k)) @ poly_coef
            lap[near_q] = np.nan
            out[start:stop] = lap
            return
        for k in range(d):
            Zk = inv * diff[:, :, k]
            for j in range(k, d):
                h = (Zk * diff[:, :, j]) @ coef
                if j == k:
                    h += diag
                h += polynomial_derivative_matrix(xq, powers, (k, j)) @ poly_coef
                h[near_q] = np.nan
                out[start:stop, k, j] = h
                out[start:stop, j, k] = h

    run_chunks(work, list(range(0, n_q, rows)), n_threads)
    return out, near


def near_center_message(n_near, n_queries):
    """Text of the warning for second derivatives requested at a centre."""
    return (
        f"{int(n_near)} of {int(n_queries)} queries lie within {CENTRE_TOL:g} * scale_ "
        "of a training point, where the second derivatives of the thin plate spline "
        "are singular (like log r): NaN returned there."
    )
