"""Many small thin plate spline problems at once (point-cloud neighborhoods).

Plain numpy: each problem is a :class:`~._path.Grouped` (distinct locations
in normalized coordinates, the sample -> location map, targets); the
functions here stack problems of equal shape and run them through the
batched rho-path engine.
"""

import numpy as np
from scipy.linalg import lapack

from ._bootstrap import OOBAccumulator, resolve_loss
from ._derivatives import polynomial_derivative_matrix
from ._fit import group_sums, normalize, unique_rows
from ._kernel import (
    SMALL_SYSTEM,
    default_n_threads,
    polynomial_matrix,
    polynomial_powers,
    run_chunks,
    single_blas_thread,
    tps_from_sqdist,
    tps_kernel,
)
from ._linalg import lift, linalg_solve_triangular, nullspace, project_vector
from ._path import Grouped, bootstrap_paths, decompose, path_fit_criteria, path_polynomial
from ._rho_cv import CRITERIA, FullPathFit, _loo_error, _training_error
from ._tolerances import TINY_SQDIST

__all__ = [
    "batched_kernel",
    "make_problem",
    "make_problems",
    "make_problems_degrees",
    "many_path_errors",
    "stacked_fits",
]


def make_problem(X, y, degree):
    """A :class:`Grouped` problem from raw points, and its length scale.

    Exact duplicate rows of ``X`` are merged (targets averaged, weights
    counted); coordinates are shifted and scaled as in the regressor, so a
    rho in the units of ``X`` is ``rho / scale**2`` here.
    """
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float).reshape(X.shape[0], -1)
    Xu, inv = unique_rows(X)
    trivial = Xu.shape[0] == X.shape[0]
    norm = normalize(Xu)
    Xn = norm.apply(Xu)
    powers = polynomial_powers(X.shape[1], degree)
    data = Grouped(
        tps_kernel(Xn),
        polynomial_matrix(Xn, powers),
        inv,
        y,
        np.ones(X.shape[0]),
        trivial,
        degree,
    )
    return data, norm.scale


def make_problems(X, y, degree):
    """:func:`make_problem` for stacked point sets, vectorized over the stack.

    ``X`` ``(P, n, d)``, ``y`` ``(P, n)``. Returns the list of ``(Grouped,
    scale)``, the same (to the bit) as :func:`make_problem` problem by
    problem: the normalization repeats :func:`~._fit.normalize`'s
    operations along the stack, and the kernels come from
    :func:`batched_kernel`. Problems with a repeated location or a
    degenerate spread go through :func:`make_problem` itself.
    """
    return make_problems_degrees(X, y, (degree,))[degree]


def make_problems_degrees(X, y, degrees):
    """:func:`make_problems` for several polynomial degrees: ``{degree: list}``.

    The normalization and the kernel matrices do not depend on the degree:
    they are computed once and shared by the problems of every degree (the
    same values as :func:`make_problems` degree by degree).
    """
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    P, n, d = X.shape
    if P == 0:
        return {deg: [] for deg in degrees}
    big = np.abs(X).max(axis=(1, 2))
    fine = (big > 0) & np.isfinite(big)
    bigs = np.where(fine, big, 1.0)[:, None, None]
    shift = (X / bigs).mean(axis=1, keepdims=True) * bigs
    D = X - shift
    span = np.abs(D).max(axis=(1, 2))
    fine &= np.isfinite(span) & (span >= np.finfo(float).tiny)
    spans = np.where(fine, span, 1.0)
    scale = spans * np.sqrt(((D / spans[:, None, None]) ** 2).sum(axis=2).max(axis=1))
    fine &= np.isfinite(scale)
    Xn = D / np.where(fine, scale, 1.0)[:, None, None]
    K = batched_kernel(Xn)
    if n > 1:
        # repeated locations (make_problem merges them): a repeated pair has
        # squared distance 0, so phi(0) off the diagonal; those problems (and
        # any whose pair's squared distance underflowed) go through
        # make_problem, whose exact duplicate test decides
        same = np.count_nonzero(K == _PHI_AT_ZERO, axis=(1, 2)) > n
        fine &= ~same
    ones = np.ones(n)
    group = np.arange(n)
    out = {}
    for degree in degrees:
        Pm = polynomial_matrix(Xn, polynomial_powers(d, degree))
        problems = out[degree] = []
        for p in range(P):
            if not fine[p]:
                problems.append(make_problem(X[p], y[p], degree))
                continue
            data = Grouped(K[p], Pm[p], group, y[p].reshape(n, -1), ones, True, degree)
            problems.append((data, float(scale[p])))
    return out


