"""Rank-reduced thin plate splines: k basis functions, streamed, every rho at once.

Plain numpy in, numpy out; the estimators call these functions.

The model
---------
With ``n_c`` centres ``C`` (normalised coordinates), their polynomial matrix
``P_c`` (``n_c x m``) and an orthonormal basis ``Q2`` of the null space of
``P_c^T``, the spline ``s(x) = p(x) + sum_j lam_j phi(|x - c_j|)`` with the
side conditions ``P_c^T lam = 0`` is ``lam = Q2 c``. Its bending energy is
``lam^T K_cc lam = c^T (Q2^T K_cc Q2) c``. Diagonalising
``Q2^T K_cc Q2 = U diag(e) U^T`` (``e`` descending) and keeping the leading
``r`` eigenvectors gives the basis

    z(x) = [phi(x, C) Q2 U_r,  p(x)]          (k = r + m functions)

with the diagonal penalty ``S = diag(e_r, 0_m)``. ``r = n_c - m`` is the
thin plate spline restricted to the centres ("knots"); ``r < n_c - m`` is
Wood's (2003) eigen-truncated thin plate regression spline on them (the
leading eigenvectors are the smoothest functions, the ones the penalty
suppresses least). With the centres equal to the distinct data points and
no truncation the model is the exact smoothing spline (the representer
theorem puts its minimiser in this span).

The fit minimises ``sum_i w_i (y_i - z(x_i)^T theta)^2 + rho theta^T S theta``.

The data factor
---------------
The rows ``[w_i^(1/2) z(x_i), w_i^(1/2) y_i]`` are generated in chunks of
bounded memory and reduced to one ``(k + t) x (k + t)`` triangular factor
``[[R, f], [0, T]]`` with ``R^T R = Z^T W Z``, ``f = Q^T W^(1/2) y`` and the
squared column norms of ``T`` the residual sums of squares outside the span.
It is the Cholesky factor of the Gram matrix of those rows (``syrk``) when
squaring the condition number costs at most ``GRAM_TOL`` relative accuracy
(checked on the factor itself: smooth fits of noisy data), and otherwise
folded by QR updates (LAPACK ``tpqrt``; TSQR), which never squares it.

One decomposition for every rho
-------------------------------
``[R; (alpha S)^(1/2)] = Q L^T`` gives ``L L^T = R^T R + alpha S`` without
squaring (``alpha`` balances the two terms; singular ``R^T R``, e.g. a
bootstrap set with fewer distinct points than ``k``, is covered). With
``C1 = R L^-T`` and ``C2 = (alpha S)^(1/2) L^-T`` (``C1^T C1 + C2^T C2 = I``)
the SVD ``C2 = W diag(sigma) V^T`` diagonalises the pencil: with
``theta = L^-T V u``, ``F = C1 V`` (orthogonal columns), ``b_j = |F_j|^2``,
``s_j = sigma_j^2`` and ``g = F^T f``

    u_j(rho) = g_j / (b_j + rho s_j / alpha),
    RSS(rho) = |f - F u|^2 + r0,    trace H = sum_j b_j / (b_j + rho s_j / alpha),

so every rho costs ``O(k t)``. The hat diagonal at the rows is
``h_i = w_i sum_j (z_i^T L^-T V)_j^2 / (b_j + rho s_j / alpha)`` (a second
streamed pass, ``O(N k)`` per rho), which gives exact leave-one-out.
"""

import warnings
from typing import NamedTuple

import numpy as np
from scipy import linalg
from scipy.linalg import blas, lapack
from scipy.spatial.distance import cdist

from ..exceptions import ConditioningWarning
from ._criteria import effective_dof, reml_criterion, spectral_from_pencil, weighted_rss
from ._kernel import (
    DEFAULT_CHUNK_BYTES,
    blas_context,
    default_n_threads,
    polynomial_matrix,
    run_chunks,
    single_blas_thread,
    tps_from_sqdist,
    tps_kernel,
)
from ._tolerances import TINY, singular_tolerance

__all__ = [
    "GRAM_TOL",
    "Basis",
    "Cells",
    "Factor",
    "Grid",
    "LowRankPath",
    "Pencil",
    "RowSource",
    "accumulate",
    "binned_path_criteria",
    "cell_keys",
    "cell_means",
    "cell_sites",
    "cell_stats",
    "chunk_rows",
    "column_range",
    "design_rows",
    "fitted_rows",
    "gcv_from_path",
    "location_sums",
    "loo_from_locations",
    "loo_predictions",
    "lowrank_bootstrap",
    "make_basis",
    "make_grid",
    "merge_cells",
    "merge_factors",
    "path",
    "path_criteria",
    "pencil",
    "reml_from_path",
    "rho_grid",
    "row_path",
    "select_centers",
    "spline_coefficients",
]

#: Eigenvalues of the projected centre kernel at or below this fraction of
#: the largest (times the number of centres) are numerically zero (functions
#: that vanish at the centres). Deliberately looser than
#: :func:`~._tolerances.singular_tolerance` (``n_c * 1e-13 * top`` instead of
#: ``n_c * eps * top``): it decides once, when the basis is built, which
#: functions exist (dropped with a ConditioningWarning), not whether a later
#: solve is singular; a function whose bending energy is this far below the
#: largest is a near-duplicate-centre artefact, not a smooth direction.
_EIG_DROP = 1e-13
#: Scratch bytes of one block of the fused kernel evaluation in
#: :func:`design_rows` (two such arrays per thread: they stay in the core's
#: L2 cache; 512 KiB made the design of 200 candidates 14% faster than 2 MiB,
#: of 300 9%, with the same rounding to 1e-15).
_BLOCK_BYTES = 2**19
#: Number of independent TSQR accumulators (fixed, so the result does not
#: depend on the number of threads).
_N_GROUPS = 4
#: A chunk of the design has at least this many rows (unless the data have
#: fewer): below it a thread costs more than it saves.
_MIN_CHUNK_ROWS = 1024


