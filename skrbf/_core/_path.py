"""The rho-path engine: one eigendecomposition serves every rho.

For the weighted smoothing system in the transformed form of
:mod:`._linalg` (``A~ = D A D``, ``P~ = D P``, ``y~ = D y``, ``lam = D mu``)
let ``G = Q2^T A~ Q2 = V diag(ev) V^T`` and ``U = Q2 V`` (orthonormal
columns spanning the null space of ``P~^T``). Then for every rho

    c(rho)   = (V^T Q2^T y~) / (ev + rho)          (coefficients in U)
    mu(rho)  = U c(rho)
    a(rho)   = R^-1 (Q1^T y~ - Q1^T A~ U c(rho))   (polynomial part)

and, on the training points, the residual is ``y - s = rho mu / d``, the
diagonal of ``I - H`` is ``rho * sum_k U_ik^2 / (ev_k + rho)`` and
``trace(H) = m + sum_k ev_k / (ev_k + rho)``. So each rho costs only
matrix-vector work, and exact leave-one-out residuals are
``e_i = mu_i / (d_i sum_k U_ik^2 / (ev_k + rho))`` (Rippa's rule at
``rho = 0``).

Every function takes leading batch dimensions: many small problems of the
same size are stacked and go through numpy's batched LAPACK at once.
"""

from typing import NamedTuple

import numpy as np
from scipy import linalg
from scipy.linalg import lapack

from ._criteria import effective_dof
from ._fit import group_sums
from ._kernel import blas_context, single_blas_thread
from ._linalg import (
    NullSpace,
    lift,
    linalg_solve_triangular,
    nullspace,
    project_blocks,
    project_vector,
)
from ._tolerances import UNISOLVENT_RTOL, rho_is_polynomial_limit, singular_tolerance

__all__ = [
    "PathFit",
    "Spectral",
    "decompose",
    "gcv_score",
    "path_coefficients",
    "path_fit_criteria",
    "path_hat_diag",
    "path_mu",
    "path_polynomial",
    "path_predict",
    "path_trace_hat",
    "rho_fraction",
    "rho_grid_from_spectrum",
]


class Spectral(NamedTuple):
    """One (or a stack of) spectral decomposition(s) of the smoothing system.

    Shapes, with ``n`` points, ``m`` polynomial terms, ``k = n - m`` and
    ``t`` targets (leading batch dimensions omitted):
    ``ev (k,)``, ``U (n, k)``, ``beta (k, t)``, ``h1 (m, t)``,
    ``C1 (m, k)``, ``R (m, m)``, ``d (n,)``, ``V (k, k)`` (eigenvectors,
    ``U = Q2 V``) and the null space ``ns``. ``U`` is ``None`` when not
    asked for (predictions then apply ``Q2`` to the query kernel instead).
    """

    ev: np.ndarray
    U: object
    beta: np.ndarray
    h1: np.ndarray
    C1: np.ndarray
    R: np.ndarray
    d: np.ndarray
    V: np.ndarray
    ns: NullSpace


def kernel_times_q2(ns, Kq):
    """``Kq Q2`` for ``Kq`` of shape ``(..., q, n)``: ``(Kq - (Kq Y) T Y^T)[..., m:]``."""
    m = ns.Y.shape[-1]
    return Kq[..., m:] - ((Kq @ ns.Y) @ ns.T) @ np.swapaxes(ns.Y[..., m:, :], -1, -2)


def decompose(K, P, y, d=None, *, with_U=True):
    """Spectral decomposition of the smoothing system for every rho.

    Parameters
    ----------
    K : ndarray of shape (..., n, n)
        Kernel matrix of distinct points (normalized coordinates).
    P : ndarray of shape (..., n, m)
        Polynomial matrix, full column rank.
    y : ndarray of shape (..., n, t)
    d : ndarray of shape (..., n), optional
        Square roots of the (positive) weights; ``None`` means unit weights.
    with_U : bool, default=True
        Form ``U = Q2 V`` (needed for fitted values and the hat matrix, not
        for predictions at other points).

    Returns
    -------
    Spectral
    """
    if d is None:
        d = np.ones(K.shape[:-1])
        Kt, Pt, yt = K, P, y
    else:
        Kt = K * d[..., :, None] * d[..., None, :]
        Pt = P * d[..., :, None]
        yt = y * d[..., :, None]
    with blas_context(K.shape[-1]):
        return _decompose(Kt, Pt, yt, d, with_U)