def _group_targets(data):
    """Weight-averaged targets and sqrt-weights of the distinct locations."""
    wg, yg = group_sums(data.group_of, data.w, data.y, data.K.shape[0])
    return yg, (None if np.all(wg == 1.0) else np.sqrt(wg))


def _take(batch, j):
    """Problem ``j`` of a batched NamedTuple of arrays (nested, ``None`` kept)."""
    fields = []
    for v in batch:
        if isinstance(v, tuple):
            fields.append(_take(v, j))
        elif v is None:
            fields.append(None)
        else:
            fields.append(v[j])
    return type(batch)(*fields)


def _path_criteria(columns=None):
    return [
        c
        for c in CRITERIA.values()
        if c.compute is not None and (columns is None or c.column in columns)
    ]


#: Criteria that are the mean loss of one of the path fit's predictions, by
#: their compute function: :func:`_full_errors` evaluates them for a whole
#: stack of problems at once.
_STACKED_PREDICTIONS = {_training_error: "fitted", _loo_error: "loo"}


#: Problems per thread task of :func:`_full_errors` (each decomposed on its
#: own: the results do not depend on it).
SELECT_BLOCK = 128


def _full_errors(problems, rhos, loss, inner=None, columns=None, n_threads=None):
    """The closed-form criteria of :data:`CRITERIA` per problem: ``(P, R)`` each.

    Problems of equal shape are decomposed as stacks of :data:`SELECT_BLOCK`,
    on the threads of :func:`~._kernel.run_chunks`.
    """
    P, R = len(problems), rhos.shape[1]
    criteria = _path_criteria(columns)
    out = {c.column: np.empty((P, R)) for c in criteria}
    points = None if inner is None else slice(0, inner)
    keys = {}
    for p, data in enumerate(problems):
        key = (data.K.shape[0], data.y.shape[0], data.trivial) if data.trivial else ("one", p)
        keys.setdefault(key, []).append(p)
    blocks = []
    for idx in keys.values():
        step = SELECT_BLOCK if problems[idx[0]].trivial else 1
        blocks += [idx[i : i + step] for i in range(0, len(idx), step)]

    def work(idx):
        stack = [problems[p] for p in idx]
        if stack[0].trivial:
            yg = np.stack([d.y for d in stack])
            dg = None
        else:
            yg, dg = _group_targets(stack[0])
            yg = yg[None]
            dg = None if dg is None else dg[None]
        sp = decompose(np.stack([d.K for d in stack]), np.stack([d.P for d in stack]), yg, dg)
        pf = path_fit_criteria(sp, yg, rhos[idx])
        rest = criteria
        if stack[0].trivial and isinstance(loss, str):
            # the mean-loss criteria of the whole stack at once: the same
            # operations as FullPathFit's compute functions, problem by problem
            fn = resolve_loss(loss)
            rest = []
            for c in criteria:
                pred = _STACKED_PREDICTIONS.get(c.compute)
                if pred is None:
                    rest.append(c)
                    continue
                values = fn(yg[:, :, None, :], getattr(pf, pred)).mean(axis=3)  # (S, n, R)
                if points is not None:
                    values = values[:, points]
                out[c.column][idx] = values.mean(axis=1)
            if not rest:
                return
        for j, p in enumerate(idx):
            data = problems[p]
            g = data.group_of
            fit = FullPathFit(
                y=data.y,
                w=data.w,
                fitted=pf.fitted[j][g],
                loo=pf.loo[j][g],
                dof=pf.dof[j],
                rhos=rhos[p],
                spectral=_take(sp, j),
                y_groups=yg[j],
                d=_take(sp, j).d,
                points=points,
            )
            for c in rest:
                out[c.column][p] = c.compute(fit, loss)

    if callable(loss) or max((d.K.shape[0] for d in problems), default=0) > SMALL_SYSTEM:
        # a user's loss function runs on the calling thread only; a large
        # problem keeps the BLAS threads of decompose
        for idx in blocks:
            work(idx)
        return out
    # the thread count before the single-thread BLAS limit, which it follows
    n_threads = default_n_threads() if n_threads is None else n_threads
    with single_blas_thread():
        run_chunks(work, blocks, n_threads)
    return out