# --------------------------------------------------------------------------
# Centres and the basis
# --------------------------------------------------------------------------
def select_centers(Xn, n_centers, rng, *, oversample=8):
    """Space-filling centres chosen from the rows of ``Xn``.

    A random subsample of ``oversample * n_centers`` distinct rows (all rows
    if fewer), then greedy farthest-point selection from its first point:
    each new centre is the candidate farthest from the centres chosen so
    far. Deterministic given ``rng`` (a ``numpy.random.RandomState``) and
    independent of any chunking of the data.

    Parameters
    ----------
    Xn : ndarray of shape (n, d)
        The points (distinct rows).
    n_centers : int
        Number of centres, ``<= n``.
    rng : numpy.random.RandomState

    Returns
    -------
    ndarray of shape (n_centers,)
        Row indices into ``Xn``.
    """
    n = Xn.shape[0]
    pool_size = min(n, max(int(oversample) * int(n_centers), int(n_centers)))
    pool = np.sort(rng.choice(n, size=pool_size, replace=False)) if pool_size < n else None
    Xp = Xn if pool is None else Xn[pool]
    chosen = np.empty(n_centers, dtype=np.intp)
    start = int(rng.randint(Xp.shape[0]))
    chosen[0] = start
    # Coordinates as contiguous columns and reused scratch: the squared
    # distance to the new centre is summed coordinate by coordinate, in the
    # order of ``((Xp - c) ** 2).sum(axis=1)`` (the same rounding), at a
    # fraction of its per-call overhead.
    cols = [np.ascontiguousarray(Xp[:, j]) for j in range(Xp.shape[1])]
    d2 = np.empty(Xp.shape[0])
    new = np.empty_like(d2)
    diff = np.empty_like(d2)

    def sqdist(i, out):
        # the first coordinate's square straight into ``out`` (0 + a == a:
        # the same bits as summing from zero, two passes fewer)
        np.subtract(cols[0], cols[0][i], out=diff)
        np.multiply(diff, diff, out=out)
        for c in cols[1:]:
            np.subtract(c, c[i], out=diff)
            np.multiply(diff, diff, out=diff)
            np.add(out, diff, out=out)
        return out

    sqdist(start, d2)
    for j in range(1, n_centers):
        nxt = int(d2.argmax())
        chosen[j] = nxt
        np.minimum(d2, sqdist(nxt, new), out=d2)
    idx = chosen if pool is None else pool[chosen]
    return np.sort(idx)


class Basis(NamedTuple):
    """A rank-reduced thin plate spline basis.

    ``z(x) = [phi(x, centers) @ M, p(x)]``: ``centers (n_c, d)`` in
    normalised coordinates, ``M (n_c, r)`` (orthonormal columns satisfying
    the side conditions), ``penalty (r,)`` the bending energy of each column
    (the penalty is ``diag(penalty, 0_m)``), ``powers (m, d)``.
    """

    centers: np.ndarray
    M: np.ndarray
    penalty: np.ndarray
    powers: np.ndarray

    @property
    def n_basis(self):
        return self.M.shape[1] + self.powers.shape[0]


def make_basis(Cn, powers, n_basis=None):
    """The basis on centres ``Cn``; ``n_basis < len(Cn)`` truncates (Wood 2003).

    Eigen-directions of the projected centre kernel that are numerically
    zero (near-duplicate centres) are dropped with a
    :class:`~skrbf.exceptions.ConditioningWarning`.

    Returns
    -------
    Basis
    """
    with blas_context(Cn.shape[0]):
        return _make_basis(Cn, powers, n_basis)


def _make_basis(Cn, powers, n_basis):
    n_c = Cn.shape[0]
    m = powers.shape[0]
    # Q = [Q1, Q2] of the QR factorisation of P, kept as its m Householder
    # reflectors: Q^T K Q (and Q2 U below) by applying them, O(m n_c^2),
    # instead of forming Q2 and two GEMMs with it (O(n_c^3), 9x the time
    # at n_c = 200); the same matrices to rounding
    reflectors, tau, _, info = lapack.dgeqrf(polynomial_matrix(Cn, powers))
    if info != 0:  # pragma: no cover - LAPACK argument error
        raise RuntimeError(f"LAPACK dgeqrf failed (info={info}).")
    # tps_kernel is exactly symmetric: its transpose is the F-ordered kernel
    G = _apply_q(reflectors, tau, _apply_q(reflectors, tau, tps_kernel(Cn).T, "L", "T"), "R", "N")
    G = G[m:, m:]
    G = 0.5 * (G + G.T)
    e, U = linalg.eigh(G, driver="evd", check_finite=False)  # divide and conquer: fastest
    e, U = e[::-1], U[:, ::-1]
    r = n_c - m if n_basis is None else int(n_basis) - m
    e, U = e[:r], U[:, :r]
    top = float(e[0]) if e.size else 1.0
    keep = e > _EIG_DROP * max(top, TINY) * max(n_c, 1)
    if not keep.all():
        warnings.warn(
            f"{int((~keep).sum())} of the {r} penalised basis functions vanish "
            "numerically at the centres (near-duplicate centres) and were dropped; "
            f"the basis has {int(keep.sum()) + m} functions. Use distinct, "
            "well-separated centres.",
            ConditioningWarning,
            stacklevel=4,
        )
        e, U = e[keep], U[:, keep]
    QU = np.zeros((n_c, U.shape[1]), order="F")
    QU[m:] = U
    return Basis(np.ascontiguousarray(Cn), _apply_q(reflectors, tau, QU, "L", "N"), e, powers)


def _apply_q(reflectors, tau, C, side, trans):
    """``Q^T C``, ``Q C``, ``C Q`` ... of ``dgeqrf``'s reflectors, overwriting F-ordered ``C``."""
    n = C.shape[1] if side == "L" else C.shape[0]
    out, _, info = lapack.dormqr(side, trans, reflectors, tau, C, max(1, 64 * n), overwrite_c=1)
    if info != 0:  # pragma: no cover - LAPACK argument error
        raise RuntimeError(f"LAPACK dormqr failed (info={info}).")
    return out


