r"""Selection criteria shared by every smoothing path: REML, noise variance, dof.

Plain numpy in, numpy out. Each definition here is THE one definition: the
exact path (:class:`~skrbf.ThinPlateSplineCV`), the rank-reduced large-N
path and the local smoothers call these functions with their own spectral
quantities.

The generic spectral form
-------------------------
Every penalised least-squares smoother in skrbf can be rotated to a basis
that is orthonormal for the (weighted) data term: ``p`` penalised
directions with penalty-to-data generalised eigenvalues ``s_j > 0``,
``n_null`` unpenalised directions (``s_j = 0``: the polynomial part), the
data rotated into that basis ``q_j`` and the weighted residual sum of
squares outside the span ``r0`` (for the exact spline on merged duplicate
sites: the pure-error sum of squares ``sum_i w_i (y_i - ybar_{g(i)})^2``).
The functions below take ``ev_j = 1 / s_j``, the *data-to-penalty*
eigenvalues, because then zero eigenvalues (directions the penalty forbids,
e.g. near-coalescent sites) and ``rho = 0`` are both harmless. With the
shrinkage factors

.. math::

    t_j(\rho) = \frac{ev_j}{ev_j + \rho} \in [0, 1]

(``t_j = 1`` at ``rho = 0`` for ``ev_j > 0``; ``t_j = 0`` for ``ev_j = 0``)

- the hat-matrix eigenvalues are ``1`` (``n_null`` times) and ``t_j``, so
  ``trace(H) = n_null + sum_j t_j`` (:func:`effective_dof`);
- the weighted residual sum of squares is
  ``RSS_w = r0 + sum_j q_j^2 (1 - t_j)^2`` (:func:`weighted_rss`);
- the minimized objective is
  ``RSS_w + rho J = r0 + sum_j q_j^2 (1 - t_j)`` (:func:`penalized_rss`).

For the exact thin plate spline (:mod:`._path`): ``ev`` are the eigenvalues
of the projected kernel ``G = Q2^T W^(1/2) K W^(1/2) Q2`` and
``q = V^T Q2^T W^(1/2) y`` (``Spectral.beta``), ``n_null = m`` polynomial
terms. For a pencil ``(R^T R, S)`` (data Gram, penalty) use
:func:`spectral_from_pencil`.

REML
----
The smoothing spline is the posterior mean of the mixed model
``y = P a + f + e`` with ``a`` flat, ``f`` Gaussian with (generalised)
covariance ``b K`` and ``e ~ N(0, sigma^2 W^-1)``, ``rho = sigma^2 / b``
(Wahba 1985; Wood 2011). The restricted likelihood is the likelihood of the
``N - n_null`` orthonormal contrasts of ``W^(1/2) y`` that annihilate the
polynomial; its covariance has eigenvalues ``sigma^2 (1 + ev_j / rho)`` and
``sigma^2`` (the remaining ``N - n_null - p`` directions). Profiling
``sigma^2`` out (per target) gives

.. math::

    \hat\sigma^2_R = \frac{r_0 + \sum_j q_j^2 (1 - t_j)}{N - n_{null}},
    \qquad
    -2 l_R(\rho) = (N - n_{null}) \bigl(\log(2\pi\hat\sigma^2_R) + 1\bigr)
                   + \sum_j \log(1 + ev_j / \rho),

where ``N`` counts the samples with positive weight (duplicates included).
:func:`reml_criterion` returns ``-l_R`` (half of this; lower is better).
This is exactly minus the log density of the orthonormal contrasts: the
rho-independent constants ``-1/2 sum_i log w_i`` (the weights' Jacobian)
and ``1/2 log|P~^T P~|`` (Harville's normalization of the contrasts) are
left out. In Wood's (2011) notation with ``s_j = 1 / ev_j`` the log
determinant term is ``sum_j log(1 + 1 / (rho s_j))``.

At ``rho = 0`` (interpolation) the value is finite when there is no
residual degree of freedom outside the penalised span (``N - n_null = p``:
distinct sites, exact spline; then ``-2 l_R(0) = p (log(2 pi S / p) + 1) +
sum_j log ev_j`` with ``S = sum_j q_j^2 / ev_j``), unlike GCV. With pure
error or a rank-reduced basis (``N - n_null > p``) the restricted
likelihood tends to zero as ``rho -> 0`` and the value is ``+inf``.

References
----------
G. Wahba, "A comparison of GCV and GML for choosing the smoothing parameter
in the generalized spline smoothing problem", Ann. Statist. 13 (1985).

S. N. Wood, "Fast stable restricted maximum likelihood and marginal
likelihood estimation of semiparametric generalized linear models",
J. R. Statist. Soc. B 73 (2011).
"""