def many_path_errors(
    problems,
    rhos,
    loss="absolute",
    *,
    splits=None,
    size_scaling=True,
    n_jobs=None,
    inner=None,
    columns=None,
    n_threads=None,
):
    """Error curves along a rho path for many problems.

    Parameters
    ----------
    problems : list of Grouped
    rhos : ndarray of shape (P, R) or (R,)
        Smoothing parameters, in each problem's normalized units.
    loss : str or callable
    splits : list of list of (train, test), optional
        Bootstrap splits per problem; without them the bootstrap columns
        are not computed.
    size_scaling : bool
        Fit bootstrap set ``b`` with ``rho * n_b / N``.
    n_jobs : int or None
        As for :func:`~._path.bootstrap_paths`.
    inner : int or None
        Average the training, LOO and Eq. 7 errors over the first ``inner``
        samples of each problem only (e.g. the points nearest to a
        neighborhood's center, where its fit is used); all points still
        enter every fit.
    columns : collection of str or None
        Compute only these all-data criterion columns (``None``: all of
        them; the bootstrap columns follow ``splits``).
    n_threads : int or None
        Threads over the all-data criteria's blocks of problems (``None``:
        :func:`~._kernel.default_n_threads`); the results do not depend on it.

    Returns
    -------
    dict of ndarray of shape (P, R)
        One entry per all-data (``compute`` given) criterion column of
        :data:`~._rho_cv.CRITERIA` (``training_error``, ``loo_error``,
        ``gcv``, ...) and, with ``splits``, ``bootstrap_loo_error`` (Eq. 7
        per problem: points never out of bag are left out of the mean) and
        ``split_mean_error``.
    """
    rhos = np.asarray(rhos, dtype=float)
    if rhos.ndim == 1:
        rhos = np.broadcast_to(rhos, (len(problems), rhos.size))
    out = _full_errors(problems, rhos, loss, inner, columns, n_threads)
    if splits is None:
        return out
    losses = bootstrap_paths(problems, splits, rhos, loss, size_scaling=size_scaling, n_jobs=n_jobs)
    P, R = rhos.shape
    err1 = np.empty((P, R))
    split_mean = np.empty((P, R))
    points = None if inner is None else slice(0, inner)
    for p, (data, plist) in enumerate(zip(problems, splits, strict=True)):
        acc = OOBAccumulator(data.y.shape[0], R)
        for (_, test), L in zip(plist, losses[p], strict=True):
            acc.add(test, L)
        err1[p] = acc.bootstrap_loo_error(points)
        split_mean[p] = acc.split_mean_error()
    out["bootstrap_loo_error"] = err1
    out["split_mean_error"] = split_mean
    return out


#: Problems per block of :func:`stacked_fits`: the block's kernel matrices
#: (``block * n * n`` floats, 5 MB for 50 points) stay in cache, and blocks
#: run on the threads of :func:`~._kernel.run_chunks`. Every problem is solved
#: on its own, so the results do not depend on the block size.
FIT_BLOCK = 256


def _pair_maps(n):
    """The square's map onto the pairs ``i < j`` of ``n`` points (cached).

    Returns ``(npair, square)``: the number of pairs and, for every entry
    of the ``n x n`` matrix (row-major), the position of its pair in the
    triangle's row order, or ``npair`` (one past the pairs) on the diagonal.
    """
    maps = _PAIR_MAPS.get(n)
    if maps is None:
        iu, ju = np.triu_indices(n, 1)
        square = np.empty((n, n), dtype=np.intp)
        square[iu, ju] = square[ju, iu] = np.arange(iu.size)
        square[np.arange(n), np.arange(n)] = iu.size
        maps = _PAIR_MAPS[n] = (iu.size, square.ravel())
    return maps


_PAIR_MAPS = {}

#: ``phi(0)``, the kernel's value on the diagonal.
_PHI_AT_ZERO = float(tps_from_sqdist(np.zeros(1))[0])


