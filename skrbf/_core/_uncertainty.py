r"""Posterior standard deviation of a thin plate smoothing spline.

Plain numpy in, numpy out.

The Bayesian reading (Wahba 1978, 1983)
---------------------------------------
Observe ``y_i = s(x_i) + e_i`` with ``e_i ~ N(0, sigma^2 / w_i)``
independent, and give ``s = p + g`` the partially improper prior: a flat
prior on the coefficients of the polynomial ``p`` and, for ``g``, the
zero-mean Gaussian intrinsic random function with generalised covariance
``b phi(|x - x'|)``, ``phi(r) = r^2 log r`` (conditionally positive definite
of order 2). With ``b = sigma^2 / rho`` the posterior mean of ``s`` is the
smoothing spline of the paper's Eq. 5, and the posterior variance of
``s(x)`` is the universal-kriging variance of ``s(x)``:

.. math::

    \operatorname{Var}[s(x) \mid y] = b\,\min_{l:\,P^T l = p(x)}
        \left( l^T (A + \rho W^{-1}) l - 2\, l^T k(x) \right),

``k(x)_j = phi(|x - x_j|)``, ``p(x)`` the monomials at ``x``; the minimiser
``l(x)`` is the spline's equivalent kernel (``s_hat(x) = l(x)^T y``). At the
data sites this is ``sigma^2 H W^{-1}`` (``H`` the hat matrix), not the
frequentist ``sigma^2 H W^{-1} H^T``: the Bayesian variance includes the
smoothing bias.

Projected form (the one the core uses)
--------------------------------------
With ``D = W^(1/2)``, ``A~ = D A D``, ``P~ = D P = Q1 R`` and ``Q2`` an
orthonormal basis of the null space of ``P~^T`` (the fit's Householder
factors), write ``l = D (Q1 v + Q2 c)`` with ``v = R^-T p(x)`` (this
satisfies the constraint for every ``c``). Let
``[h1; h2] = Q^T D k(x)``, ``G11 = Q1^T A~ Q1``, ``G21 = Q2^T A~ Q1``,
``G = Q2^T A~ Q2`` and ``G + rho I = U^T U`` (Cholesky). Minimising over
``c`` gives

.. math::

    \operatorname{Var}[s(x) \mid y] = \frac{\sigma^2}{\rho} \Big(
        v^T G_{11} v + \rho\, v^T v - 2\, v^T h_1
        - \| U^{-T} (h_2 - G_{21} v) \|^2 \Big):

one triangular solve per chunk of queries. The polynomial part enters
through ``v`` (its flat prior makes the first three terms), the data
through the last one.

The noise variance is estimated by ``sigma^2 = RSS_w / (N - tr H)``
(:func:`skrbf._core._criteria.noise_variance`, the one estimator; fields'
``tauHat.GCV``) with ``tr H = n - rho tr((G + rho I)^-1)`` and, on the
``n`` distinct sites, ``RSS_w = rho^2 |mu|^2`` (``mu = D^-1 lam``) plus the
pure error of merged duplicates; ``N`` counts the samples.
The variance treats ``rho`` as fixed (the uncertainty of choosing it is not
included). At ``rho = 0`` the spline interpolates, ``N = tr H`` and the
prior variance ``b = sigma^2 / rho`` is infinite: no posterior variance
exists.

Everything is invariant under the estimators' normalisation
``x_n = (x - shift) / scale`` (with ``rho_n = rho / scale^2``): the variance
is computed in normalised coordinates and needs no change of units.
"""

from typing import NamedTuple

import numpy as np
from scipy import linalg
from scipy.linalg import lapack
from scipy.special import ndtri

from ._criteria import noise_variance
from ._fit import check_unisolvent, fit_tps
from ._kernel import (
    DEFAULT_CHUNK_BYTES,
    blas_context,
    evaluate_tps,
    polynomial_matrix,
    run_chunks,
    tps_kernel,
)
from ._linalg import nullspace, project_vector, projected_system
from ._lowrank import chunk_rows, design_rows
from ._lowrank import path as lowrank_path

