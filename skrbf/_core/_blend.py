"""Partition-of-unity blending: the one definition of patch weights and blends.

Plain numpy in, numpy out. A *patch* ``p`` is a set of member points (indices
into ``N`` points) with a compactly supported weight function

    w_p(x) = phi(q),   q = |x - c_p| / r_p,

``phi`` one of :data:`WEIGHT_FUNCTIONS` (smooth, 1 at ``q = 0``, 0 with its
first derivative (``"quartic"``) or its first two (``"wendland"``) at
``q = 1``). At a point covered by at least one patch the *normalised* weights
``W_p(x) = w_p(x) / sum_q w_q(x)`` sum to one; the blended value of patch
values ``v_p`` is ``sum_p W_p(x) v_p(x)``. It is as smooth as the weights and
the patch values, because each ``W_p`` is.

Patches are given *flat*: ``rows`` (member point of each entry) and
``weights`` (its raw weight ``w_p``), entries of all patches concatenated;
values to blend come as ``(entries, ...)`` arrays of the same order. Stacks of
equal-size patches ``(P, n)`` are flattened by the functions here.

For a linear smoother per patch the blend is again linear: its hat matrix is
``H = sum_p W_p H_p``, so its diagonal at point ``i`` is
``sum_p W_p(x_i) H_p[i, i]`` (the blended trace), and leaving point ``i`` out
of every patch that holds it (patch geometry fixed) changes the blended
prediction at ``x_i`` to ``sum_p W_p(x_i) loo_p(i)``: the blended
leave-one-out prediction is exact for the blended smoother.
:func:`blended_criteria` evaluates the criteria of
:data:`~._rho_cv.CRITERIA` that are defined for it from these.
"""

import numpy as np
import scipy.sparse as sp

from ._rho_cv import CRITERIA, FullPathFit

__all__ = [
    "BLENDED_CRITERIA",
    "WEIGHT_FUNCTIONS",
    "BlendAccumulator",
    "blend",
    "blended_criteria",
    "member_weights",
    "normalize_weights",
    "patch_weight",
    "uncovered_message",
]

#: Names of the patch weight functions ``phi(q)``, ``0 <= q < 1`` (0 beyond):
#: ``"quartic"`` ``(1 - q**2)**2`` (C^1 at the rim, a polynomial in
#: ``q**2``: no square root), ``"wendland"`` ``(1 - q)**4 (4 q + 1)``
#: (Wendland's C^2 function).
WEIGHT_FUNCTIONS = ("quartic", "wendland")

#: The :data:`~._rho_cv.CRITERIA` names computed for a blended surface: those
#: that need only its fitted values, exact leave-one-out predictions and hat
#: trace (REML and the bootstrap criteria need one decomposition of the whole
#: data, which a blend does not have).
BLENDED_CRITERIA = ("loo", "gcv", "training")


def patch_weight(q2, kind="quartic"):
    """Patch weight ``phi(q)`` from squared scaled distances ``q2 = q**2``.

    Parameters
    ----------
    q2 : array-like
        ``|x - c|**2 / r**2``; values ``>= 1`` (outside the patch) give 0.
    kind : {"quartic", "wendland"}, default="quartic"
        See :data:`WEIGHT_FUNCTIONS`.

    Returns
    -------
    ndarray of the shape of ``q2``

    Examples
    --------
    >>> from skrbf._core._blend import patch_weight
    >>> patch_weight([0.0, 0.25, 1.0, 4.0]).tolist()
    [1.0, 0.5625, 0.0, 0.0]
    >>> patch_weight([0.0, 0.25, 1.0], kind="wendland").tolist()
    [1.0, 0.1875, 0.0]
    """
    q2 = np.asarray(q2, dtype=float)
    t2 = np.clip(1.0 - q2, 0.0, 1.0)
    if kind == "quartic":
        return t2 * t2
    if kind == "wendland":
        q = np.sqrt(np.clip(q2, 0.0, 1.0))
        t = 1.0 - q
        t *= t
        return t * t * (4.0 * q + 1.0)
    raise ValueError(f"kind must be one of {WEIGHT_FUNCTIONS}; got {kind!r}.")


