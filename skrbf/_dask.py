"""Dask arrays in the rank-reduced fit: the data factor is computed on the workers.

:class:`~skrbf.ThinPlateSplineRegressor` and :class:`~skrbf.ThinPlateSplineCV`
with ``n_basis`` (or ``centers``) accept ``dask.array`` inputs in ``fit``:

1. a few reductions over the chunks (row counts, finiteness, the largest
   coordinate, the centroid, the spread) give the same normalisation as
   :func:`skrbf._core._fit.normalize` on the rows with positive weight;
2. the candidate pool (a few thousand rows drawn *by position* among the
   rows with positive weight, from ``random_state``) and the k-check rows
   are gathered to the client, so the centres are those of the in-memory
   fit whatever the chunking;
3. every chunk folds its rows into its own ``(k + t) x (k + t)`` triangular
   factor on a worker (:func:`skrbf._core._lowrank.accumulate`), and the
   triangles are merged pairwise (TSQR) in a fixed tree: only triangles
   travel, never the ``N x k`` design;
4. the pencil, the rho path and the fitted spline are computed on the
   client from the merged factor, as in memory;
5. for exact leave-one-out and the training error (``ThinPlateSplineCV``
   with ``criterion="loo"``, or up to ``ROW_PASS_MAX`` samples) a second
   pass runs one task per chunk: the fit and the hat diagonal at its rows for
   every rho, returning two ``(R,)`` loss sums (:class:`RowPass`). A location
   is left out with all its copies: the first pass also merges the chunks'
   row hashes in a tree on the workers, and only the rows whose location
   occurs in more than one chunk come to the client (their summed weights
   and mean targets go back out with the pass).

``predict`` of a dask array is ``map_blocks`` of the in-memory predict (a
dask array of the same row chunks). dask is imported only when a dask array
is passed; it stays an optional extra (``pip install "skrbf[dask]"``).
"""

import sys

import numpy as np
import scipy.sparse as sp

from ._core import _lowrank as lr
from ._core._fit import Normalization, check_scale, check_span, check_target_magnitude
from ._core._kernel import single_blas_thread
from ._input import ZERO_WEIGHT_MESSAGE

__all__ = [
    "any_dask",
    "is_dask_array",
    "lowrank_problem",
    "predict",
]

NEEDS_N_BASIS = (
    "X is a dask array: the exact thin plate spline (n_basis=None and centers=None) "
    "needs the whole N x N kernel in one process. Set n_basis=k for the rank-reduced "
    "spline, whose k x k data factor is computed chunk by chunk on the workers, or "
    "pass X.compute() (and y, sample_weight) when the data fit in memory."
)


def is_dask_array(a):
    """Whether ``a`` is a ``dask.array.Array`` (without importing dask)."""
    da = sys.modules.get("dask.array")
    return da is not None and isinstance(a, da.Array)


def any_dask(*arrays):
    """Whether any of ``arrays`` is a dask array."""
    return any(is_dask_array(a) for a in arrays)


def _check_chunks(a, name):
    if any(np.isnan(c) for axis in a.chunks for c in axis):
        raise ValueError(
            f"{name} is a dask array with unknown chunk sizes (e.g. after boolean "
            f"indexing); call {name}.compute_chunk_sizes() first. The rank-reduced fit "
            "aligns the rows of X, y and sample_weight and draws its centres by row "
            "position, so it needs the chunk sizes."
        )


def _numeric(a, name):
    kind = np.dtype(a.dtype).kind
    if kind == "c":
        raise ValueError(f"Complex {name} is not supported; got dtype {a.dtype}.")
    if kind not in "biuf":
        raise ValueError(f"{name} must be numeric; got a dask array of dtype {a.dtype}.")
    return a.astype(np.float64)