__all__ = [
    "INTERVAL_KINDS",
    "NO_POSTERIOR_AT_RHO_ZERO",
    "LowRankPosterior",
    "PosteriorFactor",
    "bootstrap_counts",
    "bootstrap_predictions",
    "check_interval",
    "check_noise_std",
    "fit_rss",
    "lowrank_posterior",
    "noise_std",
    "normal_interval",
    "percentile_band",
    "posterior_factor",
    "posterior_variance",
]


def noise_std(coef, w, rho, trace_hat, *, n_samples=None, pure_error=0.0):
    """Noise standard deviation ``sqrt(RSS_w / (N - tr H))`` of one fit, per target.

    The estimator is :func:`skrbf._core._criteria.noise_variance` (the one
    definition); the residual sum of squares comes from the fit's
    coefficients (:func:`fit_rss`) plus the pure error of merged duplicate
    sites.

    Parameters
    ----------
    coef : ndarray of shape (n, t)
        RBF coefficients of the fit on distinct sites.
    w : ndarray of shape (n,)
        Summed weights of the distinct sites.
    rho : float
        Smoothing parameter (coordinates of the fit).
    trace_hat : float
        ``tr H`` (:attr:`PosteriorFactor.trace_hat`).
    n_samples : int, optional
        Samples with positive weight, duplicates included (default ``n``).
    pure_error : float or ndarray of shape (t,), default=0.0
        Pure-error sum of squares of the duplicates
        (:func:`skrbf._core._criteria.pure_error`).

    Returns
    -------
    ndarray of shape (t,)

    Raises
    ------
    ValueError
        When ``N - tr H`` is not positive (``rho = 0`` interpolates).
    """
    n = coef.shape[0] if n_samples is None else int(n_samples)
    rss = fit_rss(coef, w, rho) + np.asarray(pure_error, dtype=float)
    var = noise_variance(rss[None, :], n, np.array([trace_hat]))[0]
    if not np.isfinite(var).all():
        raise ValueError(
            "The noise estimate RSS / (N - tr H) does not exist at this fit: "
            f"N - tr H = {n - trace_hat:.3g} (the spline interpolates). Give "
            "noise_std or fit with rho > 0."
        )
    return np.sqrt(var)


class PosteriorFactor(NamedTuple):
    """What :func:`posterior_variance` needs from one fit (O(N^2) memory).

    Attributes
    ----------
    centers : ndarray of shape (n, d)
    sqrt_w : ndarray of shape (n,)
    powers : ndarray of shape (m, d)
    rho : float
        Smoothing parameter in the coordinates of ``centers``.
    ns : NullSpace
        Householder factors of ``W^(1/2) P``.
    U : ndarray of shape (n - m, n - m)
        Upper Cholesky factor of ``G + rho I``.
    G11 : ndarray of shape (m, m)
    G21 : ndarray of shape (n - m, m)
    trace_hat : float
        ``tr H = n - rho tr((G + rho I)^-1)``.
    """

    centers: np.ndarray
    sqrt_w: np.ndarray
    powers: np.ndarray
    rho: float
    ns: tuple
    U: np.ndarray
    G11: np.ndarray
    G21: np.ndarray
    trace_hat: float


def _check_rho(rho):
    if not rho > 0:
        raise ValueError(
            "The posterior standard deviation needs rho > 0: at rho = 0 the spline "
            "interpolates, the prior variance sigma^2 / rho of the Bayesian reading is "
            "infinite and N - tr H = 0, so neither the variance nor the noise estimate "
            "exists. Fit with rho > 0 (e.g. chosen by ThinPlateSplineCV)."
        )