def member_weights(points, centers, radii=None, kind="quartic"):
    """Raw weights ``w_p`` of a stack of patches at their members.

    Parameters
    ----------
    points : ndarray of shape (..., n, d)
        The members' coordinates, per patch.
    centers : ndarray of shape (..., d)
        The patch centres.
    radii : ndarray of shape (...) or None
        The patch radii; ``None``: the distance of each patch's farthest
        member (which then gets weight 0).
    kind : {"quartic", "wendland"}, default="quartic"

    Returns
    -------
    ndarray of shape (..., n)

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf._core._blend import member_weights
    >>> pts = np.array([[[0.0], [0.5], [1.0]]])
    >>> member_weights(pts, np.array([[0.0]])).tolist()
    [[1.0, 0.5625, 0.0]]
    """
    points = np.asarray(points, dtype=float)
    centers = np.asarray(centers, dtype=float)
    diff = points - centers[..., None, :]
    d2 = np.einsum("...k,...k->...", diff, diff)
    if radii is None:
        r2 = d2.max(axis=-1)
    else:
        r2 = np.square(np.asarray(radii, dtype=float))
    r2 = np.maximum(r2, np.finfo(float).tiny)[..., None]
    return patch_weight(d2 / r2, kind)


def uncovered_message(n_uncovered, what="points"):
    """Text of the error for points that no patch weighs positively."""
    return (
        f"{n_uncovered} {what} lie outside every patch (their partition-of-unity "
        "weights are all zero), so the blend is undefined there."
    )


def normalize_weights(rows, weights, n_points):
    """Normalised weights ``W_p(x_i)`` of every entry, and the totals.

    Parameters
    ----------
    rows : ndarray of int, any shape
        Member point of each entry (all patches).
    weights : ndarray of the shape of ``rows``
        Raw weights ``w_p(x_i)`` (non-negative).
    n_points : int

    Returns
    -------
    W : ndarray of the shape of ``rows``
        ``weights / total[rows]``; 0 where the point's total is 0.
    total : ndarray of shape (n_points,)
        ``sum_p w_p(x_i)`` (0: the point is not covered).

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf._core._blend import normalize_weights
    >>> W, total = normalize_weights(np.array([0, 1, 1]), np.array([0.5, 1.0, 3.0]), 3)
    >>> W.tolist(), total.tolist()
    ([1.0, 0.25, 0.75], [0.5, 4.0, 0.0])
    """
    rows = np.asarray(rows)
    weights = np.asarray(weights, dtype=float)
    total = np.bincount(rows.reshape(-1), weights=weights.reshape(-1), minlength=n_points)
    t = total[rows]
    with np.errstate(divide="ignore", invalid="ignore"):
        W = np.where(t > 0, weights / np.where(t > 0, t, 1.0), 0.0)
    return W, total


class BlendAccumulator:
    """Accumulates ``out[i] += sum W * value`` over chunks of entries.

    Patches can be processed chunk by chunk (bounded memory): each call of
    :meth:`add` adds one chunk's weighted values into the ``(n_points, ...)``
    output, through one sparse product over the chunk's distinct rows (no
    ``np.add.at``). The sum over chunks does not depend on how the entries
    are chunked beyond rounding; for results that are identical bit for bit,
    add the same chunks in the same order.

    Parameters
    ----------
    n_points : int
    shape : tuple of int, default=()
        Trailing shape of each value (e.g. ``(n_rhos, n_targets)``).

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf._core._blend import BlendAccumulator
    >>> acc = BlendAccumulator(2)
    >>> acc.add(np.array([0, 1]), np.array([0.5, 1.0]), np.array([2.0, 3.0]))
    >>> acc.add(np.array([0]), np.array([0.5]), np.array([4.0]))
    >>> acc.out.tolist()
    [3.0, 3.0]
    """

    def __init__(self, n_points, shape=()):
        self.n_points = int(n_points)
        self.shape = tuple(shape)
        self.out = np.zeros((self.n_points,) + self.shape)

    def add(self, rows, W, values):
        """Add ``W[e] * values[e]`` into ``out[rows[e]]`` for every entry ``e``.

        The same as ``add_partial(partial(rows, W, values))``, bit for bit.
        """
        self.add_partial(self.partial(rows, W, values))

    @staticmethod
    def partial(rows, W, values):
        """One chunk's sums, ``(u, sums)``: ``sums[k] = sum of W * values over rows == u[k]``.

        Pure (reads nothing of an accumulator), so workers may compute the
        chunks' sums on threads and the owner add them with
        :meth:`add_partial`, in chunk order for the bits of :meth:`add`.
        ``None`` for an empty chunk.

        Examples
        --------
        >>> import numpy as np
        >>> from skrbf._core._blend import BlendAccumulator
        >>> part = BlendAccumulator.partial(np.array([1, 0, 1]), np.ones(3), np.arange(3.0))
        >>> part[0].tolist(), part[1].ravel().tolist()
        ([0, 1], [1.0, 2.0])
        """
        rows = np.asarray(rows).reshape(-1)
        if rows.size == 0:
            return None
        W = np.asarray(W, dtype=float).reshape(-1)
        values = np.asarray(values, dtype=float).reshape((rows.size, -1))
        u, inv = np.unique(rows, return_inverse=True)
        S = sp.csr_matrix((W, (inv.reshape(-1), np.arange(rows.size))), shape=(u.size, rows.size))
        return u, S @ values

    def add_partial(self, part):
        """Add the sums of :meth:`partial` (``None``: nothing) into ``out``."""
        if part is None:
            return
        u, sums = part
        self.out.reshape(self.n_points, -1)[u] += sums