def batched_kernel(Xn, *, gradient_factor=False):
    """Kernel matrices ``phi(|x_i - x_j|)`` of stacked point sets ``(P, n, d)``.

    The squared distances of the pairs ``i < j`` are summed coordinate by
    coordinate from exact differences, and the kernel of each pair is
    computed once and gathered into both triangles: the same values as
    :func:`~._kernel.tps_kernel`'s batched path (``phi(0)`` on the
    diagonal), with half the logarithms and no ``(P, n, n, d)`` temporary.
    With ``gradient_factor`` also ``F = log t + 1`` (``t`` the squared
    distance; ``grad_x phi(|x - c|) = F (x - c)``), from the same
    logarithms (1 on the diagonal, where ``x - c = 0``).
    """
    P, n, d = Xn.shape
    npair, square = _pair_maps(n)
    # the pairs' values and, last, the diagonal's: the matrices are one
    # gather (np.take, twice as fast as assigning both triangles)
    buf = np.empty((P, npair + 1))
    buf[:, npair] = _PHI_AT_ZERO
    F = np.ones((P, n, n)) if gradient_factor and not npair else None  # the diagonal only
    if npair:
        # row by row (pairs (i, j > i) are contiguous in the triangle's row
        # order): slices instead of a fancy-index gather, 2x faster
        d2 = buf[:, :npair]
        if not d:
            d2[:] = 0.0
        start = 0
        for i in range(n - 1 if d else 0):
            stop = start + n - 1 - i
            row = None
            for j in range(d):
                diff = Xn[:, i + 1 :, j] - Xn[:, i, j, None]
                diff *= diff
                if row is None:
                    row = diff
                else:
                    row += diff
            d2[:, start:stop] = row
            start = stop
        # tps_from_sqdist's operations (the same bits), keeping log t for F
        t = np.maximum(d2, TINY_SQDIST, out=d2)
        logs = np.log(t)
        if gradient_factor:
            fbuf = np.empty((P, npair + 1))
            np.add(logs, 1.0, out=fbuf[:, :npair])
            fbuf[:, npair] = 1.0
            F = np.take(fbuf, square, axis=1).reshape(P, n, n)
        phi = np.multiply(logs, t, out=d2)
        phi *= 0.5
    K = np.take(buf, square, axis=1).reshape(P, n, n)
    return (K, F) if gradient_factor else K


def _cholesky_solves(G, b):
    """Solve ``G_p c_p = b_p`` by LAPACK Cholesky, problem by problem.

    ``G`` ``(P, k, k)`` symmetric (overwritten), ``b`` ``(P, k, t)``.
    Returns ``c`` and the indices of the problems whose ``G`` is not
    numerically positive definite (their rows of ``c`` are undefined).
    One ``posv`` call per problem (``potrf`` then ``potrs``: the same bits
    as the two calls, with half the calls' overhead).
    """
    # right-hand sides by columns, so that bt[p].T is Fortran-ordered too and
    # posv solves in place (no copy in and out per call)
    bt = np.ascontiguousarray(np.swapaxes(b, -1, -2))
    failed = []
    for p in range(G.shape[0]):
        # G[p].T is the Fortran-ordered view of the symmetric G[p]: no copy
        info = lapack.dposv(G[p].T, bt[p].T, lower=1, overwrite_a=1, overwrite_b=1)[2]
        if info != 0:
            failed.append(p)
    return np.ascontiguousarray(np.swapaxes(bt, -1, -2)), np.asarray(failed, dtype=int)


def _project(ns, K):
    """``(Q2^T K Q2, Q1^T K Q2)`` of symmetric ``K`` ``(P, n, n)``, batched.

    :func:`~._linalg.project_blocks`' rank-``2m`` update ``Q^T K Q = K - Z
    Y^T - Y Z^T`` with both products in one batched matrix product of inner
    size ``2m`` (``[Z, Y] [Y, Z]^T``), for both blocks at once: the trailing
    ``n - m`` columns of ``Q^T K Q``, whose rows ``m:`` are the first block
    and rows ``:m`` the second (views; each problem's block is contiguous).
    """
    m = ns.Y.shape[-1]
    Y, T = ns.Y, ns.T
    W = (K @ Y) @ T
    S = np.swapaxes(T, -1, -2) @ (np.swapaxes(Y, -1, -2) @ W)
    Z = W - 0.5 * (Y @ S)
    left = np.concatenate([Z, Y], axis=-1)  # (P, n, 2m)
    right = np.ascontiguousarray(
        np.swapaxes(np.concatenate([Y[..., m:, :], Z[..., m:, :]], -1), -1, -2)
    )
    G = np.matmul(left, right)  # (P, n, n - m)
    np.subtract(K[..., :, m:], G, out=G)
    return G[..., m:, :], G[..., :m, :]