def posterior_factor(centers, w, rho, powers, K=None):
    """Factor one fit for :func:`posterior_variance` (``O(n^3)``, once).

    Parameters
    ----------
    centers : ndarray of shape (n, d)
        Distinct, normalised centres of the fit.
    w : ndarray of shape (n,)
        Positive weights of the fit.
    rho : float
        Smoothing parameter in the coordinates of ``centers``; must be > 0.
    powers : ndarray of shape (m, d)
    K : ndarray of shape (n, n), optional
        Kernel matrix of ``centers``.

    Returns
    -------
    PosteriorFactor
    """
    _check_rho(rho)
    centers = np.asarray(centers, dtype=float)
    n = centers.shape[0]
    m = powers.shape[0]
    d = np.sqrt(np.asarray(w, dtype=float))
    with blas_context(n):
        if K is None:
            K = tps_kernel(centers)
        Kt = K if np.all(d == 1.0) else K * d[:, None] * d[None, :]
        ns = nullspace(polynomial_matrix(centers, powers) * d[:, None])
        # Q1 = Q[:, :m] = E - Y T Y[:m]^T explicitly (n x m), then
        # [G11; G21] = Q^T (K~ Q1): O(n^2 m). G = Q2^T K~ Q2 (upper triangle,
        # Fortran order) by the fit's rank-2m update.
        Q1 = -ns.Y @ (ns.T @ ns.Y[:m].T)
        Q1[np.arange(m), np.arange(m)] += 1.0
        G11, G21 = project_vector(ns, Kt @ Q1)
        B = projected_system(ns, Kt)
        del Kt
        B.flat[:: n - m + 1] += rho
        U, info = lapack.dpotrf(B, lower=0, overwrite_a=1, clean=1)
        if info != 0:
            raise ValueError(
                f"The smoothing system at rho={rho:g} (normalised units) is numerically "
                "singular: the posterior variance cannot be computed. Use a larger rho "
                "or merge near-duplicate points."
            )
        Uinv, info = lapack.dtrtri(U, lower=0)
        trace_inv = float(np.einsum("ij,ij->", Uinv, Uinv))
        del Uinv
    trace_hat = float(n - rho * trace_inv)
    return PosteriorFactor(centers, d, np.asarray(powers), float(rho), ns, U, G11, G21, trace_hat)


def fit_rss(coef, w, rho):
    """Weighted residual sum of squares of a fit, per target.

    ``sum_i w_i (y_i - s(x_i))^2 = rho^2 sum_i coef_i^2 / w_i`` on distinct
    points, from the smoothing equations (``lam = rho W (y - s)``).
    """
    coef = np.asarray(coef, dtype=float)
    return float(rho) ** 2 * ((coef**2) / np.asarray(w, dtype=float)[:, None]).sum(axis=0)