def _aligned(a, name, X, ndims):
    """``a`` as a float64 dask array with the row chunks of ``X``."""
    import dask.array as da

    if sp.issparse(a):
        raise TypeError(f"Sparse {name} is not supported; convert it with .toarray().")
    if is_dask_array(a):
        _check_chunks(a, name)
    else:
        a = np.asarray(a)
        a = da.from_array(a, chunks=(X.chunks[0],) + tuple((s,) for s in a.shape[1:]))
    if a.ndim not in ndims:
        raise ValueError(
            f"{name} must have {' or '.join(map(str, ndims))} dimension(s); got {a.ndim}."
        )
    if a.shape[0] != X.shape[0]:
        raise ValueError(
            "Found input variables with inconsistent numbers of samples: "
            f"[{X.shape[0]}, {a.shape[0]}]"
        )
    a = _numeric(a, name)
    return a.rechunk((X.chunks[0],) + tuple((s,) for s in a.shape[1:]))


def _inputs(estimator, X, y, sample_weight):
    """Validated, aligned dask arrays ``X (N, d)``, ``y``, ``w`` (or ``None``)."""
    import dask.array as da

    if not is_dask_array(X):
        X = da.from_array(np.asarray(X))
    _check_chunks(X, "X")
    if X.ndim != 2:
        raise ValueError(f"Expected a 2D array for X, got a {X.ndim}D dask array.")
    if X.shape[0] == 0 or X.shape[1] == 0:
        raise ValueError(f"Found array with shape {X.shape}; X needs samples and features.")
    X = _numeric(X, "X").rechunk({1: -1})
    y = _aligned(y, "y", X, (1, 2))
    w = None if sample_weight is None else _aligned(sample_weight, "sample_weight", X, (1,))
    estimator.n_features_in_ = int(X.shape[1])
    estimator.__dict__.pop("feature_names_in_", None)
    return X, y, w


# --------------------------------------------------------------------------
# Per-chunk tasks (run on the workers; plain numpy)
# --------------------------------------------------------------------------
def _positive(w, n):
    return np.ones(n, dtype=bool) if w is None else np.asarray(w) > 0


def _chunk_stats(x, y, w):
    x, y = np.asarray(x), np.asarray(y)
    out = {
        "n": x.shape[0],
        "finite_x": bool(np.isfinite(x).all()),
        "finite_y": bool(np.isfinite(y).all()),
        "finite_w": True,
        "negative_w": False,
    }
    if w is not None:
        w = np.asarray(w)
        out["finite_w"] = bool(np.isfinite(w).all())
        out["negative_w"] = bool((w < 0).any())
    pos = _positive(w, x.shape[0])
    xp = x[pos]
    out["n_pos"] = int(xp.shape[0])
    big = float(np.abs(xp).max()) if xp.size and out["finite_x"] else 0.0
    out["big"] = big
    # the rows of positive weight (a zero weight removes the row, as in memory):
    # the criteria square their residuals (check_target_magnitude)
    yp = np.asarray(y)[pos]
    out["big_y"] = float(np.abs(yp).max()) if yp.size and out["finite_y"] else 0.0
    # the column sums in units of this chunk's largest coordinate (no overflow)
    out["sum"] = (xp / big).sum(axis=0) if big > 0 else np.zeros(x.shape[1])
    # the box of the rows with positive weight (the grid of discretize)
    out["lo"], out["hi"] = lr.column_range(xp)
    return out


def _chunk_cells(x, y, w, grid):
    """This chunk's per-cell sums (:func:`~._core._lowrank.cell_stats`)."""
    x, y, w = _chunk_arrays(x, y, w)
    return lr.cell_stats(grid, x, y, w)


def _chunk_spread(x, w, shift):
    """This chunk's ``max |x - shift|`` and largest squared radius in units of it."""
    x = np.asarray(x)
    D = x[_positive(w, x.shape[0])] - shift
    if not D.size:
        return 0.0, 0.0
    with np.errstate(over="ignore", invalid="ignore"):
        span = float(np.abs(D).max())
        if span == 0.0 or not np.isfinite(span):
            return span, 0.0
        return span, float(((D / span) ** 2).sum(axis=1).max())


def _chunk_take(x, y, w, local):
    """Rows ``local`` (positions among this chunk's rows of positive weight)."""
    x = np.asarray(x)
    rows = np.flatnonzero(_positive(w, x.shape[0]))[local]
    y = np.asarray(y)
    return x[rows], y[rows], (np.ones(rows.size) if w is None else np.asarray(w)[rows])