def _decompose(Kt, Pt, yt, d, with_U):
    ns = nullspace(Pt)
    G22, G12 = project_blocks(ns, Kt)
    if G22.ndim == 2 and G22.shape[0] > 64:
        # One large problem: LAPACK's divide and conquer is the fastest here.
        ev, V = linalg.eigh(G22, driver="evd", check_finite=False, overwrite_a=True)
    else:
        ev, V = np.linalg.eigh(G22)
    U = lift(ns, V) if with_U else None
    h1, b2 = project_vector(ns, yt)
    Vt = np.swapaxes(V, -1, -2)
    return Spectral(ev, U, Vt @ b2, h1, G12 @ V, ns.R, d, V, ns)


def _rho_denominator(ev, rhos):
    """``ev[..., k, None] + rho[..., None, R]``; rhos (R,) or (..., R)."""
    rhos = np.asarray(rhos, dtype=float)
    return ev[..., :, None] + rhos[..., None, :]


def _truncation(ev):
    """Eigenvalues at or below this are numerically zero (per problem)."""
    k = ev.shape[-1]
    top = np.abs(ev).max(axis=-1, keepdims=True) if k else np.ones(ev.shape[:-1] + (1,))
    return singular_tolerance(k, top)


def _inverse_denominator(ev, rhos):
    """``1 / (ev + rho)``, 0 where ``ev + rho`` is numerically zero: (..., k, R)."""
    den = _rho_denominator(ev, rhos)
    ok = den > _truncation(ev)[..., None]
    return np.where(ok, 1.0 / np.where(ok, den, 1.0), 0.0)


def path_coefficients(sp, rhos):
    """``c(rho)`` of shape ``(..., k, R, t)``.

    Where ``ev + rho`` is numerically zero (``rho = 0`` on near-duplicate
    points) the component is dropped: the minimum-norm solution, as in
    :func:`._linalg.solve_projected`.
    """
    return sp.beta[..., :, None, :] * _inverse_denominator(sp.ev, rhos)[..., None]


def path_mu(sp, c):
    """``mu = U c`` of shape ``(..., n, R, t)``."""
    k, R, t = c.shape[-3:]
    flat = c.reshape(c.shape[:-3] + (k, R * t))
    return (sp.U @ flat).reshape(sp.U.shape[:-1] + (R, t))


def path_polynomial(sp, c):
    """Polynomial coefficients ``a`` of shape ``(..., m, R, t)``."""
    k, R, t = c.shape[-3:]
    flat = c.reshape(c.shape[:-3] + (k, R * t))
    rhs = sp.h1[..., :, None, :] - (sp.C1 @ flat).reshape(sp.C1.shape[:-1] + (R, t))
    m = sp.R.shape[-1]
    rhs_flat = rhs.reshape(rhs.shape[:-3] + (m, R * t))
    return linalg_solve_triangular(sp.R, rhs_flat).reshape(rhs.shape)


def path_predict(sp, c, a, Kq, Pq):
    """Predictions at query points for every rho: shape ``(..., q, R, t)``.

    ``Kq`` (``(..., q, n)``) is the kernel between queries and the fitted
    points, ``Pq`` (``(..., q, m)``) the queries' polynomial matrix.
    """
    Kd = Kq * sp.d[..., None, :]
    E = Kd @ sp.U if sp.U is not None else kernel_times_q2(sp.ns, Kd) @ sp.V  # (..., q, k)
    k, R, t = c.shape[-3:]
    m = a.shape[-3]
    f = E @ c.reshape(c.shape[:-3] + (k, R * t))
    f += Pq @ a.reshape(a.shape[:-3] + (m, R * t))
    return f.reshape(Kq.shape[:-1] + (R, t))


def path_hat_diag(sp, rhos):
    """``sum_k U_ik^2 / (ev_k + rho)`` of shape ``(..., n, R)``.

    The diagonal of ``I - H`` is ``rho`` times this; at ``rho = 0`` it is
    the diagonal of the inverse needed by Rippa's rule.
    """
    return (sp.U * sp.U) @ _inverse_denominator(sp.ev, rhos)


def path_trace_hat(sp, rhos):
    """``trace(H) = m + sum_k ev_k / (ev_k + rho)`` of shape ``(..., R)``.

    The effective degrees of freedom of :func:`._criteria.effective_dof` (the
    one definition) for the spectral form ``sp``.
    """
    return effective_dof(sp.ev, rhos, sp.R.shape[-1])