import numpy as np

from ._tolerances import singular_tolerance

__all__ = [
    "effective_dof",
    "noise_variance",
    "penalized_rss",
    "pure_error",
    "reml_criterion",
    "shrinkage",
    "spectral_from_pencil",
    "weighted_rss",
]


def _zero_eigenvalues(ev):
    """Mask of numerically zero (or rounded negative) eigenvalues, per problem."""
    p = ev.shape[-1]
    top = np.abs(ev).max(axis=-1, keepdims=True) if p else np.ones(ev.shape[:-1] + (1,))
    return ev <= singular_tolerance(max(p, 1), top)


def _as_rhos(rhos):
    rhos = np.asarray(rhos, dtype=float)
    if rhos.ndim == 0:
        rhos = rhos[None]
    if np.any(rhos < 0) or not np.all(np.isfinite(rhos)):
        raise ValueError("rhos must be finite and >= 0.")
    return rhos


def _r0(r0):
    """``r0`` broadcastable against ``(..., R, t)``."""
    r0 = np.asarray(r0, dtype=float)
    return r0 if r0.ndim == 0 else r0[..., None, :]


def shrinkage(ev, rhos):
    """Shrinkage factors ``t_j = ev_j / (ev_j + rho)`` of shape ``(..., p, R)``.

    Parameters
    ----------
    ev : ndarray of shape (..., p)
        Data-to-penalty eigenvalues (``>= 0``; rounded negatives and values
        below ``p * eps * max(ev)`` count as 0).
    rhos : ndarray of shape (R,) or (..., R)
        Smoothing parameters, ``>= 0``.

    Returns
    -------
    ndarray of shape (..., p, R)
        ``1`` at ``rho = 0`` for positive ``ev_j``; ``0`` for zero ``ev_j``
        at every rho.

    Examples
    --------
    >>> import numpy as np
    >>> shrinkage(np.array([0.0, 1.0, 3.0]), np.array([0.0, 1.0]))
    array([[0.  , 0.  ],
           [1.  , 0.5 ],
           [1.  , 0.75]])
    """
    ev = np.asarray(ev, dtype=float)
    rhos = _as_rhos(rhos)
    zero = _zero_eigenvalues(ev)[..., :, None]
    e = np.where(zero, 0.0, ev[..., :, None])
    den = e + rhos[..., None, :]
    return np.where(zero, 0.0, e / np.where(zero, 1.0, den))


def effective_dof(ev, rhos, n_null):
    """Effective degrees of freedom ``trace(H) = n_null + sum_j t_j``.

    The one definition of the effective dof (fields' ``eff.df``, mgcv's
    ``edf`` summed), for any path given in the spectral form of this module.

    Parameters
    ----------
    ev : ndarray of shape (..., p)
        Data-to-penalty eigenvalues.
    rhos : ndarray of shape (R,) or (..., R)
    n_null : int or ndarray of shape (...)
        Number of unpenalised directions (polynomial terms).

    Returns
    -------
    ndarray of shape (..., R)

    Examples
    --------
    >>> import numpy as np
    >>> effective_dof(np.array([1.0, 3.0]), np.array([0.0, 1.0]), 3)
    array([5.  , 4.25])
    """
    t = shrinkage(ev, rhos)
    return np.asarray(n_null, dtype=float)[..., None] + t.sum(axis=-2)


def weighted_rss(ev, q, rhos, r0=0.0):
    """Weighted residual sum of squares ``r0 + sum_j q_j^2 (1 - t_j)^2``.

    Parameters
    ----------
    ev : ndarray of shape (..., p)
    q : ndarray of shape (..., p, t)
        The data in the data-orthonormal rotated basis (penalised directions).
    rhos : ndarray of shape (R,) or (..., R)
    r0 : float or ndarray of shape (..., t), default=0
        Weighted residual sum of squares outside the span of the basis
        (pure error of merged duplicate sites).

    Returns
    -------
    ndarray of shape (..., R, t)
        ``sum_i w_i (y_i - s(x_i))^2`` over all samples.
    """
    u = 1.0 - shrinkage(ev, rhos)
    q2 = np.asarray(q, dtype=float) ** 2
    return _r0(r0) + np.einsum("...pr,...pt->...rt", u * u, q2)


def penalized_rss(ev, q, rhos, r0=0.0):
    """The minimized objective ``RSS_w + rho J = r0 + sum_j q_j^2 (1 - t_j)``.

    Same arguments and shape as :func:`weighted_rss`.
    """
    u = 1.0 - shrinkage(ev, rhos)
    q2 = np.asarray(q, dtype=float) ** 2
    return _r0(r0) + np.einsum("...pr,...pt->...rt", u, q2)