def blend(rows, weights, values, n_points, *, normalized=False):
    """Blended values ``sum_p W_p(x_i) v_p(x_i)`` at every point.

    Parameters
    ----------
    rows : ndarray of int, shape (E,) or (P, n)
    weights : ndarray of the shape of ``rows``
        Raw weights (normalised here), or normalised ones with
        ``normalized=True``.
    values : ndarray of shape ``rows.shape + trailing``
    n_points : int
    normalized : bool, default=False

    Returns
    -------
    ndarray of shape ``(n_points,) + trailing``

    Raises
    ------
    ValueError
        When some point has no entry of positive weight (see
        :func:`uncovered_message`).

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf._core._blend import blend
    >>> blend(np.array([0, 0, 1]), np.array([1.0, 3.0, 2.0]), np.array([1.0, 5.0, 7.0]), 2)
    array([4., 7.])
    """
    rows = np.asarray(rows)
    values = np.asarray(values, dtype=float)
    trailing = values.shape[rows.ndim :]
    if normalized:
        W = np.asarray(weights, dtype=float)
        total = np.bincount(rows.reshape(-1), weights=W.reshape(-1), minlength=n_points)
    else:
        W, total = normalize_weights(rows, weights, n_points)
    bad = np.count_nonzero(total <= 0)
    if bad:
        raise ValueError(uncovered_message(bad))
    acc = BlendAccumulator(n_points, trailing)
    acc.add(rows, W, values.reshape((rows.size,) + trailing))
    return acc.out


def blended_criteria(y, w, fitted, loo, dof, rhos, loss="absolute", *, points=None):
    """The :data:`BLENDED_CRITERIA` of a blended surface along a rho path.

    The criteria are those of :data:`~._rho_cv.CRITERIA` (one definition),
    read from the blended surface's per-sample values.

    Parameters
    ----------
    y : ndarray of shape (N, t)
    w : ndarray of shape (N,)
        Sample weights (GCV weighs the squared residuals with them).
    fitted, loo : ndarray of shape (N, R, t)
        Blended fit and blended exact leave-one-out prediction per sample.
    dof : ndarray of shape (R,)
        Trace of the blended hat matrix (over the distinct locations).
    rhos : ndarray of shape (R,)
        The rhos (``0`` marks the interpolant, where GCV is undefined).
    loss : str or callable, default="absolute"
    points : index or None
        The samples the error means run over (``None``: all).

    Returns
    -------
    dict of str -> ndarray of shape (R,)
        Keyed by each criterion's ``cv_results_`` column.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf._core._blend import blended_criteria
    >>> y = np.array([[0.0], [1.0], [2.0]])
    >>> fit = y[:, None, :] + np.array([[[0.1]], [[-0.1]], [[0.0]]])
    >>> out = blended_criteria(y, np.ones(3), fit, fit, np.array([2.0]), np.array([1.0]))
    >>> sorted(out), round(float(out["gcv"][0]), 6)
    (['gcv', 'loo_error', 'training_error'], 0.06)
    """
    rhos = np.asarray(rhos, dtype=float)
    fit = FullPathFit(
        y=y,
        w=w,
        fitted=fitted,
        loo=loo,
        dof=np.asarray(dof, dtype=float),
        rhos=rhos,
        spectral=None,
        y_groups=None,
        d=None,
        points=points,
    )
    return {
        CRITERIA[name].column: np.asarray(CRITERIA[name].compute(fit, loss), dtype=float)
        for name in BLENDED_CRITERIA
    }