def _chunk_arrays(x, y, w):
    """One chunk's rows as arrays: 2-D float targets, unit weights when none."""
    x = np.asarray(x)
    y = np.asarray(y, dtype=float)
    y = y.reshape(-1, 1) if y.ndim == 1 else y
    w = np.ones(x.shape[0]) if w is None else np.asarray(w, dtype=float)
    return x, y, w


def _chunk_factor(x, y, w, basis, shift, scale):
    x, y, w = _chunk_arrays(x, y, w)
    source = lr.RowSource(basis, (x - shift) / scale, y, w)
    with single_blas_thread():
        return lr.accumulate(source, n_threads=1)


def _merge(a, b):
    with single_blas_thread():
        return lr.merge_factors(a, b)


def _row_hash(x):
    """A 64-bit hash of each row's exact coordinates (``-0.0`` as ``0.0``)."""
    xb = np.ascontiguousarray(np.asarray(x, dtype=np.float64) + 0.0).view(np.uint64)
    h = np.full(xb.shape[0], 0xCBF29CE484222325, dtype=np.uint64)
    for j in range(xb.shape[1]):
        h ^= xb[:, j]
        h *= np.uint64(0x100000001B3)
    return h ^ (h >> np.uint64(29))


def _chunk_hashes(x):
    """This chunk's distinct row hashes, and none repeated in other chunks yet."""
    return np.unique(_row_hash(x)), np.empty(0, dtype=np.uint64)


def _merge_hashes(a, b):
    """Union of two hash sets, and the hashes seen in more than one chunk."""
    (ua, ra), (ub, rb) = a, b
    repeated = np.union1d(np.union1d(ra, rb), np.intersect1d(ua, ub, assume_unique=True))
    return np.union1d(ua, ub), repeated


def _repeated_only(merged):
    return merged[1]


def _chunk_repeated(x, y, w, repeated):
    """Rows whose hash occurs in another chunk too: ``x``, ``w``, 2-D ``y``."""
    x, y, w = _chunk_arrays(x, y, w)
    m = np.isin(_row_hash(x), repeated)
    return x[m], w[m], y[m]


def _chunk_row_losses(x, y, w, basis, shift, scale, pc, pf, loss, table):
    """Summed training and exact leave-one-out losses of this chunk's rows, per rho.

    The fit and the hat factors at the rows (:func:`~._core._lowrank.row_path`);
    a location is left out with all its copies: the location sums of copies
    in this chunk, replaced by ``table`` (exact rows, summed weights, weighted
    mean targets over all chunks) for locations that occur in other chunks too.
    """
    from ._core._bootstrap import losses_per_column
    from ._core._fit import unique_rows

    x, y, w = _chunk_arrays(x, y, w)
    pos = w > 0  # a zero weight removes the row: neither fitted nor scored
    x, y, w = x[pos], y[pos], w[pos]
    source = lr.RowSource(basis, (x - shift) / scale, y, w)
    with single_blas_thread():
        fitted, q = lr.row_path(source, pc, pf, n_threads=1)
    group_of = unique_rows(x)[1]
    wg, yg = lr.location_sums(y, w, group_of)
    ws, ys = wg[group_of], yg[group_of]
    Xt, wt, yt = table
    if Xt.shape[0] and x.shape[0]:
        g = unique_rows(np.vstack([Xt, x]))[1]
        of_table = np.full(int(g.max()) + 1, -1)
        of_table[g[: Xt.shape[0]]] = np.arange(Xt.shape[0])
        t_idx = of_table[g[Xt.shape[0] :]]
        m = t_idx >= 0
        ws[m], ys[m] = wt[t_idx[m]], yt[t_idx[m]]
    loo = lr.loo_from_locations(ws, ys, fitted, q)
    return (
        losses_per_column(loss, y, fitted).sum(axis=0),
        losses_per_column(loss, y, loo).sum(axis=0),
    )