def noise_variance(rss, n_samples, dof):
    """The noise variance estimate ``sigma^2 = RSS_w / (N - trace(H))``.

    The one estimator of the noise variance (``noise_std_`` is its square
    root): the weighted residual sum of squares over all samples (the pure
    error of duplicate sites included) divided by the residual degrees of
    freedom, as fields reports ``shat.GCV``. ``N`` counts the samples with
    positive weight, duplicates included. With unit weights it estimates the
    noise variance; with weights ``w_i`` it estimates ``sigma^2`` in
    ``var(e_i) = sigma^2 / w_i``.

    Parameters
    ----------
    rss : ndarray of shape (..., R, t)
        Weighted residual sum of squares (:func:`weighted_rss`).
    n_samples : int or ndarray of shape (...)
        Number of samples with positive weight.
    dof : ndarray of shape (..., R)
        ``trace(H)`` (:func:`effective_dof`).

    Returns
    -------
    ndarray of shape (..., R, t)
        NaN where ``N - trace(H)`` is not positive (numerically): at
        ``rho = 0`` on distinct sites the fit interpolates and the estimate
        does not exist.

    Examples
    --------
    >>> import numpy as np
    >>> noise_variance(np.array([[2.0], [0.0]]), 10, np.array([6.0, 10.0]))
    array([[0.5],
           [nan]])
    """
    n = np.asarray(n_samples, dtype=float)
    resid_dof = n[..., None] - np.asarray(dof, dtype=float)
    ok = resid_dof > 1e-8 * np.maximum(n[..., None], 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ok[..., None], rss / np.where(ok, resid_dof, 1.0)[..., None], np.nan)


def pure_error(group_of, w, y, n_groups=None):
    """Pure-error sum of squares of duplicate sites and the sample count.

    Parameters
    ----------
    group_of : ndarray of shape (N,)
        Location of each sample (``X[i] == X_unique[group_of[i]]``).
    w : ndarray of shape (N,)
        Non-negative weights.
    y : ndarray of shape (N, t)
    n_groups : int, optional

    Returns
    -------
    r0 : ndarray of shape (t,)
        ``sum_i w_i (y_i - ybar_{g(i)})^2`` with ``ybar`` the weighted mean
        of each location (0 without duplicates).
    n_samples : int
        Number of samples with positive weight.

    Examples
    --------
    >>> import numpy as np
    >>> r0, n = pure_error(np.array([0, 0, 1]), np.ones(3), np.array([[1.0], [3.0], [5.0]]))
    >>> r0, n
    (array([2.]), 3)
    """
    group_of = np.asarray(group_of)
    w = np.asarray(w, dtype=float)
    y = np.asarray(y, dtype=float)
    G = int(group_of.max()) + 1 if n_groups is None and group_of.size else (n_groups or 0)
    wg = np.bincount(group_of, weights=w, minlength=G)
    sums = np.zeros((G, y.shape[1]))
    np.add.at(sums, group_of, w[:, None] * y)
    mean = np.divide(sums, wg[:, None], out=np.zeros_like(sums), where=wg[:, None] > 0)
    r = y - mean[group_of]
    return np.einsum("i,it->t", w, r * r), int(np.count_nonzero(w > 0))


def spectral_from_pencil(s, q):
    """The spectral form of a penalised least-squares pencil.

    For a basis rotated so that the data Gram is the identity and the
    penalty is ``diag(s)`` (generalised eigenvalues of ``(S, R^T R)``),
    directions with ``s_j`` numerically zero are unpenalised (they join
    ``n_null``) and the others get ``ev_j = 1 / s_j``.

    Directions the data do not see (fewer rows than basis functions) have
    ``s_j = inf``: they are fully penalised (``ev_j = 0``, in neither
    ``n_unpenalised`` nor the tolerance, which is relative to the largest
    finite ``s_j``).

    Parameters
    ----------
    s : ndarray of shape (p_all,)
        Penalty-to-data generalised eigenvalues (rounded negatives allowed;
        ``inf`` for a direction the data do not see).
    q : ndarray of shape (p_all, t)
        Rotated data.

    Returns
    -------
    ev : ndarray of shape (p,)
    q_penalised : ndarray of shape (p, t)
    n_unpenalised : int
        Number of directions with ``s_j = 0``; add the rest of the null space
        (if any) to get ``n_null``.

    Examples
    --------
    >>> import numpy as np
    >>> ev, qp, n0 = spectral_from_pencil(np.array([0.0, 2.0, 4.0]), np.ones((3, 1)))
    >>> ev, n0
    (array([0.5 , 0.25]), 1)
    >>> spectral_from_pencil(np.array([0.0, 2.0, np.inf]), np.ones((3, 1)))[::2]
    (array([0.5, 0. ]), 1)
    """
    s = np.asarray(s, dtype=float)
    q = np.asarray(q, dtype=float)
    finite = np.isfinite(s)
    zero = np.zeros(s.shape, dtype=bool)
    zero[finite] = _zero_eigenvalues(s[finite])
    return 1.0 / s[~zero], q[~zero], int(np.count_nonzero(zero))