class PathFit(NamedTuple):
    """Fitted values and exact leave-one-out predictions along a rho path.

    Shapes (leading batch dimensions omitted): ``fitted`` and ``loo``
    ``(n, R, t)`` (the fit and the exact leave-one-out prediction at each
    fitted point), ``mu`` ``(n, R, t)``, ``coef`` ``(k, R, t)``, ``dof``
    ``(R,)`` (``trace(H)``).
    """

    fitted: np.ndarray
    loo: np.ndarray
    mu: np.ndarray
    coef: np.ndarray
    dof: np.ndarray


def rho_fraction(ev, rhos):
    """``rho / (ev + rho)`` as ``1 / (ev / rho + 1)``: (..., k, R).

    Exactly 1 at ``rho = inf`` (the least-squares polynomial limit), 0 at
    ``rho = 0`` and where ``ev + rho`` is numerically zero. With the
    eigenvectors ``U`` of the same decomposition,
    ``(U * U) @ rho_fraction(ev, rhos)`` is
    ``rho * sum_k U_ik^2 / (ev_k + rho)``, the diagonal of ``I - H`` (module
    docstring), for every rho at once.

    Parameters
    ----------
    ev : ndarray of shape (..., k)
        Eigenvalues of the projected kernel (``Spectral.ev``).
    rhos : array-like of shape (R,) or (..., R)
        Smoothing parameters, ``0 <= rho <= inf``.

    Returns
    -------
    ndarray of shape (..., k, R)

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf._core._path import rho_fraction
    >>> rho_fraction(np.array([3.0, 1.0]), [0.0, 1.0, np.inf])
    array([[0.  , 0.25, 1.  ],
           [0.  , 0.5 , 1.  ]])
    """
    den = _rho_denominator(ev, rhos)
    rhos = np.asarray(rhos, dtype=float)[..., None, :]
    ok = (den > _truncation(ev)[..., None]) & (rhos > 0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        frac = 1.0 / (ev[..., :, None] / np.where(ok, rhos, 1.0) + 1.0)
    return np.where(ok, frac, 0.0)


def path_fit_criteria(sp, y, rhos):
    """Fitted values, exact LOO predictions and trace(H) for every rho.

    ``y`` ``(..., n, t)`` are the targets the decomposition was made for
    (before weighting); ``rhos`` ``(R,)`` or ``(..., R)``. On the fitted
    points ``y - s = rho mu / d``; the LOO residual is
    ``mu / (d * sum_k U_ik^2 / (ev_k + rho))`` (Rippa's rule at rho = 0).
    For ``rho > 0`` both are computed from ``rho / (ev + rho)``, so that
    every rho up to ``inf`` (the weighted least-squares polynomial) is
    finite.
    """
    rhos = np.asarray(rhos, dtype=float)
    inv = _inverse_denominator(sp.ev, rhos)
    positive = rhos[..., None, :] > 0
    wts = np.where(positive, rho_fraction(sp.ev, rhos), inv)  # (..., k, R)
    c = sp.beta[..., :, None, :] * inv[..., None]
    num = path_mu(sp, sp.beta[..., :, None, :] * wts[..., None])  # rho mu (mu at rho = 0)
    den = ((sp.U * sp.U) @ wts)[..., None]  # rho * hat diag (hat diag at rho = 0)
    r = rhos[..., None, :, None]
    d = sp.d[..., :, None, None]
    pos = positive[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = np.where(pos, num / np.where(pos, r, 1.0), num)
        fitted = y[..., :, None, :] - np.where(pos, num, 0.0) / d
        loo = y[..., :, None, :] - num / (d * den)
    return PathFit(fitted, loo, mu, c, path_trace_hat(sp, rhos))


def gcv_score(y, pred, w, dof, rhos):
    """Generalized cross-validation over the samples, for every rho.

    ``n sum_i w_i (y_i - s(x_i))^2 / (n - trace H)^2`` with ``n`` the
    number of samples with positive weight (Craven & Wahba 1979), averaged
    over targets; ``y`` ``(N, t)``, ``pred`` ``(N, R, t)``, ``w`` ``(N,)``.
    Undefined (NaN) at ``rho = 0``, where the fit interpolates.
    """
    n = int(np.count_nonzero(w > 0))
    resid = y[:, None, :] - pred
    rss = np.einsum("i,irt->r", w, resid * resid) / y.shape[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.asarray(rhos) > 0, n * rss / (n - dof) ** 2, np.nan)


def rho_grid_from_spectrum(ev, n_rhos=30):
    """A log-spaced rho grid spanning interpolation to the polynomial fit.

    From a tenth of the smallest resolvable eigenvalue of the projected
    kernel matrix (effective degrees of freedom close to ``n``) to 100
    times the largest (close to the ``m`` of the least-squares
    polynomial), with ``0`` prepended. In the units of ``ev``.
    """
    ev = np.asarray(ev, dtype=float)
    top = float(ev.max()) if ev.size else 1.0
    if top <= 0:
        top = 1.0
    positive = ev[ev > top * 1e-12]
    low = float(positive.min()) if positive.size else top * 1e-12
    return np.concatenate([[0.0], np.geomspace(low / 10.0, top * 100.0, n_rhos - 1)])


# --------------------------------------------------------------------------
# Bootstrap sets through the engine
# --------------------------------------------------------------------------
class Grouped(NamedTuple):
    """Samples mapped onto distinct locations (exact duplicates merged).

    ``K`` and ``P`` are the kernel and polynomial matrices of the ``G``
    distinct normalized locations; ``group_of[i]`` is sample ``i``'s
    location; ``y`` ``(N, t)`` and ``w`` ``(N,)`` are per sample; ``degree``
    the degree of the polynomial part (for messages; ``None`` if unknown).
    """

    K: np.ndarray
    P: np.ndarray
    group_of: np.ndarray
    y: np.ndarray
    w: np.ndarray
    trivial: bool  # no duplicates and unit weights
    degree: int | None = None


def _degree_hint(degree):
    return ", or degree=1" if degree is not None and degree > 1 else ""


def check_train_sets(P, n_points, splits, degree=None):
    """Raise ``ValueError`` unless each training set determines the polynomial.

    ``P`` is the stack ``(g, n, m)`` of the training sets' polynomial
    matrices, ``splits`` their split numbers (for the message), ``degree``
    the polynomial degree (the message suggests ``degree=1`` only above 1).
    Bootstrap sets drawn by skrbf never fail this (they are redrawn, see
    :func:`determines_polynomial`); a user-given ``cv`` can.
    """
    m = P.shape[-1]
    if n_points < m:
        raise ValueError(
            f"cv: split {splits[0]} trains on {n_points} distinct points, fewer than "
            f"the {m} that the polynomial part needs; use a cv whose training sets hold "
            f"more distinct points{_degree_hint(degree)}."
        )
    sv = np.linalg.svd(P, compute_uv=False)
    bad = sv[..., -1] <= UNISOLVENT_RTOL * sv[..., 0]
    if np.any(bad):
        b = splits[int(np.flatnonzero(bad)[0])]
        raise ValueError(
            f"cv: the training points of split {b} do not determine the polynomial "
            "part (they are collinear, coplanar, ...); use a cv whose training sets "
            f"hold more spread-out points{_degree_hint(degree)}."
        )


def determines_polynomial(P, group_of, w=None):
    """``accept(train) -> bool``: do these samples determine the polynomial?

    ``P`` ``(G, m)`` is the polynomial matrix of the distinct (normalized)
    locations, ``group_of`` ``(N,)`` maps samples to them and ``w`` ``(N,)``
    are the sample weights (zero-weight samples do not count). A training
    set passes when its positive-weight locations number at least ``m`` and
    their polynomial matrix has full column rank (the test of
    :func:`check_train_sets`). Passed as ``accept`` to
    :func:`~._bootstrap.draw_bootstrap`, a failing bootstrap set is redrawn.
    """
    P = np.asarray(P, dtype=float)
    m = P.shape[1]
    positive = None if w is None else np.asarray(w) > 0

    def accept(train):
        keep = train if positive is None else train[positive[train]]
        g = np.unique(group_of[keep])
        if g.size < m:
            return False
        sv = np.linalg.svd(P[g], compute_uv=False)
        return bool(sv[-1] > UNISOLVENT_RTOL * sv[0])

    accept.n_terms = m
    return accept


def polynomial_accept(X, degree, w=None):
    """:func:`determines_polynomial` for raw points ``X`` ``(N, d)`` and a degree."""
    from ._fit import normalize, unique_rows
    from ._kernel import polynomial_matrix, polynomial_powers

    X = np.asarray(X, dtype=float)
    Xu, group_of = unique_rows(X)
    Xn = normalize(Xu).apply(Xu)
    P = polynomial_matrix(Xn, polynomial_powers(X.shape[1], degree))
    return determines_polynomial(P, group_of, w)


def draw_determined_bootstrap(data, n_bootstraps, rng):
    """Bootstrap splits of ``data`` (a :class:`Grouped`) that fit its polynomial.

    :func:`~._bootstrap.draw_bootstrap` with a set redrawn (from ``rng``,
    so deterministically) while its distinct points do not determine the
    polynomial part; see :func:`determines_polynomial`.
    """
    from ._bootstrap import draw_bootstrap

    accept = determines_polynomial(data.P, data.group_of, data.w)
    return draw_bootstrap(data.y.shape[0], n_bootstraps, rng, accept=accept, degree=data.degree)


def _train_problem(data, train):
    """Distinct training locations, their targets and sqrt-weights for one split."""
    if data.trivial:
        return train, data.y[train], None
    g = data.group_of[train]
    w = data.w[train]
    keep = w > 0
    g, w, yt = g[keep], w[keep], data.y[train][keep]
    groups, inv = np.unique(g, return_inverse=True)
    wg, yg = group_sums(inv, w, yt, groups.size)
    d = None if np.all(wg == 1.0) else np.sqrt(wg)
    return groups, yg, d


class _Item(NamedTuple):
    """One bootstrap fit: problem ``p``, its training locations, test samples."""

    p: int
    groups: np.ndarray
    y: np.ndarray
    d: object  # ndarray or None
    test: np.ndarray
    rhos: np.ndarray
    split: int


class _Pack(NamedTuple):
    """Small problems padded into stacked arrays, for vectorized gathers."""

    K: np.ndarray  # (n_problems, G_max, G_max)
    P: np.ndarray  # (n_problems, G_max, m)
    group_of: np.ndarray  # (n_problems, N_max)
    y: np.ndarray  # (n_problems, N_max, t)
    degree: int | None  # polynomial degree (for messages)


def _pack(problems):
    G = max(d.K.shape[0] for d in problems)
    N = max(d.y.shape[0] for d in problems)
    m, t = problems[0].P.shape[1], problems[0].y.shape[1]
    K = np.zeros((len(problems), G, G))
    P = np.zeros((len(problems), G, m))
    g = np.zeros((len(problems), N), dtype=np.intp)
    y = np.zeros((len(problems), N, t))
    for i, d in enumerate(problems):
        n_g, n_s = d.K.shape[0], d.y.shape[0]
        K[i, :n_g, :n_g] = d.K
        P[i, :n_g] = d.P
        g[i, :n_s] = d.group_of
        y[i, :n_s] = d.y
    return _Pack(K, P, g, y, problems[0].degree)


class FitArrays(NamedTuple):
    """The arrays of one bootstrap fit, or of a stack of equal-size fits.

    Shapes for a stack of ``g`` fits on ``n`` distinct training locations,
    ``m`` polynomial terms, ``t`` targets, ``R`` rhos and at most ``q`` test
    samples (a single fit has no leading ``g``):

    K : (g, n, n)
        Kernel matrix of the training locations.
    P : (g, n, m)
        Their polynomial matrix.
    y : (g, n, t)
        Their (weight-averaged) targets.
    d : (g, n) or None
        Square roots of their summed weights (``None``: all one).
    rhos : (g, R)
        The rhos each fit is solved for (normalized units).
    Kq : (g, q, n)
        Kernel between the test samples and the training locations.
    Pq : (g, q, m)
        Polynomial matrix of the test samples.
    yq : (g, q, t)
        Targets of the test samples.
    sizes : (g,) or None
        Number of real test samples of each fit (the rest is padding).
    """

    K: np.ndarray
    P: np.ndarray
    y: np.ndarray
    d: np.ndarray | None
    rhos: np.ndarray
    Kq: np.ndarray
    Pq: np.ndarray
    yq: np.ndarray
    sizes: np.ndarray | None = None

    def stacked(self):
        """This single fit as a stack of one."""
        fields = {k: (None if v is None else v[None]) for k, v in self._asdict().items()}
        fields["sizes"] = np.array([self.Kq.shape[0]])
        return FitArrays(**fields)


def _gather_stacked(pack, items):
    """The arrays one batch of equal-size bootstrap fits needs (vectorized)."""
    n = items[0].groups.size
    p = np.array([it.p for it in items])
    tg = np.stack([it.groups for it in items])  # (g, n)
    weighted = any(it.d is not None for it in items)
    sizes = np.array([it.test.size for it in items])
    Q = np.zeros((len(items), sizes.max()), dtype=np.intp)
    for b, it in enumerate(items):
        Q[b, : it.test.size] = it.test
        Q[b, it.test.size :] = it.test[0]
    qg = pack.group_of[p[:, None], Q]
    P = pack.P[p[:, None], tg]
    check_train_sets(P, n, [it.split for it in items], pack.degree)
    return FitArrays(
        K=pack.K[p[:, None, None], tg[:, :, None], tg[:, None, :]],
        P=P,
        y=np.stack([it.y for it in items]),
        d=(
            np.stack([it.d if it.d is not None else np.ones(n) for it in items])
            if weighted
            else None
        ),
        rhos=np.stack([it.rhos for it in items]),
        Kq=pack.K[p[:, None, None], qg[:, :, None], tg[:, None, :]],
        Pq=pack.P[p[:, None], qg],
        yq=pack.y[p[:, None], Q],
        sizes=sizes,
    )


def _compute_stacked(arrs, loss):
    """Eigen path for a batch of equal-size fits: losses per fit."""
    from ._bootstrap import losses_per_column, resolve_loss

    sp = decompose(arrs.K, arrs.P, arrs.y, arrs.d, with_U=False)
    c = path_coefficients(sp, arrs.rhos)
    a = path_polynomial(sp, c)
    F = path_predict(sp, c, a, arrs.Kq, arrs.Pq)  # (g, q, R, t)
    yq, sizes = arrs.yq, arrs.sizes
    if isinstance(loss, str):
        L = resolve_loss(loss)(yq[:, :, None, :], F).mean(axis=-1)
        return [L[b, :size] for b, size in enumerate(sizes)]
    return [losses_per_column(loss, yq[b, :size], F[b, :size]) for b, size in enumerate(sizes)]


def _gather_single(data, item):
    """The arrays one (large) bootstrap fit needs."""
    tg = item.groups
    q = data.group_of[item.test]
    check_train_sets(data.P[tg], tg.size, [item.split], data.degree)
    return FitArrays(
        K=data.K[np.ix_(tg, tg)],
        P=data.P[tg],
        y=item.y,
        d=item.d,
        rhos=item.rhos,
        Kq=data.K[np.ix_(q, tg)],
        Pq=data.P[q],
        yq=data.y[item.test],
    )


#: LAPACK workspace per row/column for ``sytrd`` and ``ormqr`` (a block size
#: comfortably above the optimal one, so no workspace query is needed).
_LAPACK_BLOCK = 64


def _compute_single(arrs, loss):
    """One bootstrap fit for every rho via a tridiagonal reduction.

    ``G = Z T Z^T`` (LAPACK ``sytrd``, about half the cost of ``eigh``);
    each rho is then a positive definite tridiagonal solve (``ptsv``) and
    the reflectors are applied to the solutions only (``ormqr``). Falls back
    to the eigen path (minimum-norm truncation) if ``T + rho I`` is not
    numerically positive definite, or when the projected system is smaller
    than 3 (nothing to reduce).
    """
    from ._bootstrap import losses_per_column

    K, P, y, d, Kq, rhos = arrs.K, arrs.P, arrs.y, arrs.d, arrs.Kq, arrs.rhos
    if d is not None:
        K = K * d[:, None] * d[None, :]
        P = P * d[:, None]
        y = y * d[:, None]
        Kq = Kq * d[None, :]
    ns = nullspace(P)
    G22, G12 = project_blocks(ns, K)
    k = G22.shape[0]
    h1, b2 = project_vector(ns, y)
    t, R, q = y.shape[1], rhos.size, Kq.shape[0]

    def eigen_fallback():
        return _compute_stacked(arrs.stacked(), loss)[0]

    if k < 3 or rho_is_polynomial_limit(float(np.max(rhos)), np.abs(G22).sum(axis=0).max()):
        # nothing to reduce, or rho beyond every eigenvalue / eps (G + rho I is rho I)
        return eigen_fallback()
    cmat, diag, off, tau, info = lapack.dsytrd(G22, lower=1, lwork=_LAPACK_BLOCK * k)
    V = np.asfortranarray(cmat[1:, : k - 1])
    tau = tau[: k - 1]
    bz = b2.copy()
    bz[1:] = lapack.dormqr("L", "T", V, tau, np.asfortranarray(b2[1:]), _LAPACK_BLOCK * t)[0]
    X = np.empty((k, R, t))
    for r, rho in enumerate(rhos):
        _, _, x, info = lapack.dptsv(diag + rho, off, bz)
        if info != 0:
            return eigen_fallback()
        X[:, r, :] = x
    X = X.reshape(k, R * t)
    W = X.copy()
    W[1:] = lapack.dormqr("L", "N", V, tau, np.asfortranarray(X[1:]), _LAPACK_BLOCK * R * t)[0]
    # Coefficients in the null-space basis (mu = Q2 W) and the polynomial part.
    m = h1.shape[0]
    rhs = (h1[:, None, :] - (G12 @ W).reshape(m, R, t)).reshape(m, R * t)
    a = linalg_solve_triangular(ns.R, rhs)
    F = kernel_times_q2(ns, Kq) @ W + arrs.Pq @ a
    return losses_per_column(loss, arrs.yq, F.reshape(q, R, t))


def _run_task(kind, arrs, loss):
    """Losses of one task: a stacked batch or a list of single fits.

    BLAS and LAPACK run on one thread inside every task (threadpoolctl),
    whoever calls: these are skrbf's own small systems, one thread is the
    fastest for them, rounding then does not depend on how many workers run
    (``n_jobs=1`` and ``n_jobs=2`` agree bit for bit), and joblib workers
    never oversubscribe the cores.
    """
    with single_blas_thread():
        if kind == "stacked":
            return _compute_stacked(arrs, loss)
        return [_compute_single(a, loss) for a in arrs]


#: Bootstrap fits with at most this many distinct points are solved in
#: stacked batches through numpy's batched LAPACK (``eigh`` of many small
#: matrices at once); larger ones one at a time through a tridiagonal
#: reduction, which is faster from about this size on (measured with
#: ``benchmarks/bench_search.py``).
BATCH_MAX_N = 96

#: Problems with at most ``PACK_SIZE_FACTOR * batch_max_n`` distinct
#: locations are padded into a pack (their bootstrap sets, ~63% of the
#: points, then mostly fall under ``batch_max_n``); larger ones are gathered
#: fit by fit from their own kernel matrix.
PACK_SIZE_FACTOR = 2

#: Memory for one pack of padded small problems (kernel matrices and
#: targets), in bytes: bounds the peak memory of many-problem runs.
PACK_BYTES = 64 * 2**20

#: At most this many equal-size fits in one stacked task (512 fits of 96
#: points hold ~38 MB of kernel matrices), so tasks stay small enough to
#: ship to joblib workers and to balance over them.
STACK_MAX_FITS = 512

#: Large fits (solved one by one) per task: enough work per task to hide
#: joblib's per-task overhead, few enough to balance over workers.
SINGLE_FITS_PER_TASK = 4


def bootstrap_paths(
    problems, splits, rhos, loss, *, size_scaling=False, batch_max_n=BATCH_MAX_N, n_jobs=None
):
    """Out-of-bag losses of every split of every problem for every rho.

    Bootstrap fits with at most ``batch_max_n`` distinct points are grouped
    by size, across problems, and solved as stacked batches through numpy's
    batched LAPACK; larger ones one at a time through a tridiagonal
    reduction. The tasks run through joblib: ``n_jobs`` is the number of
    workers as in scikit-learn (``None`` means 1 unless a
    ``joblib.parallel_config`` context says otherwise; any backend, Dask
    included, applies). Inside every task BLAS runs on one thread. Work items
    and their order are fixed, so the result does not depend on ``n_jobs``.

    Parameters
    ----------
    problems : list of Grouped
    splits : list of list of (train, test)
        Sample indices, one list per problem.
    rhos : ndarray of shape (R,)
        Smoothing parameters in normalized units (per problem: shape
        ``(n_problems, R)``).
    loss : str or callable
    size_scaling : bool
        Fit split ``b`` with ``rho * len(train_b) / N``.
    batch_max_n : int
        The largest bootstrap fit solved in a stacked batch
        (:data:`BATCH_MAX_N`).
    n_jobs : int or None
        joblib workers.

    Returns
    -------
    list of list of ndarray
        ``out[p][b]`` has shape ``(len(test), R)``: the losses of split
        ``b`` of problem ``p``.
    """

    rhos = np.asarray(rhos, dtype=float)
    per_problem = rhos.ndim == 2
    out = [[None] * len(pl) for pl in splits]
    # Problems small enough to stack go through a padded pack, in chunks of
    # bounded memory; the others are solved fit by fit.
    pack_max = PACK_SIZE_FACTOR * batch_max_n
    small = [p for p, d in enumerate(problems) if d.K.shape[0] <= pack_max]
    small_set = set(small)
    large = [p for p in range(len(problems)) if p not in small_set]
    # Packs hold problems of one polynomial size and target count, within
    # the memory budget PACK_BYTES.
    by_shape = {}
    for p in small:
        by_shape.setdefault((problems[p].P.shape[1], problems[p].y.shape[1]), []).append(p)
    chunks = []
    for members in by_shape.values():
        current, used = [], 0
        for p in members:
            size = 8 * problems[p].K.shape[0] ** 2 + 8 * problems[p].y.size
            if current and used + size > PACK_BYTES:
                chunks.append(current)
                current, used = [], 0
            current.append(p)
            used += size
        if current:
            chunks.append(current)
    chunks += [[p] for p in large]
    for chunk in chunks:
        sub = [problems[p] for p in chunk]
        pack = _pack(sub) if chunk[0] in small_set else None
        tasks, where = [], []
        for local, p in enumerate(chunk):
            data = problems[p]
            base = rhos[p] if per_problem else rhos
            for b, (train, test) in enumerate(splits[p]):
                groups, yt, d = _train_problem(data, train)
                r = base * (len(train) / data.y.shape[0]) if size_scaling else base
                tasks.append(_Item(local, groups, yt, d, test, r, b))
                where.append((p, b))
        _run_chunk(pack, sub, tasks, where, out, loss, batch_max_n, n_jobs)
    return out


def _plan(items, sub, stackable, batch_max_n):
    """Group fits into tasks: ``[(kind, item indices)]`` in a fixed order.

    Fits are stacked when they agree in size, polynomial terms and targets
    (at most :data:`STACK_MAX_FITS` per task); larger fits go
    :data:`SINGLE_FITS_PER_TASK` to a task.
    """
    shape_key = [(it.groups.size, sub[it.p].P.shape[1], it.y.shape[1]) for it in items]
    keys = {k: j for j, k in enumerate(sorted(set(shape_key)))}
    key_of = np.array([keys[k] for k in shape_key])
    n_of = np.array([it.groups.size for it in items])
    order = np.argsort(key_of, kind="stable")
    plan = []
    start = 0
    while start < order.size:
        n, key = n_of[order[start]], key_of[order[start]]
        if stackable and n <= batch_max_n:
            stop = start
            while (
                stop < order.size and key_of[order[stop]] == key and stop - start < STACK_MAX_FITS
            ):
                stop += 1
            plan.append(("stacked", order[start:stop]))
        else:
            stop = min(start + SINGLE_FITS_PER_TASK, order.size)
            plan.append(("single", order[start:stop]))
        start = stop
    return plan


def _run_chunk(pack, sub, items, where, out, loss, batch_max_n, n_jobs):
    """Group the fits of one chunk into tasks, run them, store the losses."""
    from sklearn.utils.parallel import Parallel, delayed

    plan = _plan(items, sub, pack is not None, batch_max_n)

    def gather(kind, idx):
        if kind == "stacked":
            return _gather_stacked(pack, [items[i] for i in idx])
        return [_gather_single(sub[items[i].p], items[i]) for i in idx]

    # Each task ships only the arrays it needs (no shared state), so any
    # joblib backend, Dask included, can run it anywhere.
    results = Parallel(n_jobs=n_jobs)(
        delayed(_run_task)(kind, gather(kind, idx), loss) for kind, idx in plan
    )
    for (_, idx), res in zip(plan, results, strict=True):
        for i, losses in zip(idx, res, strict=True):
            p, b = where[i]
            out[p][b] = losses


def bootstrap_path(data, splits, rhos, loss, **kwargs):
    """:func:`bootstrap_paths` for one problem: a list of ``(test, losses)``."""
    losses = bootstrap_paths([data], [splits], rhos, loss, **kwargs)[0]
    return [(test, ls) for (_, test), ls in zip(splits, losses, strict=True)]