def design_rows(basis, Xc, out=None):
    """Basis functions at the rows of ``Xc``: shape ``(rows, k)``.

    Fused and cache-blocked: the kernel of a block of rows (about
    ``_BLOCK_BYTES`` of squared distances and logarithms, so both scratch
    arrays stay in cache) is evaluated and projected onto the basis
    (``phi @ M``) before the next block, instead of materialising the
    ``rows x n_c`` kernel. The kernel is :func:`._kernel.tps_from_sqdist`
    with ``half=False`` (``t log t = 2 phi``): the factor 0.5 is folded into
    ``M`` (exact: a power of two). ``out`` may be any
    ``(rows, k)`` view (e.g. the left columns of a Fortran-ordered chunk).
    """
    rows = Xc.shape[0]
    C = basis.centers
    n_c = C.shape[0]
    r = basis.M.shape[1]
    if out is None:
        out = np.empty((rows, basis.n_basis), order="F")
    out[:, r:] = polynomial_matrix(Xc, basis.powers)
    if rows == 0 or r == 0:
        return out
    Mh = 0.5 * basis.M
    b = max(16, min(rows, _BLOCK_BYTES // (8 * max(n_c, 1))))
    d2 = np.empty((b, n_c))
    lg = np.empty((b, n_c))
    for s in range(0, rows, b):
        e = min(s + b, rows)
        nb = e - s
        dd, ll = d2[:nb], lg[:nb]
        cdist(Xc[s:e], C, "sqeuclidean", out=dd)
        tps_from_sqdist(dd, out=ll, overwrite_d2=True, half=False)  # 2 phi: Mh = M / 2
        np.matmul(ll, Mh, out=out[s:e, :r])
    return out


def chunk_rows(basis, n_targets=1, chunk_bytes=DEFAULT_CHUNK_BYTES):
    """Rows per chunk so that one chunk's scratch stays within ``chunk_bytes``."""
    per_row = 8 * (basis.centers.shape[0] + 2 * (basis.n_basis + n_targets))
    return max(16, int(chunk_bytes // per_row))


# --------------------------------------------------------------------------
# The streamed data factor (TSQR)
# --------------------------------------------------------------------------
class Factor(NamedTuple):
    """``R^T R = Z^T W Z`` and the weighted data in its frame.

    ``R (k, k)`` upper triangular, ``f (k, t) = Q^T W^(1/2) y``, ``r0 (t,)``
    the weighted residual sums of squares outside the span of ``Z``,
    ``n`` the number of rows with positive weight.
    """

    R: np.ndarray
    f: np.ndarray
    r0: np.ndarray
    n: int
    tri: object = None  # the whole (k + t) x (k + t) triangle, for merging


def _factor_from_triangle(A, k, n):
    A = np.triu(A)
    return Factor(A[:k, :k].copy(), A[:k, k:].copy(), (A[k:, k:] ** 2).sum(axis=0), n, A)


def merge_factors(a, b):
    """The factor of the union of the rows of two factors (one QR update)."""
    k = a.R.shape[0]
    A = _fold(np.array(a.tri, order="F"), np.array(b.tri, order="F"))
    return _factor_from_triangle(A, k, a.n + b.n)


def _fold(A, B):
    """QR update of the upper triangle ``A`` with the rows ``B`` (both overwritten)."""
    if B.shape[0] == 0:
        return A
    nb = max(1, min(32, A.shape[0]))
    A, _, _, info = lapack.dtpqrt(0, nb, A, B, overwrite_a=1, overwrite_b=1)
    if info != 0:  # pragma: no cover - LAPACK argument error
        raise RuntimeError(f"LAPACK dtpqrt failed (info={info}).")
    return A


class RowSource:
    """Rows of the design, computed in chunks or held when they fit.

    ``Xn (N, d)`` normalised points, ``y (N, t)``, ``w (N,)``. With
    ``hold=True`` the whole ``N x k`` design is computed once and kept
    (the caller checks the memory budget); otherwise every pass
    recomputes the kernel chunk by chunk.
    """

    def __init__(self, basis, Xn, y, w, *, chunk_bytes=DEFAULT_CHUNK_BYTES, hold=False):
        self.basis = basis
        self.Xn = Xn
        self.y = y
        self.w = w
        # at least _N_GROUPS chunks (of at least _MIN_CHUNK_ROWS rows), so that
        # the accumulators' threads share even a small fit; fixed by the
        # number of rows, never by the threads
        rows = chunk_rows(basis, y.shape[1], chunk_bytes)
        self.rows = min(rows, max(_MIN_CHUNK_ROWS, -(-Xn.shape[0] // _N_GROUPS)))
        self.Z = None
        if hold:
            Z = np.empty((Xn.shape[0], basis.n_basis))

            def work(start):
                stop = min(start + self.rows, Xn.shape[0])
                design_rows(basis, Xn[start:stop], out=Z[start:stop])

            # BLAS on one thread: the blocks are small, and a threaded BLAS
            # whose threads wait for each other on a busy machine burnt 3x
            # the CPU time here (threads over chunks use the cores instead).
            # The thread count is read before the one-thread BLAS limit,
            # which would otherwise make it 1.
            n_threads = default_n_threads()
            with single_blas_thread():
                run_chunks(work, list(range(0, Xn.shape[0], self.rows)), n_threads)
            self.Z = Z

    @property
    def n(self):
        return self.Xn.shape[0]

    def block(self, idx, out=None):
        """Design rows for ``idx`` (a slice or an index array), into ``out`` if given."""
        if self.Z is not None:
            if out is None:
                return self.Z[idx]
            out[...] = self.Z[idx]
            return out
        return design_rows(self.basis, self.Xn[idx], out=out)

    def index_chunks(self, idx=None):
        """The rows ``idx`` (default all) as a list of chunks (slices or arrays)."""
        if idx is None:
            return [slice(s, min(s + self.rows, self.n)) for s in range(0, self.n, self.rows)]
        idx = np.asarray(idx)
        return [idx[s : s + self.rows] for s in range(0, idx.size, self.rows)]


def accumulate(source, idx=None, *, n_threads=None, method="auto"):
    """The data factor of the weighted rows ``idx`` (default all) of ``source``.

    The chunks are split into a fixed number of contiguous groups; each
    group folds its chunks into its own accumulator (threads over groups),
    and the group accumulators are combined in order, so the result does not
    depend on the number of threads. Zero-weight rows are skipped.

    ``method="qr"`` folds every chunk into a triangle by QR updates (TSQR).
    ``method="auto"`` (default) first accumulates the Gram matrix of
    ``[W^(1/2) Z, W^(1/2) y]`` (``syrk``, a quarter of the QR updates' time)
    and takes its Cholesky factor, which is the same triangle, when the
    squared condition number costs at most ``GRAM_TOL`` relative accuracy
    (:func:`_gram_is_accurate`); otherwise it makes the pass again by QR.

    Returns
    -------
    Factor
    """
    if method not in ("auto", "qr"):  # pragma: no cover - internal argument
        raise ValueError(f"method must be 'auto' or 'qr'; got {method!r}.")
    if n_threads is None:
        n_threads = default_n_threads()  # before the one-thread BLAS limit
    if method == "auto":
        fac = _accumulate(source, idx, n_threads, gram=True)
        if fac is not None:
            return fac
    return _accumulate(source, idx, n_threads, gram=False)


#: The Gram accumulation is accepted when ``eps * cond(R_eq)^2`` (the relative
#: error the squared condition number costs, ``R_eq`` the factor with unit
#: columns) and ``eps * |W^(1/2) y|^2 / r0`` (the cancellation in the residual
#: sum of squares outside the span) are both at most this; otherwise the
#: factor is recomputed by QR updates. Smooth fits of noisy data (the large-N
#: use) have ``cond(R_eq)`` of a few hundred, far inside; near-interpolating
#: systems (centres at all data points) are far outside and take the QR path.
GRAM_TOL = 1e-10


def _gram_is_accurate(A, G_diag, k):
    """Whether the Cholesky triangle ``A`` of the Gram is as good as TSQR's."""
    eps = np.finfo(float).eps
    norms = np.sqrt(G_diag[:k])
    if k and not (norms > 0).all():
        return False
    if k:
        sv = linalg.svdvals(A[:k, :k] / norms, check_finite=False)
        if not sv[-1] > 0 or eps * (sv[0] / sv[-1]) ** 2 > GRAM_TOL:
            return False
    yy = G_diag[k:]
    r0 = (np.triu(A[k:, k:]) ** 2).sum(axis=0)
    return bool(np.all(eps * yy <= GRAM_TOL * r0))


def _accumulate(source, idx, n_threads, *, gram):
    k = source.basis.n_basis
    t = source.y.shape[1]
    chunks = source.index_chunks(idx)
    n_groups = max(1, min(_N_GROUPS, len(chunks)))
    bounds = np.linspace(0, len(chunks), n_groups + 1).round().astype(int)
    acc = [None] * n_groups
    counts = [0] * n_groups

    def work(g):
        A = np.zeros((k + t, k + t), order="F")
        n_pos = 0
        for c in chunks[bounds[g] : bounds[g + 1]]:
            w = source.w[c]
            pos = w > 0
            if not pos.all():
                c = (np.arange(source.n)[c] if isinstance(c, slice) else c)[pos]
                w = w[pos]
            n_pos += int(w.size)
            if w.size == 0:
                continue
            B = np.empty((w.size, k + t), order="F")
            source.block(c, out=B[:, :k])  # no intermediate copy of the design
            B[:, k:] = source.y[c]
            if not (w == 1.0).all():
                B *= np.sqrt(w)[:, None]
            if gram:  # upper triangle of A += B^T B
                A = blas.dsyrk(1.0, B, beta=1.0, c=A, trans=1, lower=0, overwrite_c=1)
            else:
                A = _fold(A, B)
        acc[g] = A
        counts[g] = n_pos

    with single_blas_thread():
        run_chunks(work, list(range(n_groups)), n_threads)
        A = acc[0]
        if gram:
            for g in range(1, n_groups):
                A += acc[g]
            G_diag = np.diag(A).copy()
            A, info = lapack.dpotrf(A, lower=0, clean=1, overwrite_a=1)
            if info != 0 or not _gram_is_accurate(A, G_diag, k):
                return None
        else:
            for g in range(1, n_groups):
                A = _fold(A, np.asfortranarray(np.triu(acc[g])))
    # tpqrt leaves a triangle with possibly negative diagonal: fine for R.
    return _factor_from_triangle(A, k, sum(counts))


# --------------------------------------------------------------------------
# The pencil: one decomposition for every rho
# --------------------------------------------------------------------------
class Pencil(NamedTuple):
    """The pencil ``(R^T R, S)`` diagonalised (see the module docstring).

    ``b (k,)``, ``s (k,)`` data and penalty eigenvalues (``b + s = 1``),
    ``T (k, k)`` with ``theta = T u``, ``F (k, k)``, ``g (k, t)``, the
    factor's ``f`` and ``r0``, ``alpha`` the penalty scale (per-rho
    denominators are ``b + rho s / alpha``), ``n_unpenalised`` the number
    of directions with ``s = 0``, ``rcond`` the reciprocal condition
    number of ``L``, ``n`` the rows with positive weight, and the spectral
    form of :mod:`._criteria` in normalised rho units: ``ev`` (data-to-penalty
    eigenvalues ``alpha b_j / s_j`` of the penalised directions) and ``q``
    (the data in the data-orthonormal basis).
    """

    b: np.ndarray
    s: np.ndarray
    T: np.ndarray
    F: np.ndarray
    g: np.ndarray
    f: np.ndarray
    r0: np.ndarray
    alpha: float
    n_unpenalised: int
    rcond: float
    n: int
    ev: np.ndarray
    q: np.ndarray


def pencil(factor, basis):
    """Diagonalise the pencil of ``factor`` and ``basis``'s penalty."""
    with blas_context(factor.R.shape[0]):
        return _pencil(factor, basis)


def _pencil(factor, basis):
    R = factor.R
    k = R.shape[0]
    r = basis.M.shape[1]
    pen = basis.penalty
    alpha = float((R * R).sum() / max(pen.sum(), TINY)) if r else 1.0
    if not np.isfinite(alpha) or alpha <= 0:
        alpha = 1.0
    Sh = np.zeros((r, k))
    Sh[np.arange(r), np.arange(r)] = np.sqrt(alpha * pen)
    Lt = linalg.qr(np.vstack([R, Sh]), mode="r", check_finite=False)[0][:k]
    diag = np.abs(np.diag(Lt))
    rcond = 0.0
    if diag.size and diag.min() > 0:
        rcond, _ = lapack.dtrcon(np.asfortranarray(Lt), norm="1", uplo="U", diag="N")
        rcond = float(rcond)
    if rcond < singular_tolerance(k):
        # L is numerically singular (the centres do not determine the
        # polynomial on these rows): regularise the zero pivots.
        warnings.warn(
            "The rank-reduced system is numerically singular (the rows do not "
            "determine every basis function); a minimum-norm solution is used.",
            ConditioningWarning,
            stacklevel=4,
        )
        tiny = singular_tolerance(k, diag.max())
        Lt[np.arange(k), np.arange(k)] = np.where(diag < tiny, tiny, Lt.diagonal())
    Li = linalg.solve_triangular(Lt, np.eye(k), lower=False, check_finite=False)  # L^-T
    C2 = Sh @ Li
    _, sigma, Vt = linalg.svd(C2, full_matrices=True, check_finite=False)
    V = Vt.T
    s = np.zeros(k)
    s[: sigma.size] = sigma**2
    F = (R @ Li) @ V
    b = (F * F).sum(axis=0)
    g = F.T @ factor.f
    # The spectral form of _criteria: rotate to a data-orthonormal basis
    # (u'_j = sqrt(b_j) u_j); directions the data do not see (b_j = 0) are
    # fully penalised (ev = 0, q = 0).
    seen = b > singular_tolerance(k, float(b.max(initial=0.0)))
    sb = np.where(seen, b, 1.0)
    with np.errstate(divide="ignore"):
        ratio = np.where(seen, s / (alpha * sb), np.inf)
    qr = np.where(seen[:, None], g / np.sqrt(sb)[:, None], 0.0)
    ev, q, n_unpen = spectral_from_pencil(ratio, qr)
    return Pencil(b, s, Li @ V, F, g, factor.f, factor.r0, alpha, n_unpen, rcond, factor.n, ev, q)


def _denominators(pc, rhos_n):
    """``b + rho s / alpha`` of shape ``(k, R)``."""
    return pc.b[:, None] + (np.asarray(rhos_n, dtype=float) / pc.alpha)[None, :] * pc.s[:, None]


def _inverse(den):
    """``1 / den`` with numerically zero entries (per column) dropped."""
    k = den.shape[0]
    tol = singular_tolerance(k, den.max(axis=0, keepdims=True))
    ok = den > tol
    return np.where(ok, 1.0 / np.where(ok, den, 1.0), 0.0)


class LowRankPath(NamedTuple):
    """Per-rho results of the ``O(k)`` path.

    ``u (k, R, t)`` rotated coefficients, ``theta (k, R, t)`` basis
    coefficients, ``rss (R, t)`` weighted residual sums of squares,
    ``dof (R,)`` trace of the hat matrix, ``inv (k, R)`` the inverse
    denominators, ``rcond (R,)`` reciprocal condition numbers.
    """

    u: np.ndarray
    theta: np.ndarray
    rss: np.ndarray
    dof: np.ndarray
    inv: np.ndarray
    rcond: np.ndarray


def path(pc, rhos_n):
    """Coefficients, RSS and trace(H) for every rho in ``O(k^2)`` each."""
    rhos_n = np.atleast_1d(np.asarray(rhos_n, dtype=float))
    den = _denominators(pc, rhos_n)
    inv = _inverse(den)
    u = pc.g[:, None, :] * inv[:, :, None]  # (k, R, t)
    k, R, t = u.shape
    rss = weighted_rss(pc.ev, pc.q, rhos_n, pc.r0)
    dof = effective_dof(pc.ev, rhos_n, pc.n_unpenalised)
    theta = (pc.T @ u.reshape(k, R * t)).reshape(k, R, t)
    with np.errstate(divide="ignore", invalid="ignore"):
        rcond = np.where(inv > 0, den, 0.0).min(axis=0) / den.max(axis=0)
    rcond = np.nan_to_num(rcond * pc.rcond**2, nan=0.0)
    return LowRankPath(u, theta, rss, dof, inv, rcond)


def spline_coefficients(basis, theta):
    """Kernel weights at the centres and polynomial coefficients.

    ``theta`` ``(k, ...)``; returns ``(lam (n_c, ...), a (m, ...))``.
    """
    r = basis.M.shape[1]
    lam = np.tensordot(basis.M, theta[:r], axes=(1, 0))
    return lam, theta[r:]


def row_path(source, pc, pf, idx=None, *, want_hat=True, n_threads=None):
    """Fitted values (and hat factors) at the rows ``idx`` for every rho.

    Returns ``fitted (n_rows, R, t)`` and ``q (n_rows, R)`` with
    ``q_i = sum_j (z_i^T T)_j^2 inv_j`` (the hat diagonal is ``w_i q_i``),
    computed chunk by chunk (threads over chunks).
    """
    chunks = source.index_chunks(idx)
    n_rows = source.n if idx is None else int(np.asarray(idx).size)
    k, R, t = pf.u.shape
    fitted = np.empty((n_rows, R, t))
    q = np.empty((n_rows, R)) if want_hat else None
    offsets = np.cumsum([0] + [_chunk_len(c) for c in chunks])
    U = pf.u.reshape(k, R * t)

    def work(j):
        E = source.block(chunks[j]) @ pc.T
        a, b = offsets[j], offsets[j + 1]
        fitted[a:b] = (E @ U).reshape(b - a, R, t)
        if want_hat:
            E *= E
            q[a:b] = E @ pf.inv

    if n_threads is None:
        n_threads = default_n_threads()  # before the one-thread BLAS limit
    with single_blas_thread():
        run_chunks(work, list(range(len(chunks))), n_threads)
    return fitted, q


def fitted_rows(source, theta, idx=None, *, n_threads=None):
    """The fit ``z(x_i)^T theta`` at the rows ``idx`` (default all), chunk by chunk.

    ``theta (k, t)`` basis coefficients (one rho); returns ``(n_rows, t)``.
    Cheaper than :func:`row_path` for one rho: no rotation to the pencil's
    frame, ``O(k t)`` per row after the design.
    """
    chunks = source.index_chunks(idx)
    offsets = np.cumsum([0] + [_chunk_len(c) for c in chunks])
    out = np.empty((int(offsets[-1]), theta.shape[1]))

    def work(j):
        out[offsets[j] : offsets[j + 1]] = source.block(chunks[j]) @ theta

    if n_threads is None:
        n_threads = default_n_threads()  # before the one-thread BLAS limit
    with single_blas_thread():
        run_chunks(work, list(range(len(chunks))), n_threads)
    return out


def _chunk_len(c):
    return c.stop - c.start if isinstance(c, slice) else int(c.size)


def location_sums(y, w, group_of):
    """Summed weight ``w_g`` and weighted mean target ``ybar_g`` of each location.

    ``group_of (N,)`` maps samples to locations ``0..G-1``; locations of zero
    total weight get ``ybar_g = 0``. Returns ``(w_g (G,), ybar_g (G, t))``.
    """
    n_groups = int(group_of.max()) + 1 if group_of.size else 0
    wg = np.bincount(group_of, weights=w, minlength=n_groups)
    yg = np.zeros((n_groups, y.shape[1]))
    np.add.at(yg, group_of, w[:, None] * y)
    pos = wg > 0
    yg[pos] /= wg[pos, None]
    return wg, yg


def loo_from_locations(ws, ys, fitted, q):
    """Leave-location-out predictions from each sample's location sums.

    ``ws (N,)`` and ``ys (N, t)`` are the summed weight and weighted mean
    target of the sample's location (:func:`location_sums`), ``fitted (N, R,
    t)`` and ``q (N, R)`` from :func:`row_path`: the prediction is
    ``ybar_g - (ybar_g - s_g) / (1 - w_g q_g)``; zero-weight locations are
    predicted by the fit.
    """
    ys = ys[:, None, :]
    one_minus_h = 1.0 - ws[:, None] * q
    with np.errstate(divide="ignore", invalid="ignore"):
        loo = ys - (ys - fitted) / one_minus_h[:, :, None]
    return np.where((ws > 0)[:, None, None], loo, fitted)


def loo_predictions(y, w, group_of, fitted, q):
    """Exact leave-one-out predictions, a location left out with all its copies.

    ``y (N, t)``, ``w (N,)`` sample weights, ``group_of (N,)`` the sample's
    distinct location, ``fitted (N, R, t)`` and ``q (N, R)`` from
    :func:`row_path`. For location ``g`` with summed weight ``w_g`` and
    weighted mean target ``ybar_g`` the leave-out prediction is
    ``ybar_g - (ybar_g - s_g) / (1 - w_g q_g)``; zero-weight locations are
    predicted by the fit.
    """
    wg, yg = location_sums(y, w, group_of)
    return loo_from_locations(wg[group_of], yg[group_of], fitted, q)


# --------------------------------------------------------------------------
# Bootstrap sets
# --------------------------------------------------------------------------
def _split_losses(source, basis, train, test, rhos_n, loss):
    from ._bootstrap import losses_per_column

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditioningWarning)
        pc = pencil(accumulate(source, train, n_threads=1), basis)
    pf = path(pc, rhos_n)
    fitted, _ = row_path(source, pc, pf, test, want_hat=False, n_threads=1)
    return losses_per_column(loss, source.y[test], fitted)


def lowrank_bootstrap(source, basis, splits, rhos_n, loss, *, size_scaling=False, n_jobs=None):
    """Out-of-bag losses of every bootstrap split for every rho.

    Each split's factor is accumulated from its in-bag rows (the unique
    drawn samples, with their weights) and diagonalised on its own; the
    out-of-bag rows are then predicted for every rho. With
    ``size_scaling`` split ``b`` is fitted with ``rho * len(train_b) / N``.
    ``n_jobs=None`` runs the splits on threads of this process; an int uses
    joblib (any backend). BLAS runs on one thread per split, so the result
    does not depend on ``n_jobs``.

    Returns
    -------
    list of (test, losses (len(test), R))
    """
    from sklearn.utils.parallel import Parallel, delayed

    N = source.n
    tasks = []
    for train, test in splits:
        r = rhos_n * (len(train) / N) if size_scaling else rhos_n
        tasks.append((np.asarray(train), np.asarray(test), r))
    if n_jobs is None:
        out = [None] * len(tasks)

        def work(j):
            train, test, r = tasks[j]
            out[j] = _split_losses(source, basis, train, test, r, loss)

        # The thread count is read before the one-thread BLAS limit (inside
        # it default_n_threads() is 1 and the splits would run serially).
        n_threads = default_n_threads()
        with single_blas_thread():
            run_chunks(work, list(range(len(tasks))), n_threads)
    else:

        def one(train, test, r):
            with single_blas_thread():
                return _split_losses(source, basis, train, test, r, loss)

        out = Parallel(n_jobs=n_jobs)(delayed(one)(train, test, r) for train, test, r in tasks)
    return [(test, losses) for (_, test, _), losses in zip(tasks, out, strict=True)]


def rho_grid(pc, n_rhos=30):
    """A log-spaced rho grid from near interpolation to the polynomial fit.

    The penalised directions switch off at ``rho ~ alpha b_j / s_j``; the
    grid runs from a tenth of the smallest such value to 100 times the
    largest, with ``0`` prepended (normalised units).
    """
    # s_j = sigma_j^2 lies in [0, 1] (C1^T C1 + C2^T C2 = I): top = 1.
    pen = pc.s > singular_tolerance(pc.s.size)
    ratio = pc.alpha * pc.b[pen] / pc.s[pen]
    top = float(ratio.max()) if ratio.size else 1.0
    if not np.isfinite(top) or top <= 0:
        top = 1.0
    positive = ratio[ratio > top * 1e-12]
    low = float(positive.min()) if positive.size else top * 1e-12
    return np.concatenate([[0.0], np.geomspace(low / 10.0, top * 100.0, n_rhos - 1)])


def reml_from_path(pc, rhos_n):
    """REML (:func:`._criteria.reml_criterion`) per rho, averaged over targets.

    NaN (undefined, as on the exact path) without more rows of positive
    weight than unpenalised directions.
    """
    if pc.n <= pc.n_unpenalised:
        return np.full(np.shape(rhos_n), np.nan)
    v = reml_criterion(pc.ev, pc.q, rhos_n, n_samples=pc.n, n_null=pc.n_unpenalised, r0=pc.r0)
    return v.mean(axis=-1)


def gcv_from_path(pf, n):
    """GCV ``n RSS / (n - trace H)^2`` per rho, averaged over targets.

    ``n`` is the number of rows with positive weight; NaN where
    ``n - trace H`` is numerically zero (interpolation).
    """
    resid_dof = n - pf.dof
    ok = resid_dof > 1e-8 * n
    with np.errstate(divide="ignore", invalid="ignore"):
        out = n * pf.rss.mean(axis=1) / np.where(ok, resid_dof, 1.0) ** 2
    return np.where(ok, out, np.nan)


def _one_pass_columns(pc, pf, rhos_n):
    """The criteria of the pencil alone: GCV, REML and the effective dof ``(R,)``."""
    return {
        "gcv": gcv_from_path(pf, pc.n),
        "reml": reml_from_path(pc, rhos_n),
        "effective_dof": pf.dof.copy(),
    }


def _row_columns(loss, y, fitted, loo):
    """The row pass's columns from fitted and leave-one-out values ``(N, R, t)``."""
    from ._bootstrap import losses_per_column, no_information_error

    gamma = no_information_error(loss, y, np.transpose(fitted, (0, 2, 1)))
    return dict(
        training_error=losses_per_column(loss, y, fitted).mean(axis=0),
        no_information_error=np.atleast_1d(gamma),
        loo_error=losses_per_column(loss, y, loo).mean(axis=0),
        fitted_values=fitted,
        loo_values=loo,
    )


def path_criteria(source, pc, pf, rhos_n, loss, group_of=None, *, rows=True, n_threads=None):
    """Every full-data criterion of the rank-reduced path.

    Parameters
    ----------
    source : RowSource
    pc : Pencil
    pf : LowRankPath
    rhos_n : ndarray of shape (R,)
        The rhos of ``pf`` (normalised units).
    loss : str or callable
    group_of : ndarray of shape (N,), optional
        Each sample's distinct location (exact duplicates share one), for
        leave-one-out that leaves a location out with all its copies;
        ``None`` means all rows are distinct.
    rows : bool
        Make the second pass over the rows (training error, exact LOO,
        no-information error); otherwise those are NaN.

    Returns
    -------
    dict
        ``training_error``, ``no_information_error``, ``loo_error``,
        ``gcv``, ``reml`` (negative restricted log-likelihood),
        ``effective_dof`` (each ``(R,)``), and ``fitted_values`` and
        ``loo_values`` ``(N, R, t)`` (``None`` without the row pass).
    """
    R = pf.dof.size
    out = _one_pass_columns(pc, pf, rhos_n)
    nan = np.full(R, np.nan)
    if not rows:
        out.update(
            training_error=nan,
            no_information_error=nan.copy(),
            loo_error=nan.copy(),
            fitted_values=None,
            loo_values=None,
        )
        return out
    fitted, q = row_path(source, pc, pf, n_threads=n_threads)
    y = source.y
    if group_of is None:
        group_of = np.arange(source.n)
    loo = loo_predictions(y, source.w, group_of, fitted, q)
    out.update(_row_columns(loss, y, fitted, loo))
    return out


# --------------------------------------------------------------------------
# The discretized design (mgcv's bam(discrete=TRUE)): per-cell sufficient statistics
# --------------------------------------------------------------------------
#: Occupied cells are found by counting over the whole grid (``bincount``)
#: when it has at most this many cells (or twice the rows), by sorting the
#: cell ids otherwise.
_DENSE_CELLS = 2**22


class Grid(NamedTuple):
    """Square cells: ``lo (d,)`` the lower corner, ``width`` the side, ``shape`` cells per axis."""

    lo: np.ndarray
    width: float
    shape: tuple


def make_grid(lo, hi, bins):
    """The grid of square cells with ``bins`` cells along the widest axis of ``[lo, hi]``.

    The side is ``width = max(hi - lo) / bins``; an axis of extent ``e``
    has ``max(1, ceil(e / width))`` cells (to a relative ``1e-9``, so the
    widest has exactly ``bins``). A degenerate box (all points equal) has
    one cell.

    Raises
    ------
    ValueError
        When the grid has more cells than a 63-bit cell id can number.
    """
    lo = np.asarray(lo, dtype=float)
    ext = np.asarray(hi, dtype=float) - lo
    top = float(ext.max(initial=0.0))
    width = top / int(bins) if top > 0 else 1.0
    shape = tuple(int(max(1, np.ceil(e / width - 1e-9))) for e in ext)
    if float(np.prod([float(s) for s in shape])) >= 2.0**62:
        raise ValueError(
            f"discretize={bins} in {lo.size} dimensions gives a grid of more than 2**62 "
            "cells; use fewer bins."
        )
    return Grid(lo, float(width), shape)


def column_range(X):
    """``(min, max)`` of each column of ``X`` (column by column: several times
    faster than ``X.min(axis=0)`` on a C-ordered array)."""
    d = X.shape[1]
    lo = np.array([X[:, j].min() for j in range(d)]) if X.shape[0] else np.full(d, np.inf)
    hi = np.array([X[:, j].max() for j in range(d)]) if X.shape[0] else np.full(d, -np.inf)
    return lo, hi


def _cell_index(grid, X):
    """Integer cell coordinates of the rows, one array per axis (clipped into the grid)."""
    out = []
    for j in range(X.shape[1]):
        t = X[:, j] - grid.lo[j]
        t /= grid.width
        np.floor(t, out=t)
        np.clip(t, 0, grid.shape[j] - 1, out=t)
        out.append(t.astype(np.int64))
    return out


def cell_keys(grid, X):
    """The cell id of each row of ``X`` (row-major over ``grid.shape``).

    Cell ``(i_1, ..., i_d)`` with ``i_j = floor((x_j - lo_j) / width)``,
    clipped to ``0 .. shape_j - 1`` (the upper boundary belongs to the last
    cell).
    """
    return np.ravel_multi_index(tuple(_cell_index(grid, X)), grid.shape)


def _corners(grid, keys):
    """Lower corners of the cells ``keys``: ``lo + i * width`` (the same rounding everywhere)."""
    idx = np.stack(np.unravel_index(keys, grid.shape), axis=1)
    return grid.lo + idx * grid.width


class Cells(NamedTuple):
    """Sufficient statistics of the occupied cells (rows with positive weight).

    ``key (M,)`` sorted cell ids, ``count (M,)`` rows, ``w (M,)`` summed
    weights, ``dx (M, d)`` the weighted sums of ``x - corner`` (offsets from
    the cell's lower corner: no cancellation), ``wy (M, t)`` the weighted
    sums of ``y`` and ``m2 (M, t)`` the weighted sums of squares about the
    weighted mean.
    """

    key: np.ndarray
    count: np.ndarray
    w: np.ndarray
    dx: np.ndarray
    wy: np.ndarray
    m2: np.ndarray


def cell_stats(grid, X, y, w):
    """The :class:`Cells` of the rows ``X (N, d)``, ``y (N, t)``, ``w (N,)``.

    Rows with zero weight are left out. ``O(N)`` (plus a sort of the cell ids
    when the grid is large); nothing of size ``N x k``.
    """
    pos = w > 0
    if not pos.all():
        X, y, w = X[pos], y[pos], w[pos]
    n, d = X.shape
    t = y.shape[1]
    idx = _cell_index(grid, X)
    keys = np.ravel_multi_index(tuple(idx), grid.shape)
    total = int(np.prod(grid.shape))
    if total <= max(_DENSE_CELLS, 2 * n):
        counts = np.bincount(keys, minlength=total)
        key = np.flatnonzero(counts)
        where = np.empty(total, dtype=np.intp)
        where[key] = np.arange(key.size)
        inv = where[keys]
        count = counts[key]
    else:
        key, inv, count = np.unique(keys, return_inverse=True, return_counts=True)
        inv = inv.reshape(-1)
    M = key.size
    unit = bool((w == 1.0).all())
    W = count.astype(float) if unit else np.bincount(inv, weights=w, minlength=M)
    dx = np.empty((M, d))
    for j in range(d):
        # the offset from the cell's lower corner, as _corners computes it
        off = X[:, j] - (grid.lo[j] + idx[j] * grid.width)
        dx[:, j] = np.bincount(inv, weights=off if unit else w * off, minlength=M)
    wy = np.empty((M, t))
    m2 = np.empty((M, t))
    for j in range(t):
        yj = y[:, j]
        wy[:, j] = np.bincount(inv, weights=yj if unit else w * yj, minlength=M)
        r = yj - (wy[:, j] / W)[inv]
        r *= r
        m2[:, j] = np.bincount(inv, weights=r if unit else w * r, minlength=M)
    return Cells(key, count.astype(np.int64), W, dx, wy, m2)


def merge_cells(a, b):
    """The :class:`Cells` of the union of the rows of ``a`` and ``b`` (same grid).

    Sums add; the sums of squares combine with the pooled-variance update
    ``m2 = m2_a + m2_b + W_a W_b / (W_a + W_b) (ybar_a - ybar_b)^2``.
    """
    key = np.union1d(a.key, b.key)
    ia = np.searchsorted(key, a.key)
    ib = np.searchsorted(key, b.key)
    M = key.size

    def add(fa, fb):
        out = np.zeros((M,) + fa.shape[1:], dtype=fa.dtype)
        out[ia] += fa
        out[ib] += fb
        return out

    W = add(a.w, b.w)
    m2 = add(a.m2, b.m2)
    common, ca, cb = np.intersect1d(a.key, b.key, assume_unique=True, return_indices=True)
    if common.size:
        wa, wb = a.w[ca], b.w[cb]
        delta = a.wy[ca] / wa[:, None] - b.wy[cb] / wb[:, None]
        m2[np.searchsorted(key, common)] += (wa * wb / (wa + wb))[:, None] * delta**2
    return Cells(key, add(a.count, b.count), W, add(a.dx, b.dx), add(a.wy, b.wy), m2)


def cell_sites(grid, cells):
    """Each cell's site: the weighted centroid of its rows, ``corner + dx / w``."""
    return _corners(grid, cells.key) + cells.dx / cells.w[:, None]


def cell_means(cells):
    """Each cell's weighted mean target ``wy / w``."""
    return cells.wy / cells.w[:, None]


def binned_path_criteria(source, pc, pf, rhos_n, loss, y, w, cell_of, others=None):
    """:func:`path_criteria` of a discretized fit, for its rows.

    ``source`` is the :class:`RowSource` of the cells (sites, mean targets
    ``ybar_c``, summed weights ``W_c``); ``y (N, t)``, ``w (N,)`` the rows,
    ``cell_of (N,)`` each row's cell (``-1`` for a zero-weight row in a cell
    without positive weight, which keeps its own position: ``others``, the
    :class:`RowSource` of those rows in order). The fit and the hat factor
    are computed once per cell; a cell is left out with all its rows
    (``ybar_c - (ybar_c - s_c) / (1 - W_c q_c)``, the leave-location-out
    of the replaced rows), and each row takes its cell's values. Equal to
    :func:`path_criteria` of the replaced rows.
    """
    out = _one_pass_columns(pc, pf, rhos_n)
    fitted_c, q_c = row_path(source, pc, pf)
    loo_c = loo_from_locations(source.w, source.y, fitted_c, q_c)
    _, R, t = pf.u.shape
    N = y.shape[0]
    fitted = np.empty((N, R, t))
    loo = np.empty((N, R, t))
    inside = cell_of >= 0
    fitted[inside] = fitted_c[cell_of[inside]]
    loo[inside] = loo_c[cell_of[inside]]
    if others is not None and others.n:
        f_o, _ = row_path(others, pc, pf, want_hat=False)
        fitted[~inside] = f_o
        loo[~inside] = f_o  # zero weight: predicted by the fit
    out.update(_row_columns(loss, y, fitted, loo))
    return out