def _fit_block(Xn, yy, rho, powers, d=None, want_loo=True, want_grad=True):
    """:func:`stacked_fits` of one block (``yy`` ``(P, n, t)``, ``d`` ``(P, n)`` or None).

    Returns ``(fitted, lam, a, loo, grad)``: the first three ``(P, ., t)``;
    ``loo`` ``(P, t)`` the exact leave-one-out residual of each problem's
    first point, ``mu_0 / (d_0 [Q2 (G + rho I)^-1 Q2^T]_00)`` (``y_0 -
    s_(-0)(x_0)``; Rippa's rule at ``rho = 0``); ``grad`` ``(P, n, d, t)``
    the fit's gradient at each of its points, ``x_m (F lam)_m - (F (lam
    x))_m`` plus the polynomial's (``F`` from :func:`batched_kernel`).
    ``loo`` and ``grad`` are ``None`` unless wanted (their work is skipped;
    the other results are the same).
    In the transformed form of :mod:`._linalg` (``D = diag(d)``): ``K~ = D K
    D``, ``P~ = D P``, ``y~ = D y``, ``lam = D mu``; the polynomial part
    from ``R a = Q1^T y~ - (Q1^T K~ Q2) c`` (``Q1^T mu = 0``), with no
    product of ``K~`` and ``mu``.
    """
    if want_grad:
        K, F = batched_kernel(Xn, gradient_factor=True)
    else:
        K, F = batched_kernel(Xn), None
    Pm = polynomial_matrix(Xn, powers)
    P, n, t = yy.shape
    if d is None:
        Kt, Pt, yt = K, Pm, yy
        dd = None
    else:
        dd = d[..., None]
        Kt = K * dd * d[:, None, :]
        Pt = Pm * dd
        yt = yy * dd
    ns = nullspace(Pt)
    G, G12 = _project(ns, Kt)
    k = G.shape[-1]
    G[..., np.arange(k), np.arange(k)] += rho[:, None]
    if want_loo:
        first = np.zeros((P, n, 1))
        first[:, 0, 0] = 1.0
        rhs = np.concatenate([yt, first], axis=-1)
    else:
        rhs = yt
    h, b = project_vector(ns, rhs)
    cz, failed = _cholesky_solves(G, b)
    cz[failed] = 0.0
    c = cz[..., :t]
    mu = lift(ns, c)
    r = rho[:, None, None]
    a = linalg_solve_triangular(ns.R, h[..., :t] - G12 @ c)
    resid = r * mu if dd is None else r * mu / dd
    fitted = yy - resid
    loo = None
    if want_loo:
        q = np.einsum("pk,pk->p", b[..., t], cz[..., t])
        if dd is not None:
            q = q * d[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            loo = mu[:, 0, :] / q[:, None]
    lam = mu if dd is None else mu * dd
    if failed.size:
        # numerically singular (duplicates at rho = 0): the minimum-norm
        # solutions of the eigen path, for these problems only
        df = None if d is None else d[failed]
        sp = decompose(K[failed], Pm[failed], yy[failed], df)
        pf = path_fit_criteria(sp, yy[failed], rho[failed, None])
        fitted[failed] = pf.fitted[:, :, 0]
        mu_f = pf.mu[:, :, 0]
        lam[failed] = mu_f if df is None else mu_f * df[..., None]
        a[failed] = path_polynomial(sp, pf.coef)[:, :, 0]
        if want_loo:
            loo[failed] = yy[failed, 0, :] - pf.loo[:, 0, 0, :]
    grad = None
    if want_grad:
        dim = Xn.shape[-1]
        # F [lam, lam x_1, ..., lam x_dim] in one product
        lam_x = np.concatenate([lam, (Xn[..., :, None] * lam[..., None, :]).reshape(P, n, -1)], -1)
        Fl = F @ lam_x
        grad = Xn[..., None] * Fl[:, :, None, :t] - Fl[..., t:].reshape(P, n, dim, t)
        for j in range(dim):
            grad[:, :, j, :] += polynomial_derivative_matrix(Xn, powers, (j,)) @ a
    return fitted, lam, a, loo, grad


def stacked_fits(
    Xn, y, rho, degree, *, d=None, return_loo=False, return_gradient=False, n_threads=None
):
    """Fits of many equal-size problems at one rho each, in one batch.

    Each problem's projected system is solved by Cholesky (LAPACK
    ``potrf``/``potrs``); the problems go in blocks of :data:`FIT_BLOCK`,
    threaded, and each is solved on its own: the results do not depend on
    how many problems are stacked or on the threads.

    Parameters
    ----------
    Xn : ndarray of shape (P, n, dim)
        Points of each problem, already in well-scaled coordinates (exact
        duplicates within a problem are tolerated: the numerically singular
        directions are dropped, the minimum-norm solution).
    y : ndarray of shape (P, n) or (P, n, t)
        Targets (one, or ``t`` per point).
    rho : ndarray of shape (P,)
    degree : int
    d : ndarray of shape (P, n) or None
        Square roots of positive sample weights (as in
        :func:`~._path.decompose`): the weighted fit, residuals ``rho mu /
        d`` with ``lam = d mu``. ``None``: unit weights.
    return_loo : bool, default=False
        Also return the exact leave-one-out residual of each problem's
        first point (one more triangular solve pair per problem, with the
        same factor).
    return_gradient : bool, default=False
        Also return each fit's gradient at each of its points.
    n_threads : int or None
        Threads over blocks (:func:`~._kernel.run_chunks`).

    Returns
    -------
    fitted : ndarray of shape (P, n) or (P, n, t)
        The fit at each point.
    coef : ndarray of shape (P, n) or (P, n, t)
        RBF weights ``lam``.
    poly_coef : ndarray of shape (P, m) or (P, m, t)
        Polynomial coefficients for ``polynomial_powers(dim, degree)``.
    loo : ndarray of shape (P,) or (P, t)
        Only with ``return_loo``: ``y[:, 0]`` minus the prediction at
        ``Xn[:, 0]`` of the fit to the other points (at the same rho). A
        first point repeated exactly within its problem has no
        leave-one-out prediction of its own (NaN or inf).
    gradient : ndarray of shape (P, n, dim) or (P, n, dim, t)
        Only with ``return_gradient``: the gradient of fit ``p`` at
        ``Xn[p, i]`` (exact, also at the fit's own centres).
    """
    Xn = np.asarray(Xn, dtype=float)
    powers = polynomial_powers(Xn.shape[-1], degree)
    P, n, dim = Xn.shape
    y = np.asarray(y, dtype=float)
    single = y.ndim == 2
    yy = y.reshape(P, n, -1)
    t = yy.shape[-1]
    rho = np.broadcast_to(np.asarray(rho, dtype=float), (P,))
    if d is not None:
        d = np.asarray(d, dtype=float).reshape(P, n)
    fitted = np.empty((P, n, t))
    coef = np.empty((P, n, t))
    poly = np.empty((P, powers.shape[0], t))
    loo = np.empty((P, t)) if return_loo else None
    grad = np.empty((P, n, dim, t)) if return_gradient else None

    def work(start):
        sl = slice(start, start + FIT_BLOCK)
        f, lam, a, e, g = _fit_block(
            Xn[sl],
            yy[sl],
            rho[sl],
            powers,
            None if d is None else d[sl],
            want_loo=return_loo,
            want_grad=return_gradient,
        )
        fitted[sl], coef[sl], poly[sl] = f, lam, a
        if return_loo:
            loo[sl] = e
        if return_gradient:
            grad[sl] = g

    # the thread count before the single-thread BLAS limit, which it follows
    n_threads = default_n_threads() if n_threads is None else n_threads
    with single_blas_thread():
        run_chunks(work, list(range(0, P, FIT_BLOCK)), n_threads)
    out = (
        (fitted, coef, poly) + ((loo,) if return_loo else ()) + ((grad,) if return_gradient else ())
    )
    if single:
        out = tuple(v[..., 0] for v in out)
    return out