# --------------------------------------------------------------------------
# The client side
# --------------------------------------------------------------------------
def _blocks(X, y, w):
    xb = list(X.to_delayed().ravel())
    yb = list(y.to_delayed().ravel())
    wb = [None] * len(xb) if w is None else list(w.to_delayed().ravel())
    return list(zip(xb, yb, wb, strict=True))


def _normalization(blocks, stats, n_pos, d):
    """:func:`skrbf._core._fit.normalize` of the rows with positive weight, by chunks.

    The same quantities (centroid of ``X / big``, the largest offset
    ``span``, the largest radius in units of ``span``) from per-chunk
    partial results in two passes; equal to the in-memory normalisation to
    rounding.
    """
    import dask
    from dask import delayed

    big = max(s["big"] for s in stats)
    if big == 0.0 or not np.isfinite(big):
        return Normalization(np.zeros(d), 1.0)
    total = np.sum([s["sum"] * (s["big"] / big) for s in stats if s["big"] > 0], axis=0)
    shift = (total / n_pos) * big
    parts = dask.compute(*[delayed(_chunk_spread)(x, w, shift) for x, _, w in blocks])
    span = max(p[0] for p in parts)
    if not check_span(span):
        return Normalization(shift, 1.0)
    radius = max(r * (sp / span) ** 2 for sp, r in parts if sp > 0)
    with np.errstate(over="ignore"):
        scale = float(span * np.sqrt(radius))
    scale = check_scale(scale)
    return Normalization(shift, scale)


def _gather(blocks, counts, positions, *, compute=True):
    """Rows at ``positions`` (sorted, among the rows of positive weight; ``None``: all).

    ``compute=False`` returns the tasks and the function that assembles
    their results (to compute them together with other work).
    """
    import dask
    from dask import delayed

    offsets = np.concatenate([[0], np.cumsum(counts)])
    tasks = []
    for (x, y, w), a, b in zip(blocks, offsets[:-1], offsets[1:], strict=True):
        if positions is None:
            local = np.arange(b - a)
        else:
            local = positions[(positions >= a) & (positions < b)] - a
        if local.size:
            tasks.append(delayed(_chunk_take)(x, y, w, local))

    def assemble(parts):
        return tuple(np.concatenate([p[j] for p in parts]) for j in range(3))

    if not compute:
        return tasks, assemble
    return assemble(dask.compute(*tasks))


def _merge_tree(factors, merge=_merge):
    """Pairwise merges in a fixed balanced tree (the same for every scheduler)."""
    from dask import delayed

    while len(factors) > 1:
        nxt = [delayed(merge)(a, b) for a, b in zip(factors[0::2], factors[1::2], strict=False)]
        if len(factors) % 2:
            nxt.append(factors[-1])
        factors = nxt
    return factors[0]


class RowPass:
    """The second pass over the chunks: training and exact LOO errors per rho.

    Made by :func:`lowrank_problem` with ``rows=True``; calling it with the
    pencil, a :class:`~._core._lowrank.LowRankPath` and the loss runs one
    task per chunk on the workers (the fit and the hat diagonal at its rows
    for every rho) and returns ``(training_error (R,), loo_error (R,))``,
    the means over the samples of positive weight. Only the pencil, the path (``O(k R t)``)
    and the table of locations repeated across chunks go out; two
    ``(R,)`` sums per chunk come back.
    """

    def __init__(self, blocks, basis, norm, table, n):
        self.blocks = blocks
        self.basis = basis
        self.norm = norm
        self.table = table
        self.n = n

    def __call__(self, pc, pf, loss):
        import dask
        from dask import delayed

        basis, pc, pf, table = (delayed(v, pure=True) for v in (self.basis, pc, pf, self.table))
        shift, scale = self.norm.shift, self.norm.scale
        parts = dask.compute(
            *[
                delayed(_chunk_row_losses)(x, y, w, basis, shift, scale, pc, pf, loss, table)
                for x, y, w in self.blocks
            ]
        )
        train = np.sum([p[0] for p in parts], axis=0) / self.n
        loo = np.sum([p[1] for p in parts], axis=0) / self.n
        return train, loo