def reml_criterion(ev, q, rhos, *, n_samples, n_null, r0=0.0):
    r"""Negative restricted log-likelihood ``-l_R(rho)``, noise variance profiled out.

    See the module docstring for the model and the constants. Computed in
    ``O(p)`` per rho and target, vectorised over rhos, targets and leading
    batch dimensions.

    Parameters
    ----------
    ev : ndarray of shape (..., p)
        Data-to-penalty eigenvalues (``1 / s_j``; zero allowed).
    q : ndarray of shape (..., p, t)
        Data in the rotated basis.
    rhos : ndarray of shape (R,) or (..., R)
        Smoothing parameters ``>= 0``, in the units of ``ev``.
    n_samples : int or ndarray of shape (...)
        ``N``: samples with positive weight, duplicates included.
    n_null : int or ndarray of shape (...)
        Unpenalised directions (polynomial terms).
    r0 : float or ndarray of shape (..., t), default=0
        Weighted residual sum of squares outside the span (pure error).

    Returns
    -------
    ndarray of shape (..., R, t)
        ``-l_R`` per target (lower is better). Finite at ``rho = 0`` when
        ``N - n_null`` equals the number of positive ``ev`` (no residual
        degrees of freedom), ``+inf`` there otherwise.

    Examples
    --------
    >>> import numpy as np
    >>> ev, q = np.array([1.0, 2.0]), np.array([[1.0], [-1.0]])
    >>> v = reml_criterion(ev, q, np.array([0.0, 1.0]), n_samples=5, n_null=3)
    >>> v.shape, bool(np.all(np.isfinite(v)))
    ((2, 1), True)
    """
    ev = np.asarray(ev, dtype=float)
    q = np.asarray(q, dtype=float)
    rhos = _as_rhos(rhos)
    n_r = np.asarray(n_samples, dtype=float) - np.asarray(n_null, dtype=float)  # (...)
    if np.any(n_r <= 0):
        raise ValueError("REML needs more samples with positive weight than polynomial terms.")
    zero = _zero_eigenvalues(ev)  # (..., p)
    pos = ~zero
    e = np.where(pos, ev, 1.0)[..., :, None]  # (..., p, 1)
    q2 = q * q
    # Fully penalised directions (ev = 0) are residual at every rho.
    r0z = np.asarray(r0, dtype=float) + np.einsum("...p,...pt->...t", zero.astype(float), q2)
    rho = rhos[..., None, :]  # (..., 1, R)
    k_pos = pos.sum(axis=-1).astype(float)  # (...)
    positive_rho = rho > 0
    safe_rho = np.where(positive_rho, rho, 1.0)
    inv = np.where(pos[..., :, None], 1.0 / (e + rho), 0.0)  # (..., p, R)
    S = np.einsum("...pr,...pt->...rt", inv, q2)  # sum q^2 / (ev + rho), (..., R, t)
    # log det term: sum log(ev + rho) - k_pos log rho  (= sum log(1 + ev/rho)).
    logdet_num = np.where(pos[..., :, None], np.log(e + rho), 0.0).sum(axis=-2)  # (..., R)
    rho1 = safe_rho[..., 0, :]  # (..., R)
    nr = n_r[..., None, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        # rho > 0:  n_r log(r0z + rho S) - k_pos log rho + sum log(ev + rho)
        val_pos = (
            nr * np.log(r0z[..., None, :] + rho1[..., :, None] * S)
            - (k_pos[..., None] * np.log(rho1))[..., None]
            + logdet_num[..., None]
        )
        # rho = 0: finite only without residual degrees of freedom.
        no_resid = (n_r == k_pos)[..., None, None]
        finite0 = nr * np.log(S) + logdet_num[..., None]
        limit0 = np.where(r0z[..., None, :] > 0, np.inf, -np.inf)
        val0 = np.where(no_resid, finite0, limit0)
    val = np.where(positive_rho[..., 0, :, None], val_pos, val0)
    const = nr * (np.log(2.0 * np.pi / nr) + 1.0)
    return 0.5 * (val + const)