def posterior_variance(factor, Xq, *, chunk_bytes=DEFAULT_CHUNK_BYTES, n_threads=None):
    """Posterior variance of ``s(x)`` divided by ``sigma^2``, in chunks.

    Parameters
    ----------
    factor : PosteriorFactor or LowRankPosterior
    Xq : ndarray of shape (n_queries, d)
        Queries, in the coordinates of ``factor.centers``.
    chunk_bytes : int
        Scratch memory per chunk (about three ``n_chunk x n`` float arrays).
    n_threads : int or None
        Threads over chunks; ``None`` means one per CPU, at most 4.

    Returns
    -------
    ndarray of shape (n_queries,)
        ``Var[s(x) | y] / sigma^2`` (the same for every target, which share
        the hat matrix); clipped at 0 against rounding.
    """
    Xq = np.asarray(Xq, dtype=float)
    if isinstance(factor, LowRankPosterior):
        return _lowrank_variance(factor, Xq, chunk_bytes, n_threads)
    n_q = Xq.shape[0]
    n = factor.centers.shape[0]
    out = np.empty(n_q)
    if n_q == 0:
        return out
    rho = factor.rho
    rows = max(1, int(chunk_bytes // (8 * 3 * max(n, 1))))

    def work(start):
        stop = min(start + rows, n_q)
        xq = Xq[start:stop]
        kt = tps_kernel(factor.centers, xq, n_threads=1) * factor.sqrt_w[:, None]  # (n, q)
        h1, h2 = project_vector(factor.ns, kt)
        del kt
        v = linalg.solve_triangular(
            factor.ns.R, polynomial_matrix(xq, factor.powers).T, trans="T", check_finite=False
        )  # (m, q)
        h2 -= factor.G21 @ v
        z = linalg.solve_triangular(factor.U, h2, trans="T", check_finite=False)
        val = (
            np.einsum("iq,iq->q", v, factor.G11 @ v + rho * v - 2.0 * h1)
            - np.einsum("iq,iq->q", z, z)
        ) / rho
        out[start:stop] = np.maximum(val, 0.0)

    run_chunks(work, list(range(0, n_q, rows)), n_threads)
    return out


def bootstrap_counts(n, n_bootstraps, random_state):
    """Bootstrap multiplicities of ``n`` sites: ``(n_bootstraps, n)`` ints.

    ``random_state`` is a ``numpy.random.RandomState`` (as returned by
    ``sklearn.utils.check_random_state``); each row sums to ``n``.
    """
    return random_state.multinomial(n, np.full(n, 1.0 / n), size=n_bootstraps)


def bootstrap_predictions(centers, y, w, rho, powers, Xq, counts, K=None):
    """Predictions of refits at a fixed ``rho`` with bootstrap weights.

    Refit ``b`` solves the smoothing problem with weights ``w * counts[b]``
    (sites with count 0 drop out), the weighted form of fitting the
    bootstrap sample with its repeats, at the same ``rho``.

    Parameters
    ----------
    centers : ndarray of shape (n, d)
        Distinct, normalised sites of the original fit.
    y : ndarray of shape (n, t)
        Their (weight-averaged) targets.
    w : ndarray of shape (n,)
        Their weights.
    rho : float
        Smoothing parameter in the coordinates of ``centers``.
    powers : ndarray of shape (m, d)
    Xq : ndarray of shape (n_queries, d)
        Queries in the coordinates of ``centers``.
    counts : ndarray of shape (n_bootstraps, n)
        Bootstrap multiplicities (:func:`bootstrap_counts`).
    K : ndarray of shape (n, n), optional
        Kernel matrix of ``centers`` (sliced for every refit).

    Returns
    -------
    ndarray of shape (n_bootstraps, n_queries, t)

    Raises
    ------
    ValueError
        When a resample does not determine the polynomial part (too few
        distinct sites drawn).
    """
    if K is None:
        K = tps_kernel(centers)
    out = np.empty((counts.shape[0], Xq.shape[0], y.shape[1]))
    for b, c in enumerate(counts):
        keep = np.flatnonzero(c > 0)
        Xb = centers[keep]
        check_unisolvent(Xb, int(powers.sum(axis=1).max()), what="distinct bootstrap sites")
        fit = fit_tps(Xb, y[keep], w[keep] * c[keep], rho, powers, K=K[np.ix_(keep, keep)])
        out[b] = evaluate_tps(Xq, Xb, fit.coef, fit.poly_coef, powers)
    return out


#: The kinds of :meth:`~skrbf.ThinPlateSplineRegressor.predict_interval`.
INTERVAL_KINDS = ("confidence", "prediction", "bootstrap")

#: Why no posterior variance exists at rho = 0.
NO_POSTERIOR_AT_RHO_ZERO = (
    "The posterior standard deviation needs rho > 0: at rho = 0 the spline "
    "interpolates, N - tr H = 0 (no noise estimate) and the prior variance "
    "sigma^2 / rho of its Bayesian reading is infinite, so no posterior variance "
    "exists (also with noise_std given). Fit with rho > 0."
)


def check_noise_std(noise_std, n_targets):
    """A user's ``noise_std`` as an array of shape ``(n_targets,)``."""
    sigma = np.asarray(noise_std, dtype=float)
    if sigma.ndim == 0:
        sigma = np.full(n_targets, float(sigma))
    if sigma.shape != (n_targets,) or not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
        raise ValueError(
            "noise_std must be a non-negative finite float or an array of shape "
            f"(n_targets,) = ({n_targets},); got {noise_std!r}."
        )
    return sigma


def check_interval(kind, coverage, n_bootstraps):
    """Validate the arguments of ``predict_interval``; returns ``coverage``."""
    if kind not in INTERVAL_KINDS:
        raise ValueError(f"kind must be one of {INTERVAL_KINDS}; got {kind!r}.")
    if isinstance(coverage, bool) or not isinstance(coverage, (int, float, np.floating)):
        coverage = None
    if coverage is None or not 0.0 < float(coverage) < 1.0:
        raise ValueError(f"coverage must be a float in (0, 1); got {coverage!r}.")
    if kind == "bootstrap" and (
        isinstance(n_bootstraps, bool)
        or not isinstance(n_bootstraps, (int, np.integer))
        or n_bootstraps < 2
    ):
        raise ValueError(f"n_bootstraps must be an int >= 2; got {n_bootstraps!r}.")
    return float(coverage)


def normal_interval(pred, std, sigma, kind, coverage):
    """``pred -+ z std`` (``"confidence"``) or ``-+ z sqrt(std^2 + sigma^2)``.

    ``std`` and ``pred`` have shape ``(n, t)``, ``sigma`` shape ``(t,)``;
    ``z`` is the normal quantile of ``(1 + coverage) / 2``.
    """
    if kind == "prediction":
        std = np.sqrt(std**2 + sigma[None, :] ** 2)
    half = ndtri(0.5 + coverage / 2.0) * std
    return pred - half, pred + half


def percentile_band(preds, coverage):
    """Pointwise percentile interval of bootstrap predictions (axis 0)."""
    alpha = 1.0 - coverage
    lower, upper = np.quantile(preds, [alpha / 2.0, 1.0 - alpha / 2.0], axis=0)
    return lower, upper


class LowRankPosterior(NamedTuple):
    """Posterior of a rank-reduced fit (``O(k^2)`` memory).

    For the rank-reduced spline ``s(x) = z(x)^T theta`` (basis ``z`` of
    :mod:`._lowrank`, penalty ``theta^T S theta``) the same Bayesian reading
    (flat prior on the unpenalised directions, Gaussian with precision
    ``rho S / sigma^2`` on the penalised ones) gives the posterior covariance
    ``sigma^2 (Z^T W Z + rho S)^-1`` of ``theta`` (Wood 2006; mgcv's
    ``se.fit``), so ``Var[s(x)] = sigma^2 sum_j (z(x)^T T)_j^2 inv_j`` with
    the pencil's ``T`` and inverse denominators ``inv_j = 1 / (b_j + rho
    s_j / alpha)``: ``O(k^2)`` per query. At the data sites of a basis
    centred on all the distinct sites (no truncation) it equals the exact
    spline's ``sigma^2 H W^-1``; between them the rank-reduced posterior
    omits the prior variance outside its span. ``sigma`` is
    :func:`skrbf._core._criteria.noise_variance` of the fit's RSS and
    ``tr H`` (``None`` when ``N = tr H``).
    """

    basis: tuple
    T: np.ndarray
    inv: np.ndarray
    sigma: object


def lowrank_posterior(basis, pencil, rho):
    """:class:`LowRankPosterior` of the rank-reduced fit at ``rho`` (normalised)."""
    pf = lowrank_path(pencil, np.array([float(rho)]))
    var = noise_variance(pf.rss, pencil.n, pf.dof)[0]
    sigma = np.sqrt(var) if np.all(np.isfinite(var)) else None
    return LowRankPosterior(basis, pencil.T, pf.inv[:, 0].copy(), sigma)


def _lowrank_variance(post, Xq, chunk_bytes, n_threads):
    n_q = Xq.shape[0]
    out = np.empty(n_q)
    rows = chunk_rows(post.basis, chunk_bytes=chunk_bytes)

    def work(start):
        stop = min(start + rows, n_q)
        E = design_rows(post.basis, Xq[start:stop]) @ post.T
        E *= E
        out[start:stop] = E @ post.inv

    if n_q:
        run_chunks(work, list(range(0, n_q, rows)), n_threads)
    return out