def _repeated_table(parts):
    """Exact rows repeated across chunks with their summed weights and mean targets."""
    from ._core._fit import unique_rows

    Xr = np.concatenate([p[0] for p in parts]) if parts else np.empty((0, 0))
    if not Xr.shape[0]:
        return np.empty((0, Xr.shape[1] if Xr.ndim == 2 else 0)), np.empty(0), np.empty((0, 1))
    wr = np.concatenate([p[1] for p in parts])
    yr = np.concatenate([p[2] for p in parts])
    Xu, group_of = unique_rows(Xr)
    wg, yg = lr.location_sums(yr, wr, group_of)
    return Xu, wg, yg


def lowrank_problem(
    estimator, X, y, sample_weight, *, degree, n_basis, centers, random_state, rows=False,
    discretize=None, check_target=False,
):  # fmt: skip
    """The :class:`~skrbf._lowrank_fit.LowRankProblem` of dask inputs.

    Validates the inputs (the same checks as in memory, evaluated chunk by
    chunk), records ``n_features_in_`` on ``estimator`` and returns
    ``(problem, y_1d)``, or ``(problem, y_1d, row_pass)`` with ``rows=True``
    (a :class:`RowPass` for exact leave-one-out and the training error).
    The problem's ``source`` holds the k-check rows only (the data stay on
    the workers). With ``rows=True`` the first round trip also finds the
    locations that occur in more than one chunk (row hashes merged in a
    tree on the workers; only the repeated hashes, then those rows, come to
    the client), so leave-one-out leaves a location out with all its copies
    wherever they are, as in memory.

    With ``discretize`` every chunk is reduced on its worker to per-cell
    sums (:func:`~._core._lowrank.cell_stats` on the grid of the rows with
    positive weight, from a first reduction of their box), merged by cell id
    in a fixed tree (:func:`~._core._lowrank.merge_cells`); only those sums
    travel, and the problem is built from them on the client as in memory
    (``rows`` must then be False).

    With ``check_target`` the largest ``|y|`` over the rows of positive
    weight (a zero weight removes the row, as in memory) is checked as the criteria need it
    (:func:`~._core._fit.check_target_magnitude`).

    Raises
    ------
    ValueError
        For ``n_basis=None`` without ``centers``, unknown chunk sizes,
        non-numeric, NaN or infinite values, negative or all-zero weights,
        misaligned lengths, and everything the in-memory fit rejects.
    """
    import dask
    from dask import delayed

    from ._lowrank_fit import LowRankProblem, k_check_rows, lowrank_basis

    if n_basis is None and centers is None:
        raise ValueError(NEEDS_N_BASIS)
    X, y, w = _inputs(estimator, X, y, sample_weight)
    y_1d = y.ndim == 1
    blocks = _blocks(X, y, w)
    stats = dask.compute(*[delayed(_chunk_stats)(x, yy, ww) for x, yy, ww in blocks])
    if not all(s["finite_x"] for s in stats):
        raise ValueError("Input X contains NaN or infinity.")
    if not all(s["finite_y"] for s in stats):
        raise ValueError("Input y contains NaN or infinity.")
    if not all(s["finite_w"] for s in stats):
        raise ValueError("Input sample_weight contains NaN or infinity.")
    if any(s["negative_w"] for s in stats):
        raise ValueError("Negative values in data passed to `sample_weight`")
    counts = np.array([s["n_pos"] for s in stats])
    n_pos = int(counts.sum())
    if n_pos == 0:
        raise ValueError(ZERO_WEIGHT_MESSAGE)
    if check_target:
        check_target_magnitude(max(s["big_y"] for s in stats))
    d = X.shape[1]
    if discretize is not None:
        from ._lowrank_fit import binned_problem, discretize_grid

        lo = np.min([s["lo"] for s in stats], axis=0)
        hi = np.max([s["hi"] for s in stats], axis=0)
        grid, bins = discretize_grid(lo, hi, discretize, n_basis, centers)
        parts = [delayed(_chunk_cells)(x, yy, ww, grid) for x, yy, ww in blocks]
        cells = dask.compute(_merge_tree(parts, lr.merge_cells))[0]
        prob = binned_problem(
            grid, bins, cells, degree=degree, n_basis=n_basis, centers=centers,
            random_state=random_state,
        )  # fmt: skip
        return prob, y_1d
    norm = _normalization(blocks, stats, n_pos, d)
    basis, powers, C_orig = lowrank_basis(
        lambda idx: _gather(blocks, counts, idx)[0], n_pos, d, norm,
        degree=degree, n_basis=n_basis, centers=centers, random_state=random_state,
    )  # fmt: skip
    basis_d = delayed(basis, pure=True)
    factors = [
        delayed(_chunk_factor)(x, yy, ww, basis_d, norm.shift, norm.scale) for x, yy, ww in blocks
    ]
    sub, rng = k_check_rows(n_pos, random_state)
    take, assemble = _gather(blocks, counts, sub, compute=False)
    repeated = []
    if rows:
        hashes = _merge_tree([delayed(_chunk_hashes)(x) for x, _, _ in blocks], _merge_hashes)
        rep = delayed(_repeated_only)(hashes)
        repeated = [delayed(_chunk_repeated)(x, yy, ww, rep) for x, yy, ww in blocks]
    factor, parts, rep_parts = dask.compute(_merge_tree(factors), take, repeated)  # one trip
    with single_blas_thread():
        pc = lr.pencil(factor, basis)
    Xc, yc, wc = assemble(parts)
    yc = yc.reshape(-1, 1) if yc.ndim == 1 else yc
    check = lr.RowSource(basis, norm.apply(Xc), yc, wc)
    prob = LowRankProblem(
        basis, check, pc, norm, powers, C_orig, basis.n_basis, factor, (check, rng.get_state())
    )
    if not rows:
        return prob, y_1d
    table = _repeated_table([p for p in rep_parts if p[0].shape[0]])
    return prob, y_1d, RowPass(blocks, basis, norm, table, n_pos)


def check_queries(estimator, X, attributes=None):
    """The dask array ``X`` of queries checked against the fitted ``estimator``.

    Raises scikit-learn's ``NotFittedError``, or a ``ValueError`` for a
    wrong number of dimensions or features or a non-numeric dtype; returns
    ``X`` as float64 with all its columns in one chunk.
    """
    from sklearn.utils.validation import check_is_fitted

    check_is_fitted(estimator, attributes)
    if X.ndim != 2:
        raise ValueError(f"Expected a 2D array for X, got a {X.ndim}D dask array.")
    if X.shape[1] != estimator.n_features_in_:
        raise ValueError(
            f"X has {X.shape[1]} features, but {type(estimator).__name__} is expecting "
            f"{estimator.n_features_in_} features as input."
        )
    return _numeric(X, "X").rechunk({1: -1})


def predict(estimator, X, n_targets, *, attributes=None, **kwargs):
    """``estimator.predict(block, **kwargs)`` of every chunk of the dask array ``X``.

    ``n_targets(estimator)`` (called once ``estimator`` is known to be
    fitted, see :func:`check_queries` for ``attributes``): the number of
    output columns, or ``None`` for 1-D output. Returns a dask array with
    the row chunks of ``X`` (a tuple of two with ``return_std=True``); the
    fitted estimator is one node of the graph (shipped once per worker, not
    once per chunk), and nothing is computed until the caller asks.
    """
    import dask

    X = check_queries(estimator, X, attributes)
    t = n_targets(estimator)
    out = dict(
        dtype=np.float64,
        chunks=(X.chunks[0],) if t is None else (X.chunks[0], (t,)),
        drop_axis=[1] if t is None else [],
        meta=np.empty((0,) if t is None else (0, t)),
    )
    est = dask.delayed(estimator, pure=False, traverse=False)
    if not kwargs.get("return_std"):
        return X.map_blocks(_predict_block, est, None, kwargs, **out)
    return tuple(X.map_blocks(_predict_block, est, j, kwargs, **out) for j in (0, 1))


def _predict_block(block, estimator, which, kwargs):
    res = estimator.predict(block, **kwargs)
    return res if which is None else res[which]
